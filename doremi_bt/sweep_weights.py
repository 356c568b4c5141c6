"""A sweep folder remembers the weights behind each learned detector it ran.

A sweep resumes by row key, and the key names the detector spec (``vlm``, ``blip2:DIR``), not
the weights behind it: rows of a retrained or re-bundled model would be mixed with the old
ones', and the table would say nothing of it (it happened once, measured: a Table 2 sweep
resumed after the humanoid weights changed held two models' episodes). So the folder keeps
``detector_weights.json``, a SHA-256 of the weight files each learned detector reads for each
task (``vlm`` reads the task's world's bundled folder), and a resume whose weights differ stops
before any episode with one line saying so.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path

from doremi_bt.errors import ConfigError
from doremi_bt.fused_detector import is_fused_spec, parse_fused_spec
from doremi_bt.registry import TASKS

MANIFEST = "detector_weights.json"
WEIGHT_SUFFIXES = (".safetensors", ".bin")


def _folders(spec: str, task: str) -> list[Path]:
    """The folders whose weights a detector spec reads on ``task``: the task's world's bundled
    one for ``vlm`` (its adapters included), ``DIR`` for ``blip2:DIR``; none for the others."""
    if is_fused_spec(spec):
        routes = parse_fused_spec(spec).values()
        return [folder for parts in routes for part in parts for folder in _folders(part, task)]
    name, _, rest = spec.partition(":")
    name = name.strip()
    if name == "vlm":
        from doremi_bt.vlm.bundled import folder_for

        return [folder_for(TASKS.get(task))]  # a task class names its world (``world_name``)
    if name == "blip2" and rest.strip():
        return [Path(rest.split(",")[0].strip()).expanduser()]
    return []


def weights_fingerprint(spec: str, task: str) -> str | None:
    """SHA-256 over the names and bytes of the weight files the spec reads on ``task``; None
    when it reads none."""
    files = sorted(
        {
            path.resolve()
            for folder in _folders(spec, task)
            if folder.is_dir()
            for path in folder.rglob("*")
            if path.is_file() and path.suffix in WEIGHT_SUFFIXES
        }
    )
    if not files:
        return None
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def manifest_key(detector: str, task: str) -> str:
    return f"{detector} on {task}"


def check_detector_weights(runs: Iterable[tuple[str, str]], out_dir: Path, ran: set[tuple[str, str]]) -> None:
    """Refuse a resume whose learned detectors' weights differ from those that wrote the rows
    already in ``out_dir`` (``runs`` and ``ran``: the (detector spec, task) pairs of this sweep
    and of those rows); then record the weights of every learned detector of this sweep."""
    path = out_dir / MANIFEST
    try:
        recorded: dict[str, str] = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    except (OSError, ValueError):
        recorded = {}
    current: dict[str, str] = {}
    for detector, task in sorted(set(runs)):
        fingerprint = weights_fingerprint(detector, task)
        if fingerprint is None:
            continue
        key = manifest_key(detector, task)
        current[key] = fingerprint
        before = recorded.get(key)
        if (detector, task) in ran and before is not None and before != fingerprint:
            raise ConfigError(
                f"{out_dir} holds {task} episodes of --detector {detector} run with other weights (sha256 "
                f"{before[:12]}, now {fingerprint[:12]}); accepted: a new --out folder, or that "
                "folder's episodes.csv removed to run them again"
            )
    if current:
        out_dir.mkdir(parents=True, exist_ok=True)
        path.write_text(
            json.dumps({**recorded, **current}, indent=2, sort_keys=True) + "\n", encoding="utf-8"
        )
