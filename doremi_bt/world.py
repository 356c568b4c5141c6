"""The World contract: what the framework needs of a simulated (or real) world, and nothing more.

A world is reset with a generator, observed (an observation carrying its sim time), stepped one
control period at a time, keeps a log of the disturbances it caused, names the constraint
sentences its ground truth can judge, and is closed once. ``doremi_bt.testing.check_world``
checks a world against this contract the way Gymnasium's ``check_env`` checks an environment.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.plan import Constraint


@dataclass(frozen=True)
class Disturbance:
    """A world event the plan did not ask for (a drop, a knock, a fall), or a scheduled one that
    could not happen (``skipped`` says why: nothing was held, the episode had ended, ...)."""

    t_s: float  # [s] sim time at which it fired (or was due)
    kind: str  # the world's word for it: "drop", "push", "topple", "fall", ...
    obj: str  # what it happened to
    description: str
    skipped: str = ""  # why it did not happen; empty when it did

    @property
    def happened(self) -> bool:
        return not self.skipped


@runtime_checkable
class Observation(Protocol):
    """What a detector is shown: any object that says when it was taken."""

    @property
    def time_s(self) -> float: ...


@runtime_checkable
class ImageObservation(Observation, Protocol):
    """An observation with a camera image (H × W × 3, uint8), as a VLM detector reads it."""

    @property
    def rgb(self) -> np.ndarray: ...


@runtime_checkable
class World(Protocol):
    """Every world the framework runs: symbolic, the UR5 tabletop, the humanoid, a user's own."""

    @property
    def control_dt_s(self) -> float:
        """[s] one control period: what ``step()`` advances by default."""
        ...

    @property
    def time_s(self) -> float:
        """[s] sim time since the last reset."""
        ...

    @property
    def disturbances(self) -> Sequence[Disturbance]:
        """Every disturbance since the last reset, in order of time, skipped ones included."""
        ...

    @property
    def pending_disturbances(self) -> Sequence[Disturbance]:
        """Scheduled disturbances not yet due (``t_s`` the time they are due); an episode that ends
        first records them as skipped."""
        ...

    def reset(self, rng: np.random.Generator) -> None:
        """Start afresh; every random draw of the world comes from ``rng`` (or streams it spawns)."""
        ...

    def step(self, dt_s: float | None = None) -> None:
        """Advance by ``dt_s`` (a multiple of ``control_dt_s``; None: one control period)."""
        ...

    def observe(self) -> Observation:
        """The world now, as a detector sees it."""
        ...

    def describable_constraints(self) -> Sequence[Constraint]:
        """The sentences a scene description may state of this world (empty: it describes none)."""
        ...

    def close(self) -> None:
        """Release what the world holds (a physics client); calling it again does nothing."""
        ...


WORLD_MEMBERS = (
    "control_dt_s",
    "time_s",
    "disturbances",
    "pending_disturbances",
    "reset",
    "step",
    "observe",
    "describable_constraints",
    "close",
)


def require_world(world: object) -> World:
    """``world`` itself when it has every member of ``World``; else a ``ConfigError`` naming those
    it lacks."""
    missing = [name for name in WORLD_MEMBERS if not hasattr(world, name)]
    if missing or not isinstance(world, World):
        raise ConfigError(
            f"{type(world).__name__} is not a World: it lacks {', '.join(missing) or '(none)'}; "
            "see doremi_bt.world.World for what a world provides"
        )
    return world
