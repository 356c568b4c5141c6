"""Public, tickable building blocks for arm skills on :class:`robots.arm_world.ArmWorld`.

Each block is a :class:`robots.motions.Motion`: call ``advance()`` once per control period, before
``world.step()``; it sets the arm's joint targets (or the suction) for that period and returns
``"running"``, ``"succeeded"`` or ``"failed"`` (``message`` says why); ``halt()`` holds the arm where
it is. A block reads the world when it first advances, not when it is built, so a
:class:`MotionSequence` of blocks plans each one from where the previous one left the arm:

    MotionSequence(world, [
        MoveTool(world, above(world, "red block", 0.08), "above red block"),
        DescendUntilContact(world, "red block"),
        Lift(world, 0.10),
    ])

Positions are tool-tip positions [m] in the robot-base frame (table top z = 0), the tool pointing
down; a position may be a callable ``(world) -> position`` evaluated when the block starts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from robots.arm_world import ArmWorld
from robots.motions import (
    CONTACT_WAIT_S,
    PICK_OVERSHOOT_M,
    RELEASE_WAIT_S,
    TRANSFER_MIN_S,
    VERTICAL_MIN_S,
    Motion,
)

__all__ = [
    "Attach",
    "DescendUntilContact",
    "Hold",
    "Lift",
    "MotionSequence",
    "MoveBy",
    "MoveJoints",
    "MoveTool",
    "Release",
    "Target",
    "above",
]

Target = np.ndarray | Sequence[float] | Callable[[ArmWorld], np.ndarray]


def above(world: ArmWorld, obj: str, height_m: float) -> Callable[[ArmWorld], np.ndarray]:
    """The tool position ``height_m`` above the top of ``obj``, read when the block starts."""
    world.check_name(obj)

    def position(w: ArmWorld) -> np.ndarray:
        target = w.object_position(obj)
        target[2] = w.top_z(obj) + height_m
        return np.asarray(target)

    return position


def _resolve(target: Target, world: ArmWorld) -> np.ndarray:
    return np.asarray(target(world) if callable(target) else target, dtype=float)


class _PathMotion(Motion):
    """Plans a joint path on its first period, then tracks it; succeeds once it is over."""

    def __init__(self, world: ArmWorld, what: str) -> None:
        super().__init__(world)
        self.what = what

    def _plan(self) -> bool:
        raise NotImplementedError

    def _step(self) -> None:
        if self.phase == "idle":
            if not self._plan():
                return
            self._set_phase("moving", self.what)
        if self.path_over():
            self._succeed(f"done {self.what}")
            return
        self.track()


class MoveTool(_PathMotion):
    """Move the tool tip to ``target`` (tool down) along a smooth, speed-limited joint path; fails
    with an "out of the arm's reach" message when IK finds no solution."""

    def __init__(
        self, world: ArmWorld, target: Target, what: str = "moving", min_duration_s: float = TRANSFER_MIN_S
    ) -> None:
        super().__init__(world, what)
        self.target = target
        self.min_duration_s = min_duration_s

    def _plan(self) -> bool:
        return self.plan_to(_resolve(self.target, self.world), self.what, self.min_duration_s)


class MoveBy(MoveTool):
    """Move the tool tip by ``offset_m`` (x, y, z) from where it is when the block starts."""

    def __init__(
        self,
        world: ArmWorld,
        offset_m: Sequence[float] | np.ndarray,
        what: str = "moving",
        min_duration_s: float = VERTICAL_MIN_S,
    ) -> None:
        offset = np.asarray(offset_m, dtype=float)
        super().__init__(world, lambda w: w.tool_pose().position + offset, what, min_duration_s)


class Lift(MoveBy):
    """Raise the tool tip by ``height_m`` (with whatever the suction holds)."""

    def __init__(self, world: ArmWorld, height_m: float, what: str = "lifting") -> None:
        super().__init__(world, (0.0, 0.0, height_m), what)


class MoveJoints(_PathMotion):
    """Joint-space interpolation to ``q`` [rad] (6 joints), speed-limited, from the current targets."""

    def __init__(self, world: ArmWorld, q: Sequence[float] | np.ndarray, what: str = "joint move") -> None:
        super().__init__(world, what)
        self.q = np.asarray(q, dtype=float)

    def _plan(self) -> bool:
        self.plan_joints(self.q)
        return True


class DescendUntilContact(Motion):
    """Suction on, lower the tool onto the top of ``obj`` (aiming ``PICK_OVERSHOOT_M`` below it);
    succeeds the period the cup holds ``obj``, fails when it grabs another block or touches
    nothing ``CONTACT_WAIT_S`` after the descent ended."""

    def __init__(self, world: ArmWorld, obj: str) -> None:
        super().__init__(world)
        self.obj = world.check_name(obj)

    def _step(self) -> None:
        world, obj = self.world, self.obj
        if self.phase == "idle":
            target = world.object_position(obj)
            target[2] = world.top_z(obj) - PICK_OVERSHOOT_M
            if not self.plan_to(target, f"down on {obj}"):
                return
            world.set_suction(True)
            self._set_phase("descend", f"descending to {obj}")
        held = world.held_object()
        if held is not None and held != obj:
            self._fail(f"suction grabbed {held} instead of {obj}")
        elif held == obj:
            world.hold_arm()
            self._succeed(f"holding {obj}")
        elif self.path_over(CONTACT_WAIT_S):
            self._fail(f"nothing was grasped: no contact with {obj} after descent")
        else:
            self.track()


class _Wait(Motion):
    """Holds the arm still for ``duration_s`` after ``_begin()``."""

    duration_s = 0.0

    def _begin(self) -> None:
        self.world.hold_arm()

    def _done(self) -> bool:
        return self.world.time_s - self._phase_start_s >= self.duration_s - 1e-9

    def _step(self) -> None:
        if self.phase == "idle":
            self._begin()
            self._set_phase("waiting", self.message)
        if self.status == "running" and self._done():
            self._succeed(self.message)


class Hold(_Wait):
    """Hold the arm still for ``duration_s``."""

    def __init__(self, world: ArmWorld, duration_s: float) -> None:
        super().__init__(world)
        self.duration_s = duration_s
        self.message = f"holding still for {duration_s:g} s"


class Release(_Wait):
    """Switch the suction off and wait ``wait_s`` for the block to come free."""

    def __init__(self, world: ArmWorld, wait_s: float = RELEASE_WAIT_S) -> None:
        super().__init__(world)
        self.duration_s = wait_s
        self.message = "releasing"

    def _begin(self) -> None:
        super()._begin()
        self.world.set_suction(False)


class Attach(_Wait):
    """Switch the suction on where the tool is; fails if it holds nothing after ``wait_s``."""

    def __init__(self, world: ArmWorld, wait_s: float = RELEASE_WAIT_S) -> None:
        super().__init__(world)
        self.duration_s = wait_s
        self.message = "attaching"

    def _begin(self) -> None:
        super()._begin()
        self.world.set_suction(True)

    def _done(self) -> bool:
        if self.world.held_object() is not None:
            return True
        if super()._done():
            self._fail("nothing was grasped: the suction touches no block")
        return False


Step = Motion | Callable[[], Motion]


class MotionSequence(Motion):
    """Runs ``steps`` one after another, each a motion or a callable returning one (built when its
    turn comes). When one succeeds the next starts in the same control period; the first failure
    fails the sequence with that step's message. ``index`` is the step running now."""

    def __init__(self, world: ArmWorld, steps: Sequence[Step]) -> None:
        super().__init__(world)
        self.steps = list(steps)
        self.index = 0
        self.current: Motion | None = None

    def _step(self) -> None:
        while self.index < len(self.steps):
            if self.current is None:
                step = self.steps[self.index]
                self.current = step if isinstance(step, Motion) else step()
            status = self.current.advance()
            self.message = self.current.message
            self.phase = f"step {self.index + 1} of {len(self.steps)}"
            if status == "running":
                return
            if status == "failed":
                self._fail(self.current.message)
                return
            self.index += 1
            self.current = None
        self._succeed(self.message)

    def halt(self) -> None:
        if self.current is not None:
            self.current.halt()
        super().halt()
