"""Reusing a worker's world across its episodes: reset, not rebuilt.

A task that can reuse its worlds says so with two methods (duck-typed, so that tasks need not
subclass anything new):

* ``world_cache_key(gui) -> Hashable | None``: what the world is built from (its configuration,
  everything but the episode's random stream); ``None`` when this world must not be reused (a GUI
  window, a configuration drawn per episode);
* ``reset_world(world, rng) -> None``: put a world built for the same key into the state
  ``make_world(rng)`` would have returned, the same to the byte (objects, arm, suction, scheduled
  disturbances, camera, time, random streams).

:class:`WorldCache` keeps one world, the latest key's: the next episode with the same key gets it
reset, an episode with another key closes it and builds a new one. A world whose episode raised
is closed rather than kept (:meth:`WorldCache.discard`).
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np

from doremi_bt.world import World

__all__ = ["WorldCache", "reusable"]


def reusable(task: Any) -> bool:
    """Whether ``task`` has the two methods world reuse needs."""
    return callable(getattr(task, "world_cache_key", None)) and callable(getattr(task, "reset_world", None))


class WorldCache:
    """One kept world per cache (one per worker process); see the module's docstring."""

    def __init__(self) -> None:
        self._key: Hashable | None = None
        self._world: World | None = None
        self.built = 0  # worlds built through this cache
        self.reused = 0  # episodes that got a kept world, reset

    def world(self, task: Any, rng: np.random.Generator, gui: bool = False) -> tuple[World, bool]:
        """A world for ``task``'s next episode, reset with ``rng``, and whether this cache keeps it
        (a kept world must not be closed by the episode; give it back with :meth:`discard` if the
        episode failed in a way that may have left it unusable)."""
        key = task.world_cache_key(gui) if reusable(task) else None
        if key is None:
            return task.make_world(rng, gui=gui), False
        if self._world is not None and self._key == key:
            try:
                task.reset_world(self._world, rng)
            except BaseException:
                self.close()
                raise
            self.reused += 1
            return self._world, True
        self.close()
        world = task.make_world(rng, gui=gui)
        self._key, self._world = key, world
        self.built += 1
        return world, True

    def holds(self, world: World) -> bool:
        """Whether ``world`` is the one this cache keeps (then only the cache closes it)."""
        return world is self._world

    def discard(self, world: World) -> None:
        """Close ``world`` if it is the kept one (its episode raised): the next one is built anew."""
        if world is self._world:
            self.close()

    def close(self) -> None:
        """Close the kept world, if any (idempotent)."""
        world, self._world, self._key = self._world, None, None
        if world is not None:
            world.close()

    def __repr__(self) -> str:
        return f"WorldCache(kept={self._key is not None}, built={self.built}, reused={self.reused})"
