"""The humanoid world: determinism, navigation skills reaching their goals, the assistant pick and
put-down, obstacles and the oracle's predicates."""

import math

import numpy as np
import pytest
from py_trees.common import Status

from doremi_bt.clock import SimClock
from doremi_bt.errors import ConfigError, DetectorError, UnknownNameError, WorldError
from doremi_bt.plan import Constraint
from doremi_bt.skill_check import check_skill
from robots import humanoid_predicates as predicates
from robots.humanoid_config import CAMERA_SIZE_PX
from robots.humanoid_oracle import HumanoidOracle
from robots.humanoid_world import CONTROL_DT_S, HumanoidWorld, HumanoidWorldConfig, ObjectSpec, PlaceSpec
from skills.humanoid import (
    ARRIVE_M,
    HUMANOID_SKILLS,
    GoForward,
    GoTo,
    PickUp,
    PutDown,
    Turn,
    parse_distance_m,
)

SCENE = HumanoidWorldConfig(
    places=(
        PlaceSpec("sofa", (12.0, 4.0)),
        PlaceSpec("gray table", (6.0, -8.0)),
        PlaceSpec("mat", (3, 6), "zone"),
    ),
    objects=(ObjectSpec("box", "sofa"),),
)


@pytest.fixture(scope="module")
def world():
    with HumanoidWorld(SCENE) as w:
        yield w


def tick_skill(world, leaf, max_s):
    clock = SimClock(CONTROL_DT_S)
    leaf.setup(world=world, clock=clock)
    for _ in range(round(max_s / CONTROL_DT_S)):
        leaf.tick_once()
        if leaf.status != Status.RUNNING:
            break
        world.step()
        clock.advance(CONTROL_DT_S)
    return leaf.status


def test_same_seed_same_motion_and_a_different_seed_differs():
    def trace(seed):
        with HumanoidWorld(SCENE) as w:
            w.reset(np.random.default_rng(seed))
            for _ in range(60):
                w.walk_towards((20.0, 5.0))
                w.step()
            return w.torso_position()

    np.testing.assert_array_equal(trace(4), trace(4))
    assert np.linalg.norm(trace(4) - trace(5)) > 1e-6


def test_an_episode_starts_running_and_time_starts_after_the_run_up(world):
    world.reset(np.random.default_rng(0))
    assert world.time_s == 0.0 and world.run_up_attempts >= 1 and not world.fallen
    assert np.linalg.norm(world.torso_velocity()[:2]) > 1.0  # it is already running
    assert world.control_dt_s == pytest.approx(0.0165)


@pytest.mark.parametrize("direction, sign", [("left", 1.0), ("right", -1.0)])
def test_turn_reaches_its_heading(world, direction, sign):
    world.reset(np.random.default_rng(1))
    start = world.yaw_rad()
    leaf = Turn(direction)
    assert tick_skill(world, leaf, 6.0) == Status.SUCCESS, leaf.feedback_message
    turned = (world.yaw_rad() - start + math.pi) % (2 * math.pi) - math.pi
    assert turned == pytest.approx(sign * math.pi / 2, abs=0.35)
    assert not world.fallen


def test_go_to_reaches_the_place_and_go_forward_covers_its_distance(world):
    world.reset(np.random.default_rng(2))
    leaf = GoTo("gray table")  # behind and to the right: it must turn around
    assert tick_skill(world, leaf, 20.0) == Status.SUCCESS, leaf.feedback_message
    assert world.distance_to("gray table") <= ARRIVE_M + 0.05
    assert predicates.at_place(world, "gray table") and not predicates.at_place(world, "sofa")
    start, yaw = world.torso_position()[:2], world.yaw_rad()
    assert tick_skill(world, GoForward("5 m"), 10.0) == Status.SUCCESS
    progress = (world.torso_position()[:2] - start) @ np.array([math.cos(yaw), math.sin(yaw)])
    assert 5.0 <= progress < 6.0
    assert not world.fallen


def test_pick_up_carries_the_box_and_put_down_sets_it_on_the_receptacle(world):
    world.reset(np.random.default_rng(3))
    assert predicates.on(world, "box", "sofa")
    assert tick_skill(world, PickUp("box"), 20.0) == Status.SUCCESS
    assert predicates.holding(world, "box") and not predicates.on(world, "box", "sofa")
    put = PutDown("box", "gray table")
    assert tick_skill(world, put, 30.0) == Status.SUCCESS, put.feedback_message
    for _ in range(30):
        world.step()
    assert predicates.on(world, "box", "gray table") and world.held_object() is None
    assert not world.fallen


def test_a_drop_lets_the_box_fall_to_the_floor_and_is_recorded(world):
    world.reset(np.random.default_rng(4))
    world.attach("box")
    for _ in range(20):
        world.walk_towards((50.0, 0.0))
        world.step()
    world.drop_held("knocked")
    for _ in range(90):
        world.step()
    assert world.held_object() is None
    assert world.position_of("box")[2] < 0.35  # fell from ~0.85 m to the floor (it may lie tilted)
    assert [d.kind for d in world.disturbances] == ["drop"]


def test_a_random_drop_rate_matches_p_per_second():
    config = HumanoidWorldConfig(places=(PlaceSpec("a", (1.0, 0.0)),), objects=(ObjectSpec("box", "a"),))
    drops, steps = 0, 0
    with HumanoidWorld(HumanoidWorldConfig(**{**config.__dict__, "drop_prob_per_s": 1.0})) as w:
        w.reset(np.random.default_rng(5))
        for _ in range(200):  # held objects fall at p·dt per control step
            if w.held_object() is None:
                w.attach("box")
            w.walk_towards((100.0, 0.0))
            w.step()
            steps += 1
        drops = sum(1 for d in w.disturbances if d.kind == "drop")
    expected = steps * CONTROL_DT_S  # p = 1 per second
    assert 0.3 * expected <= drops <= 2.5 * expected


def test_pick_failure_draws_from_the_generator():
    config = HumanoidWorldConfig(
        places=(PlaceSpec("a", (1.0, 0.0)),), objects=(ObjectSpec("box", "a"),), pick_fail_prob=1.0
    )
    with HumanoidWorld(config) as w:
        w.reset(np.random.default_rng(6))
        assert w.attach("box") is False and w.held_object() is None
        assert w.disturbances[-1].kind == "pick_failure"


def test_drop_draws_do_not_shift_the_pick_failures():
    # One stream per kind of draw: carrying the box for a few periods after each pick (a drop draw
    # each) leaves the outcomes of the later picks as they were.
    config = HumanoidWorldConfig(
        places=(PlaceSpec("a", (1.0, 0.0)),),
        objects=(ObjectSpec("box", "a"),),
        drop_prob_per_s=0.5,
        pick_fail_prob=0.5,
    )

    def picks(w, carry_periods):
        w.reset(np.random.default_rng(12))
        outcomes = []
        for _ in range(12):
            outcomes.append(w.attach("box"))
            for _ in range(carry_periods if outcomes[-1] else 0):
                w.walk_towards((100.0, 0.0))
                w.step()
            w.drop_held()
        return outcomes

    with HumanoidWorld(config) as w:
        first = picks(w, 0)
        assert first == picks(w, 5)
    # The comparison means something only if the picks mix hits and misses.
    assert sorted(set(first)) == [False, True], f"pick outcomes did not mix: {first}"


def test_an_obstacle_appears_ahead_and_the_oracle_and_camera_see_it():
    config = HumanoidWorldConfig(obstacle_at_x_m=(4.0,))
    oracle = HumanoidOracle()
    clear = [Constraint("There is no obstacle in front")]
    with HumanoidWorld(config) as w:
        w.reset(np.random.default_rng(7))
        before = w.observe().rgb
        assert oracle.detect(w.observe(), clear) == [True]
        while not w.obstacles():
            w.walk_towards((100.0, w.torso_position()[1]))
            w.step()
        assert oracle.detect(w.observe(), clear) == [False]
        assert predicates.obstacle_in_front(w) == "obstacle 1"
        image = w.observe().rgb
        red = lambda im: int(((im[..., 0] > 150) & (im[..., 1] < 110)).sum())  # noqa: E731
        assert image.shape == (CAMERA_SIZE_PX, CAMERA_SIZE_PX, 3) and red(image) > red(before) + 50
        stale = w.observe()
        w.step()
        with pytest.raises(WorldError, match="stale"):
            _ = stale.rgb


def test_the_oracle_refuses_sentences_and_names_it_cannot_judge(world):
    world.reset(np.random.default_rng(8))
    oracle = HumanoidOracle()
    answers = oracle.detect(
        world, [Constraint("The robot is holding the box"), Constraint("The robot is at the sofa")]
    )
    assert answers == [False, False]
    with pytest.raises(DetectorError, match="cannot read"):
        oracle.detect(world, [Constraint("The robot is happy")])
    with pytest.raises(DetectorError, match="unknown object 'piano'"):
        oracle.detect(world, [Constraint("The robot is holding the piano")])


def test_every_humanoid_skill_passes_the_conformance_check(world):
    world.reset(np.random.default_rng(9))
    args = {
        "go forward": ("2 m",),
        "turn": ("left",),
        "get up": (),
        "go to": ("mat",),
        "pick up": ("box",),
        "put down": ("box", "gray table"),
    }
    for leaf_cls in HUMANOID_SKILLS:
        check_skill(leaf_cls)  # without a world
        passed = check_skill(
            leaf_cls,
            args=args[leaf_cls.skill],
            world=world,
            clock=SimClock(CONTROL_DT_S),
            step_world=lambda w: w.step(),
            max_ticks=40,
        )
        assert "halts exactly once per activation" in passed


def test_bad_arguments_and_configs_are_refused_with_what_is_accepted(world):
    world.reset(np.random.default_rng(10))
    with pytest.raises(ConfigError, match="accepted: a number of metres"):
        GoForward("far").setup(world=world)
    with pytest.raises(ConfigError, match="accepted: left, right"):
        Turn("around").setup(world=world)
    with pytest.raises(UnknownNameError, match="known places"):
        GoTo("moon").setup(world=world)
    assert parse_distance_m("2.5 meters") == 2.5
    with pytest.raises(ConfigError, match="unknown place"):
        HumanoidWorldConfig(places=(PlaceSpec("a", (0, 0)),), objects=(ObjectSpec("box", "b"),))
    with pytest.raises(ConfigError, match="kind"):
        PlaceSpec("a", (0, 0), "cloud")
    with pytest.raises(ConfigError, match="drop_prob_per_s"):
        HumanoidWorldConfig(drop_prob_per_s=2.0)
    with pytest.raises(WorldError, match="reset"):
        HumanoidWorld(HumanoidWorldConfig()).torso_position()
