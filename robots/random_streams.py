"""One random stream per kind of draw, spawned from the generator a world is reset with.

Drawing everything from one generator couples unrelated draws: how many times a held block was
tested for a drop would shift the next place-noise offset. Each consumer gets its own child
generator instead, spawned in the field order of the world's streams dataclass, so that one seed
still gives one world (append new streams at the end: the earlier ones then keep their draws).
"""

from __future__ import annotations

from dataclasses import fields
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from doremi_bt.errors import ConfigError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["StreamsT", "spawn_streams"]

StreamsT = TypeVar("StreamsT", bound="DataclassInstance")


def spawn_streams(rng: np.random.Generator, streams: type[StreamsT]) -> StreamsT:
    """An instance of the dataclass ``streams`` with one child generator of ``rng`` per field."""
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"reset needs a numpy.random.Generator, got {type(rng).__name__}")
    names = [f.name for f in fields(streams)]
    try:
        children = rng.spawn(len(names))
    except TypeError as exc:  # a bit generator seeded without a SeedSequence cannot spawn
        raise ConfigError(
            f"reset needs a generator that can spawn streams, e.g. numpy.random.default_rng(seed): {exc}"
        ) from exc
    return streams(**dict(zip(names, children, strict=True)))
