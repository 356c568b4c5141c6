"""Strategy specs: a strategy's name with its options, ``NAME:key=value,key=value``.

``doremi-bt bench --strategies doremi,doremi:confirmations=2,inner-monologue`` runs DoReMi twice,
once with ``confirmations=2``, each its own column labelled by its spec. Values are read as the
``--strategy-option KEY=VALUE`` flags read them (:func:`parse_value`: int, float, true/false, else
the text). The label of a spec is canonical (options sorted by key, spaces dropped), so that the
same spec written twice names the same column and the same recorded rows; a plain name is its
own label, as before specs existed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from doremi_bt.errors import ConfigError

__all__ = [
    "StrategySpec",
    "parse_options",
    "parse_strategy_spec",
    "parse_value",
    "split_strategy_specs",
    "strategy_name",
]


def parse_value(text: str) -> Any:
    """``"2"`` -> 2, ``"0.5"`` -> 0.5, ``"true"``/``"false"`` (any case) -> bool, else the text."""
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def parse_options(pairs: Sequence[str], example: str = "max_attempts=5") -> dict[str, Any]:
    """``["key=value", ...]`` -> ``{key: parse_value(value)}``; a pair without ``=`` or a key, or a
    key given twice, is a one-line ``ConfigError``."""
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"option {pair!r} must look like KEY=VALUE, e.g. {example}")
        if key in options:
            raise ConfigError(f"option {key!r} given twice ({pair!r})")
        options[key] = parse_value(value.strip())
    return options


@dataclass(frozen=True)
class StrategySpec:
    """A strategy's registered name, its options, and the label of its column and rows."""

    name: str
    options: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""


def parse_strategy_spec(text: str) -> StrategySpec:
    """``"doremi:confirmations=2,period=1"`` -> StrategySpec("doremi", {...}, label); ``"doremi"``
    -> no options, label ``"doremi"``. The name is not looked up here (see ``bench.validate_jobs``)."""
    name, sep, rest = text.partition(":")
    name = name.strip()
    example = "doremi:confirmations=2"
    if not name or "=" in name or "," in name:
        raise ConfigError(
            f"strategy spec {text!r}: accepted: NAME or NAME:KEY=VALUE[,KEY=VALUE], e.g. {example}"
        )
    if not sep:
        return StrategySpec(name, {}, name)
    pairs = [part.strip() for part in rest.split(",")]
    if not any(pairs) or not all(pairs):
        raise ConfigError(f"strategy spec {text!r} has an empty option; accepted: NAME:KEY=VALUE[,KEY=VALUE]")
    options = parse_options(pairs, example=example)
    texts = {pair.partition("=")[0].strip(): pair.partition("=")[2].strip() for pair in pairs}
    label = f"{name}:" + ",".join(f"{key}={texts[key]}" for key in sorted(texts))
    return StrategySpec(name, options, label)


def split_strategy_specs(text: str, flag: str = "--strategies") -> list[str]:
    """The specs of a comma-separated ``--strategies`` value: a part ``key=value`` (an ``=``
    before any ``:``) continues the options of the spec before it, which must have a ``:``;
    any other part starts a new spec. ``"doremi,doremi:confirmations=2,period=1,saycan"`` ->
    ``["doremi", "doremi:confirmations=2,period=1", "saycan"]``. Each spec is parsed (one-line
    ``ConfigError`` for a bad one) and a label given twice is refused."""
    specs: list[str] = []
    for raw in text.split(","):
        part = raw.strip()
        if not part:
            continue
        equals, colon = part.find("="), part.find(":")
        is_option = equals >= 0 and (colon < 0 or equals < colon)
        if is_option:
            if not specs or ":" not in specs[-1]:
                before = f"after {specs[-1]!r}, which has no ':'" if specs else "before any strategy"
                raise ConfigError(
                    f"{flag}: option {part!r} comes {before}; "
                    "write NAME:KEY=VALUE, e.g. doremi:confirmations=2"
                )
            specs[-1] += "," + part
        else:
            specs.append(part)
    if not specs:
        raise ConfigError(f"{flag} {text!r} names nothing; accepted: comma-separated NAME or NAME:KEY=VALUE")
    labels = [parse_strategy_spec(spec).label for spec in specs]
    twice = sorted({label for label in labels if labels.count(label) > 1})
    if twice:
        raise ConfigError(f"{flag} names {twice[0]!r} twice")
    return labels


def strategy_name(label: str) -> str:
    """The registered name of a spec or label: ``"doremi:confirmations=2"`` -> ``"doremi"``."""
    return label.partition(":")[0].strip()
