"""The pytest plugin doremi_bt ships (a ``pytest11`` entry point, loaded by every pytest run in an
environment where doremi-bt is installed): the fixtures docs/testing.md uses, so a test file of
yours needs no conftest.

| fixture | gives |
|---|---|
| ``ticks`` | ``ticks(episode, n)``: tick and step the world ``n`` times (stops when the episode ends) |
| ``symbolic_episode`` | ``make_symbolic_episode(plan, strategy=..., detector=..., skills=...)`` |
| ``task_world`` | ``task_world("stack", seed=0, **options)``: a task's world, closed after the test |
| ``run_skill`` | ``run_skill(leaf, world)``: set a leaf up and tick it, stepping the world, until it ends |
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from doremi_bt.testing import make_symbolic_episode, run_ticks
from doremi_bt.testing import run_skill as _run_skill

__all__ = ["run_skill", "symbolic_episode", "task_world", "ticks"]


@pytest.fixture
def ticks() -> Callable[[Any, int], int]:
    """``ticks(episode, n)``: tick and step the world ``n`` times; returns the ticks done."""
    return run_ticks


@pytest.fixture
def symbolic_episode() -> Callable[..., Any]:
    """``symbolic_episode(plan, strategy="doremi", detector=..., skills=...)``: a built episode."""
    return make_symbolic_episode


@pytest.fixture
def run_skill() -> Callable[..., int]:
    """``run_skill(leaf, world, clock=None, context=None, max_ticks=1000)``: the ticks it took."""
    return _run_skill


@pytest.fixture
def task_world() -> Iterator[Callable[..., Any]]:
    """``task_world(name, seed=0, **options)``: the world task ``name`` makes (reset with the
    seed's world stream), closed when the test ends."""
    from doremi_bt.runner import make_task  # the task registry: imported only when used
    from doremi_bt.streams import EpisodeStreams

    worlds: list[Any] = []

    def make(name: str, seed: int = 0, **options: Any) -> Any:
        rng: np.random.Generator = EpisodeStreams.from_seed(seed).world
        world = make_task(name, options).make_world(rng)
        worlds.append(world)
        return world

    yield make
    for world in worlds:
        world.close()
