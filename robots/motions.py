"""Non-blocking pick and place motions for :class:`robots.arm_world.ArmWorld`.

A motion is a small state machine. Call :meth:`advance` once per control period, **before**
``world.step()``; it sets the arm's joint targets for that period and returns ``"running"``,
``"succeeded"`` or ``"failed"``. :meth:`halt` stops the arm where it is at any time, so a detector
can interrupt a motion mid-way.

Waypoints come from the world's IK back-end (tool pointing down, fixed yaw); between waypoints the
joints follow a cubic (smoothstep) profile whose duration respects a joint-speed limit, stretched
by the world's ``motion_time_scale`` (the task's ``timing``: 1 is the limits below).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from doremi_bt.errors import WorldError
from robots.arm_config import ARM_MIN_REACH_M, ARM_REACH_M
from robots.arm_config import TABLE_TOP_Z_M as TABLE_TOP_Z_M
from robots.arm_world import (
    BLOCK_HALF_M,
    FIXTURE_HALF_M,
    LAYOUT_X_M,
    LAYOUT_Y_M,
    TOOL_DOWN_ROTATION,
    ArmWorld,
)
from robots.ik import Pose

__all__ = [
    "MOTION_STATUSES",
    "TABLE",
    "JointPath",
    "Motion",
    "PickMotion",
    "PlaceMotion",
    "free_table_spot",
    "reach_problem",
]

MOTION_STATUSES: tuple[str, ...] = ("running", "succeeded", "failed")
TABLE = "table"  # a place receptacle: the free table spot farthest from the other objects

MAX_JOINT_SPEED_RAD_S = 2.0  # [rad/s] mean speed of the fastest joint over a segment
MAX_TOOL_SPEED_M_S = 0.6  # [m/s] mean tool speed over a segment
TRANSFER_MIN_S = 0.6  # [s] shortest move to above a block / receptacle
VERTICAL_MIN_S = 0.35  # [s] shortest descent, lift or retreat
APPROACH_HEIGHT_M = 0.08  # [m] tool tip above the block top before descending (pick)
PICK_OVERSHOOT_M = 0.01  # [m] the pick descent aims this far below the block top
CONTACT_WAIT_S = 0.15  # [s] extra time at the bottom of a pick descent before giving up
LIFT_HEIGHT_M = 0.10  # [m] lift after a pick
PLACE_ABOVE_M = 0.06  # [m] held block bottom above the receptacle top before descending
PLACE_CLEARANCE_M = 0.004  # [m] gap between the held block and the receptacle top at release
SETTLE_S = 0.05  # [s] pause at the bottom of a place descent
RELEASE_WAIT_S = 0.1  # [s] wait after switching the suction off
RETREAT_HEIGHT_M = 0.08  # [m] retreat after a place
MOVED_TOL_M = 0.01  # [m] a block this far from where a pick's descent aimed has moved away


def reach_problem(world: ArmWorld, name: str) -> str:
    """Why the arm cannot get at ``name`` where it is (off the table, beyond or inside the arm's
    reach), as the failed step reports it; "" when it can."""
    off = world.off_table(name)
    if off:
        return off
    x, y, _z = world.object_position(name)
    distance = float(np.hypot(x, y))
    if distance > ARM_REACH_M:
        return f"{name} is out of reach ({distance:.2f} m from the base; reach {ARM_REACH_M:.2f} m)"
    if distance < ARM_MIN_REACH_M:
        return (
            f"{name} is out of reach, too close to the base ({distance:.2f} m from it; "
            f"the arm reaches from {ARM_MIN_REACH_M:.2f} m)"
        )
    return ""


@dataclass(frozen=True)
class JointPath:
    """Joint-space smoothstep from ``q0`` to ``q1`` [rad] starting at sim time ``t0_s`` [s]:
    ``at(t_s)`` is the joint target at any time (clamped to the ends)."""

    q0: np.ndarray
    q1: np.ndarray
    t0_s: float
    duration_s: float

    def at(self, t_s: float) -> np.ndarray:
        s = float(np.clip((t_s - self.t0_s) / self.duration_s, 0.0, 1.0))
        return np.asarray(self.q0 + (3 * s * s - 2 * s**3) * (self.q1 - self.q0))

    def end_s(self) -> float:
        return self.t0_s + self.duration_s


_Segment = JointPath  # the name this had while private


class Motion:
    """Shared machinery: segments, tracking, halting, status.

    A new motion subclasses this and implements ``_step()`` (one control period, called by
    :meth:`advance` while running) with :meth:`plan_to` (a joint path to a tool position, tool
    down), :meth:`track` (command the coming period of it), :meth:`path_over`, and
    ``_succeed(message)`` / ``_fail(message)``; ``robots.arm_motions`` has ready-made ones.
    """

    def __init__(self, world: ArmWorld) -> None:
        self.world = world
        self.phase = "idle"
        self.message = "not started"
        self.status = "running"
        self._segment: JointPath | None = None
        self._phase_start_s = 0.0
        self._halted = False

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(phase={self.phase!r}, status={self.status!r}, message={self.message!r})"
        )

    # -- public
    def advance(self) -> str:
        """Advance one control period; returns ``"running" | "succeeded" | "failed"``."""
        if self.status != "running":
            return self.status
        self._step()
        return self.status

    def halt(self) -> None:
        """Stop the arm where it is (hold the measured joints). Idempotent; suction unchanged."""
        if self._halted:
            return
        self._halted = True
        with contextlib.suppress(WorldError):  # a closed or never-reset world has no arm to stop
            self.world.hold_arm()
        if self.status == "running":
            self.status = "failed"
            self.message = f"halted while {self.message}" if self.phase != "idle" else "halted before start"
            self.phase = "halted"

    # -- for subclasses
    def _step(self) -> None:
        raise NotImplementedError

    def _tool_rise_m(self, since_z: float | None) -> float:
        """How far the tool tip is above the height ``since_z`` (0 while that is not yet known)."""
        return 0.0 if since_z is None else float(self.world.tool_pose().position[2] - since_z)

    def _set_phase(self, phase: str, message: str) -> None:
        self.phase = phase
        self.message = message
        self._phase_start_s = self.world.time_s

    def _fail(self, message: str) -> None:
        self.status = "failed"
        self.phase = "failed"
        self.message = message
        self.world.hold_arm()

    def _succeed(self, message: str) -> None:
        self.status = "succeeded"
        self.phase = "done"
        self.message = message

    def plan_to(self, tip_position: np.ndarray, what: str, min_duration_s: float = VERTICAL_MIN_S) -> bool:
        """Start a joint path from the current joint targets to the tool tip at ``tip_position``
        [m] pointing down; on no IK solution fail the motion (naming ``what``) and return False."""
        world = self.world
        q_start = world.arm_targets
        result = world.ik.solve(Pose(tip_position, TOOL_DOWN_ROTATION), q_start)
        if not result.converged or result.position_error_m > 2e-3:
            distance_m = float(np.hypot(tip_position[0], tip_position[1]))
            self._fail(
                f"out of the arm's reach: no IK solution for the tool {what} at "
                f"{np.round(tip_position, 2).tolist()} m ({distance_m:.2f} m from the base)"
            )
            return False
        dq = float(np.max(np.abs(result.q - q_start)))
        distance = float(np.linalg.norm(tip_position - world.tool_pose().position))
        duration = max(min_duration_s, dq / MAX_JOINT_SPEED_RAD_S, distance / MAX_TOOL_SPEED_M_S)
        duration *= world.config.motion_time_scale  # the task's timing (1 = these limits)
        # Round up to whole control periods so the segment ends exactly on a step.
        dt = world.config.control_dt_s
        duration = float(np.ceil(duration / dt - 1e-9) * dt)
        self._segment = JointPath(q_start, result.q, world.time_s, duration)
        return True

    def plan_joints(self, q_goal: np.ndarray, min_duration_s: float = VERTICAL_MIN_S) -> None:
        """Start a joint path from the current joint targets to ``q_goal`` [rad] (speed-limited)."""
        world = self.world
        q_start = world.arm_targets
        dq = float(np.max(np.abs(np.asarray(q_goal) - q_start)))
        dt = world.config.control_dt_s
        duration = max(min_duration_s, dq / MAX_JOINT_SPEED_RAD_S) * world.config.motion_time_scale
        duration = float(np.ceil(duration / dt - 1e-9) * dt)
        self._segment = JointPath(q_start, np.asarray(q_goal, dtype=float), world.time_s, duration)

    def track(self) -> bool:
        """Command the arm for the coming period; True once the segment's end is commanded."""
        assert self._segment is not None
        world = self.world
        dt = world.config.control_dt_s
        t_now, t_next = world.time_s, world.time_s + dt
        q_next = self._segment.at(t_next)
        qd = (q_next - self._segment.at(t_now)) / dt
        world.set_arm_targets(q_next, qd)
        return t_next >= self._segment.end_s() - 1e-9

    def path_over(self, extra_s: float = 0.0) -> bool:
        """True once the sim time is ``extra_s`` past the end of the current joint path."""
        assert self._segment is not None
        return self.world.time_s >= self._segment.end_s() + extra_s - 1e-9

    # The names these had while private (PickMotion and PlaceMotion use them).
    _plan_to = plan_to
    _track = track
    _segment_over = path_over


class PickMotion(Motion):
    """Approach above ``obj``, descend until the suction grabs it, lift.

    Phases: ``approach`` → ``descend`` → ``lift`` → ``done`` (or ``failed`` / ``halted``).
    An unknown ``obj`` raises :class:`doremi_bt.errors.UnknownNameError` here.
    """

    def __init__(self, world: ArmWorld, obj: str) -> None:
        super().__init__(world)
        self.obj = world.check_name(obj)
        self._grasp_tool_z: float | None = None
        self._aim_xy = np.zeros(2)  # [m] where the descent aimed

    def _why_no_contact(self) -> str:
        """The cause of a descent that touched nothing: the block left, moved, or is tilted."""
        world, obj = self.world, self.obj
        problem = reach_problem(world, obj)
        if problem:
            return problem
        moved = float(np.linalg.norm(world.object_position(obj)[:2] - self._aim_xy))
        if moved > MOVED_TOL_M:
            return f"{obj} moved {moved * 100:.1f} cm from where the descent aimed; no contact with it"
        return f"no contact with {obj} after descent"

    @property
    def lifted_m(self) -> float:
        """How far the tool has risen since the grasp (0 before it)."""
        return self._tool_rise_m(self._grasp_tool_z)

    def _clearance_below(self, obj: str) -> float:
        """Gap between the held block's bottom and the top of whatever is under it (or the table)."""
        world = self.world
        xy, bottom = world.object_position(obj)[:2], world.bottom_z(obj)
        tops = [0.0]
        for other in world.object_names():
            reach = BLOCK_HALF_M + (BLOCK_HALF_M if world.is_block(other) else FIXTURE_HALF_M)
            under = np.all(np.abs(world.object_position(other)[:2] - xy) < reach)
            if other != obj and under and world.top_z(other) <= bottom + 1e-3:
                tops.append(world.top_z(other))
        return bottom - max(tops)

    def _step(self) -> None:
        world, obj = self.world, self.obj
        if self.phase == "idle":
            if not world.is_block(obj):
                self._fail(f"{obj} cannot be picked; pickable: {list(world.block_names())}")
                return
            held = world.held_object()
            if held == obj:  # lift it clear, as a pick would have: then the camera sees it is held
                clearance = self._clearance_below(obj)
                if clearance >= LIFT_HEIGHT_M - 1e-3:
                    self._succeed(f"already holding {obj}")
                    return
                target = world.tool_pose().position.copy()
                self._grasp_tool_z = float(target[2])  # the hold shows anew as the block rises
                target[2] += LIFT_HEIGHT_M - clearance
                if not self._plan_to(target, f"lifting {obj}"):
                    return
                self._set_phase("lift", f"lifting {obj}, already held")
                self._track()
                return
            if held is not None:
                self._fail(f"cannot pick {obj}: already holding {held}")
                return
            problem = reach_problem(world, obj)
            if problem:
                self._fail(f"cannot pick {obj}: {problem}")
                return
            target = world.object_position(obj)
            target[2] = world.top_z(obj) + APPROACH_HEIGHT_M
            if not self._plan_to(target, f"above {obj}", TRANSFER_MIN_S):
                return
            self._set_phase("approach", f"approaching {obj}")
        if self.phase == "approach":
            if self._track():
                target = world.object_position(obj)
                target[2] = world.top_z(obj) - PICK_OVERSHOOT_M
                if not self._plan_to(target, f"down on {obj}"):
                    return
                self._aim_xy = target[:2].copy()
                world.set_suction(True)
                self._set_phase("descend", f"descending to {obj}")
            return
        if self.phase == "descend":
            held = world.held_object()
            if held is not None and held != obj:
                self._fail(f"suction grabbed {held} instead of {obj}")
                return
            if held == obj:
                world.hold_arm()
                self._segment = None
                target = world.tool_pose().position.copy()
                self._grasp_tool_z = float(target[2])
                target[2] += LIFT_HEIGHT_M
                if not self._plan_to(target, f"lifting {obj}"):
                    return
                self._set_phase("lift", f"lifting {obj}")
                self._track()
                return
            if self._segment_over(CONTACT_WAIT_S):
                self._fail(f"nothing was grasped: {self._why_no_contact()}")
                return
            self._track()
            return
        if self.phase == "lift":
            # Open loop from here, like the paper's primitives: a block lost during the lift goes
            # unnoticed by the motion; noticing it is the detector's job.
            if self._segment_over():
                self._succeed(f"picked {obj}")
                return
            self._track()


def free_table_spot(world: ArmWorld, moving: str) -> np.ndarray:
    """The table point in the layout area farthest from every other block and the fixture.

    Deterministic (a fixed grid), so putting a block down draws nothing from the generator.
    """
    others = [world.object_position(n)[:2] for n in world.object_names() if n != moving]
    xs = np.linspace(LAYOUT_X_M[0], LAYOUT_X_M[1], 7)
    ys = np.linspace(LAYOUT_Y_M[0], LAYOUT_Y_M[1], 13)
    grid = np.array([(x, y) for x in xs for y in ys])
    if others:
        clearance = np.min(np.linalg.norm(grid[:, None, :] - np.array(others)[None, :, :], axis=2), axis=1)
        best = grid[int(np.argmax(clearance))]
    else:
        best = grid[len(grid) // 2]
    return np.array([best[0], best[1], TABLE_TOP_Z_M])


class PlaceMotion(Motion):
    """Carry the held ``obj`` above ``receptacle`` (a block, ``"fixture"`` or ``"table"``), lower it,
    release, retreat. The motion is open loop once it has started: a block dropped on the way goes
    unnoticed here (the detector's job), and the release then lets go of nothing.

    Phases: ``move_above`` → ``descend`` → ``release`` → ``retreat`` → ``done``. The world's place
    noise is drawn on the first :meth:`advance`. Unknown names raise
    :class:`doremi_bt.errors.UnknownNameError` here.
    """

    def __init__(self, world: ArmWorld, obj: str, receptacle: str) -> None:
        super().__init__(world)
        self.obj = world.check_name(obj)
        self.receptacle = TABLE if receptacle == TABLE else world.check_name(receptacle)
        self.offset_m = np.zeros(2)
        self._grip_offset = np.zeros(3)  # held block centre minus tool tip [m]
        self._table_spot: np.ndarray | None = None
        self._release_tool_z: float | None = None  # [m] tool height at release, once descending

    @property
    def retreated_m(self) -> float:
        """How far the tool has risen since the release (0 before the retreat)."""
        return self._tool_rise_m(self._release_tool_z) if self.phase in ("retreat", "done") else 0.0

    @property
    def clearance_m(self) -> float:
        """While lowering: how far the held block's bottom is above where it will be released
        (inf in every other phase)."""
        if self.phase != "descend":
            return float("inf")
        return max(self._tool_rise_m(self._release_tool_z), 0.0) + PLACE_CLEARANCE_M

    def _receptacle_top(self) -> np.ndarray:
        """Centre of the receptacle's top face [m]; on the table, a free spot chosen once."""
        world = self.world
        if self.receptacle == TABLE:
            if self._table_spot is None:
                self._table_spot = free_table_spot(world, self.obj)
            return self._table_spot.copy()
        top = world.object_position(self.receptacle)
        top[2] = world.top_z(self.receptacle)
        return top

    def _block_target(self, above_m: float) -> np.ndarray:
        """Tool-tip position that puts the held block's bottom ``above_m`` over the receptacle top."""
        centre = self._receptacle_top()
        centre[:2] += self.offset_m
        centre[2] += BLOCK_HALF_M + above_m
        return centre - self._grip_offset

    def _step(self) -> None:
        world, obj, rec = self.world, self.obj, self.receptacle
        if self.phase == "idle":
            held = world.held_object()
            if held is None:
                self._fail(f"nothing is held; cannot place {obj} on {rec}")
                return
            if held != obj:
                self._fail(f"holding {held}, not {obj}; cannot place {obj} on {rec}")
                return
            if rec == obj:
                self._fail(f"cannot place {obj} on itself")
                return
            problem = "" if rec == TABLE else reach_problem(world, rec)
            if problem:
                self._fail(f"cannot place {obj} on {rec}: {problem}")
                return
            self.offset_m = np.zeros(2) if rec == TABLE else world.sample_place_offset(obj, rec)
            self._grip_offset = world.object_position(obj) - world.tool_pose().position
            if not self._plan_to(self._block_target(PLACE_ABOVE_M), f"above {rec}", TRANSFER_MIN_S):
                return
            self._set_phase("move_above", f"moving {obj} above {rec}")
        if self.phase == "move_above":
            if self._track():
                release = self._block_target(PLACE_CLEARANCE_M)
                if not self._plan_to(release, f"lowering {obj} onto {rec}"):
                    return
                self._release_tool_z = float(release[2])
                self._set_phase("descend", f"lowering {obj} onto {rec}")
            return
        if self.phase == "descend":
            if self._segment_over(SETTLE_S):
                world.set_suction(False)
                self._set_phase("release", f"releasing {obj} on {rec}")
                return
            self._track()
            return
        if self.phase == "release":
            if world.time_s - self._phase_start_s >= RELEASE_WAIT_S - 1e-9:
                target = world.tool_pose().position.copy()
                target[2] += RETREAT_HEIGHT_M
                if not self._plan_to(target, "retreating"):
                    return
                self._set_phase("retreat", f"retreating from {rec}")
                self._track()
            return
        if self.phase == "retreat":
            if self._segment_over():
                self._succeed(f"placed {obj} on {rec}")
                return
            self._track()
