"""Humanoid skills: navigation on the running policy, and the assistant pick and put-down.

Every leaf sets the world's walk command once per tick (one control period) and never blocks.
The policy cannot stand still, so ``halt`` cannot stop the humanoid: it switches to the world's
safe gait, a slow circle on the spot (:meth:`HumanoidWorld.hold_gait`), which the next skill
replaces. Skills are open loop like the arm's: a pick that missed still reports success, and a
dropped box is the detector's to notice. Every skill but "Get up" fails once the humanoid has
fallen (its own sensors then state "the robot is not standing"), and when it runs past its own
time budget. A pick attaches an object only once it is at rest (a dropped box still falling or
sliding is waited for).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
from py_trees.common import Status

from doremi_bt.errors import ConfigError
from doremi_bt.facts import Fact
from doremi_bt.skill import SkillLeaf, SkillRegistry
from robots.humanoid_world import HumanoidWorld

__all__ = [
    "HUMANOID_SKILLS",
    "REACH_M",
    "GetUp",
    "GoForward",
    "GoTo",
    "PickUp",
    "PutDown",
    "Turn",
    "parse_distance_m",
]

LOOKAHEAD_M = 4.0  # [m] the walk target leads the humanoid by this along its line
ARRIVE_M = 1.0  # [m] "go to" ends this close to the place's centre
REACH_M = 0.8  # [m] the assistant pick/put-down acts when the torso is this close
HANDLING_S = 1.0  # [s] a pick lifts, a put-down lowers, for this long while the gait circles
TURN_ANGLE_RAD = math.pi / 2
TURN_TOLERANCE_RAD = 0.3
TURN_BUDGET_S = 5.0  # [s]
GET_UP_BUDGET_S = 6.0  # [s] a humanoid still down after this has not got up
REST_SPEED_M_S = 0.05  # [m/s] an object slower than this is at rest: the pick may attach it
NOMINAL_SPEED_M_S = 1.5  # [m/s] a slow estimate of the gait (~2.7 m/s) for time budgets
EXTRA_BUDGET_S = 10.0  # [s] allowance for turning towards the goal and circling
_DISTANCE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(m|meters?|metres?)?\s*$", re.IGNORECASE)
DISTANCE_FORMS = "a number of metres such as '3 m', '2.5 meters' or '10'"
DIRECTIONS = ("left", "right")


def parse_distance_m(text: str) -> float:
    """``"3 m"`` -> 3.0; raise :class:`ConfigError` on anything else."""
    found = _DISTANCE.match(text)
    if found is None or not 0.0 < float(found.group(1)) <= 200.0:
        raise ConfigError(
            f"go forward distance {text!r} not understood; accepted: {DISTANCE_FORMS}, up to 200 m"
        )
    return float(found.group(1))


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


class _HumanoidSkill(SkillLeaf):
    """Shared ticking: fail on a fall or past the budget, else one period of :meth:`drive`."""

    world: HumanoidWorld
    budget_s: float = 30.0

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.validate()

    def validate(self) -> None:
        """Check the arguments against the world, so a bad name fails when the plan is compiled."""

    fails_when_fallen = True

    def update(self) -> Status:
        if self.fails_when_fallen and self.world.fallen:
            self.feedback_message = "the humanoid has fallen"
            return Status.FAILURE
        elapsed = self.world.time_s - self._started_world_s
        if elapsed > self.budget_s:
            self.feedback_message = f"gave up after {elapsed:.1f} s (budget {self.budget_s:.0f} s)"
            return Status.FAILURE
        return self.drive()

    def start(self) -> None:
        self._started_world_s = self.world.time_s
        self.begin()

    def begin(self) -> None:
        """Set the skill's goal from the world as it is now."""

    def drive(self) -> Status:
        raise NotImplementedError

    def halt(self, new_status: Status) -> None:
        if self.world is not None:
            self.world.hold_gait()


class GoForward(_HumanoidSkill):
    """Run straight ahead along the heading at the start, for the given distance."""

    skill = "go forward"
    template = "Go forward {distance}"

    def validate(self) -> None:
        self.distance_m = parse_distance_m(self.args[0])
        self.budget_s = self.distance_m / NOMINAL_SPEED_M_S + EXTRA_BUDGET_S

    def begin(self) -> None:
        self.origin = self.world.torso_position()[:2].copy()
        yaw = self.world.yaw_rad()
        self.heading = np.array([math.cos(yaw), math.sin(yaw)])

    def drive(self) -> Status:
        progress = float((self.world.torso_position()[:2] - self.origin) @ self.heading)
        self.feedback_message = f"{progress:.1f} of {self.distance_m:g} m"
        if progress >= self.distance_m:
            return Status.SUCCESS
        # Pure pursuit of a point ahead on the start line pulls any sideways drift back onto it.
        self.world.walk_towards(self.origin + (max(progress, 0.0) + LOOKAHEAD_M) * self.heading)
        return Status.RUNNING


class Turn(_HumanoidSkill):
    """Turn 90° left or right while running (it cannot turn on the spot)."""

    skill = "turn"
    template = "Turn {direction}"
    budget_s = TURN_BUDGET_S

    def validate(self) -> None:
        direction = self.args[0].strip().lower()
        if direction not in DIRECTIONS:
            raise ConfigError(f"turn direction {self.args[0]!r} unknown; accepted: {', '.join(DIRECTIONS)}")
        self.sign = 1.0 if direction == "left" else -1.0

    def begin(self) -> None:
        self.goal_yaw = _wrap(self.world.yaw_rad() + self.sign * TURN_ANGLE_RAD)

    def drive(self) -> Status:
        error = _wrap(self.world.yaw_rad() - self.goal_yaw)
        self.feedback_message = f"{math.degrees(error):+.0f}° from the goal heading"
        if abs(error) < TURN_TOLERANCE_RAD:
            return Status.SUCCESS
        x, y, _ = self.world.torso_position()
        goal = (x + LOOKAHEAD_M * math.cos(self.goal_yaw), y + LOOKAHEAD_M * math.sin(self.goal_yaw))
        self.world.walk_towards(goal)
        return Status.RUNNING


class GetUp(_HumanoidSkill):
    """Let the policy get the fallen humanoid up (it was trained to): run towards a point ahead
    until the torso is back above the standing height, within :data:`GET_UP_BUDGET_S`."""

    skill = "get up"
    template = "Get up"
    budget_s = GET_UP_BUDGET_S
    fails_when_fallen = False

    def drive(self) -> Status:
        if not self.world.fallen:
            self.feedback_message = "standing"
            return Status.SUCCESS
        self.feedback_message = f"down for {self.world.time_s - self._started_world_s:.1f} s"
        x, y, _ = self.world.torso_position()
        yaw = self.world.yaw_rad()
        self.world.walk_towards((x + LOOKAHEAD_M * math.cos(yaw), y + LOOKAHEAD_M * math.sin(yaw)))
        return Status.RUNNING

    def achieves(self) -> frozenset[Fact]:
        return frozenset({Fact("standing")})


class GoTo(_HumanoidSkill):
    """Run to a place: within 1 m of a table or zone, or across a finish line."""

    skill = "go to"
    template = "Go to the {place}"

    def validate(self) -> None:
        self.place = self.world.check_place(self.args[0])

    def begin(self) -> None:
        self.budget_s = self.world.distance_to(self.place.name) / NOMINAL_SPEED_M_S + EXTRA_BUDGET_S

    def drive(self) -> Status:
        distance = self.world.distance_to(self.place.name)
        self.feedback_message = f"{distance:.1f} m to go"
        if self.place.kind == "line":
            if distance <= 0.0:
                return Status.SUCCESS
            _, y, _ = self.world.torso_position()
            self.world.walk_towards((self.place.xy_m[0] + LOOKAHEAD_M, y))  # straight across the line
            return Status.RUNNING
        if distance <= ARRIVE_M:
            return Status.SUCCESS
        self.world.walk_towards(self.place.xy_m)
        return Status.RUNNING

    def achieves(self) -> frozenset[Fact]:
        return frozenset({Fact("at", (self.args[0],))})


class PickUp(_HumanoidSkill):
    """Run to the object and, within reach, have the assistant primitive put it in the hands.

    The pick may miss (the world's pick failure); the skill reports success either way."""

    skill = "pick up"
    template = "Pick up the {obj}"

    def validate(self) -> None:
        self.world.check_object(self.args[0])

    def begin(self) -> None:
        self.budget_s = self.world.distance_to(self.args[0]) / NOMINAL_SPEED_M_S + EXTRA_BUDGET_S
        self.reached_s: float | None = None

    def drive(self) -> Status:
        obj = self.args[0]
        if self.reached_s is not None:  # lifting while the gait circles the spot
            if self.world.time_s - self.reached_s >= HANDLING_S - 1e-9:
                return Status.SUCCESS
            return Status.RUNNING
        held = self.world.held_object()
        if held is not None:
            self.feedback_message = f"the hands already hold the {held}"
            return Status.SUCCESS if held == obj else Status.FAILURE
        distance = self.world.distance_to(obj)
        speed = self.world.object_speed(obj)
        if distance <= REACH_M and speed >= REST_SPEED_M_S:  # still falling or sliding: wait
            self.feedback_message = f"waiting for the {obj} to come to rest ({speed:.2f} m/s)"
            self.world.walk_towards(self.world.position_of(obj)[:2])
            return Status.RUNNING
        if distance <= REACH_M:
            grabbed = self.world.attach(obj)
            self.feedback_message = f"picked the {obj}" if grabbed else f"reached for the {obj}"
            self.reached_s = self.world.time_s
            self.world.hold_gait()
            return Status.RUNNING
        self.feedback_message = f"{distance:.1f} m to the {obj}"
        self.world.walk_towards(self.world.position_of(obj)[:2])
        return Status.RUNNING

    def achieves(self) -> frozenset[Fact]:
        return frozenset({Fact("holding", (self.args[0],))})


class PutDown(_HumanoidSkill):
    """Run to the receptacle and, within reach, set the carried object on it."""

    skill = "put down"
    template = "Put down the {obj} on the {receptacle}"

    def validate(self) -> None:
        self.world.check_object(self.args[0])
        place = self.world.check_place(self.args[1])
        if place.kind == "line":
            raise ConfigError(f"cannot put anything on {place.name!r}: it is a line, not a table or zone")

    def begin(self) -> None:
        self.budget_s = self.world.distance_to(self.args[1]) / NOMINAL_SPEED_M_S + EXTRA_BUDGET_S
        self.reached_s: float | None = None
        self.released = False

    def drive(self) -> Status:
        obj, receptacle = self.args
        held = self.world.held_object()
        if held is not None and held != obj:
            self.feedback_message = f"the hands hold the {held}, not the {obj}"
            return Status.FAILURE
        if self.reached_s is None:
            distance = self.world.distance_to(receptacle)
            if distance > REACH_M:
                self.feedback_message = f"{distance:.1f} m to the {receptacle}"
                self.world.walk_towards(self.world.position_of(receptacle)[:2])
                return Status.RUNNING
            self.reached_s = self.world.time_s
            self.world.hold_gait()
        if self.world.time_s - self.reached_s < HANDLING_S - 1e-9:  # lowering while circling
            return Status.RUNNING
        if held == obj:
            self.world.place_held(receptacle)
            self.feedback_message = f"put the {obj} on the {receptacle}"
        else:  # open loop: the primitive opens empty hands
            self.feedback_message = f"put down empty hands at the {receptacle}"
        self.released = True
        return Status.SUCCESS

    def achieves(self) -> frozenset[Fact]:
        obj, receptacle = self.args
        return frozenset({Fact("on", (obj, receptacle)), Fact("in", (obj, receptacle))})

    def ended_facts(self) -> frozenset[Fact]:
        released = getattr(self, "released", False)
        return frozenset({Fact("holding", (self.args[0],))}) if released else frozenset()


HUMANOID_SKILLS = SkillRegistry([GoForward, Turn, GetUp, GoTo, PickUp, PutDown], name="humanoid skills")
