"""The tabletop world: config validation, determinism, suction, drops, knocks, camera."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from doremi_bt.errors import ConfigError, UnknownNameError, WorldError
from robots.arm_world import (
    BLOCK_HALF_M,
    CAMERA_SIZE_PX,
    HOME_Q,
    ArmObservation,
    ArmWorld,
    ArmWorldConfig,
    Disturbance,
)
from robots.motions import PickMotion


@pytest.fixture(scope="module")
def world() -> Iterator[ArmWorld]:
    with ArmWorld() as w:
        yield w


def run(motion: PickMotion, world: ArmWorld, limit_steps: int = 200) -> str:
    for _ in range(limit_steps):
        status = motion.advance()
        if status != "running":
            return status
        world.step()
    raise AssertionError(f"{motion} still running after {limit_steps} steps")


def snapshot(world: ArmWorld) -> np.ndarray:
    parts = [world.arm_joint_positions(), world.arm_joint_velocities()]
    for name in world.object_names():
        pose = world.object_pose(name)
        parts += [pose.position, pose.rotation.ravel(), world.object_velocity(name)]
    return np.concatenate(parts)


# ---------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("block_colors", ()),
        ("block_colors", ("red", "mauve")),
        ("block_colors", ("red", "red")),
        ("block_colors", ("brown", "red", "green", "blue", "yellow", "brown")),
        ("drop_prob_per_s", -0.1),
        ("drop_prob_per_s", 1.5),
        ("place_noise_cm", 11.0),
        ("camera_size_px", 8),
        ("camera_size_px", 1024),
        ("ik", "ikfast"),
        ("control_dt_s", 0.051),
        ("control_dt_s", 0.0),
    ],
)
def test_config_rejects_out_of_range_values(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        ArmWorldConfig(**{field: value})  # type: ignore[arg-type]


def test_config_defaults_and_substeps() -> None:
    config = ArmWorldConfig()
    assert config.block_colors == ("brown", "red", "green")
    assert config.substeps == 12
    assert ArmWorldConfig(control_dt_s=1 / 240).substeps == 1
    assert (
        ArmWorldConfig(block_colors=("brown", "red", "green", "blue", "yellow")).block_colors[-1] == "yellow"
    )


def test_use_before_reset_is_a_world_error() -> None:
    with ArmWorld() as w, pytest.raises(WorldError, match="reset"):
        w.step()
    with pytest.raises(WorldError, match="closed"):
        w.reset(np.random.default_rng(0))


# ---------------------------------------------------------------- layout and determinism
def test_reset_layout_is_reproducible_and_seed_dependent(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(1))
    first = {n: world.object_position(n) for n in world.object_names()}
    world.reset(np.random.default_rng(1))
    again = {n: world.object_position(n) for n in world.object_names()}
    world.reset(np.random.default_rng(2))
    other = {n: world.object_position(n) for n in world.object_names()}
    for name in world.object_names():
        assert np.array_equal(first[name], again[name])
    assert any(not np.allclose(first[n], other[n]) for n in world.object_names())
    # Non-overlapping, on the table, arm at home.
    blocks = [first[n] for n in world.block_names()]
    for i in range(len(blocks)):
        assert blocks[i][2] == pytest.approx(BLOCK_HALF_M)
        for j in range(i):
            assert np.linalg.norm(blocks[i][:2] - blocks[j][:2]) > 2 * BLOCK_HALF_M * np.sqrt(2)
    np.testing.assert_allclose(world.arm_joint_positions(), HOME_Q)


def test_same_seed_same_calls_gives_bit_identical_state() -> None:
    config = ArmWorldConfig(drop_prob_per_s=0.3, place_noise_cm=2.0)

    def episode(w: ArmWorld, seed: int) -> np.ndarray:
        w.reset(np.random.default_rng(seed))
        w.schedule_knock("green block", 0.4, "push")
        run(PickMotion(w, "red block"), w)
        for _ in range(10):
            w.step()
        return snapshot(w)

    with ArmWorld(config) as a, ArmWorld(config) as b:
        first = episode(a, 5)
        assert np.array_equal(first, episode(b, 5))  # a fresh world
        assert np.array_equal(first, episode(a, 5))  # the same world, reset again
        assert not np.array_equal(first, episode(a, 6))


def test_drop_and_knock_draws_do_not_shift_the_place_noise() -> None:
    # One stream per kind of draw: holding a block for 40 more steps (a drop draw each) and a push
    # leave the place-noise offset drawn afterwards as it was.
    config = ArmWorldConfig(drop_prob_per_s=0.01, place_noise_cm=3.0)
    with ArmWorld(config) as a, ArmWorld(config) as b:
        a.reset(np.random.default_rng(7))
        b.reset(np.random.default_rng(7))
        for w in (a, b):
            w.attach_to_suction("red block")
        b.schedule_knock("green block", 0.5, "push")
        for _ in range(40):
            b.step()
        assert b.held_object() == "red block"  # so all 40 drop draws happened
        assert [d.kind for d in b.disturbances] == ["push"]
        offset = a.sample_place_offset("red block", "brown block")
        assert np.linalg.norm(offset) > 0.0
        np.testing.assert_array_equal(offset, b.sample_place_offset("red block", "brown block"))


# ---------------------------------------------------------------- names
def test_unknown_names_list_the_known_ones(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    assert world.object_names() == ("brown block", "red block", "green block", "fixture")
    with pytest.raises(UnknownNameError, match=r"known objects: .*'red block'"):
        world.object_position("purple block")
    with pytest.raises(UnknownNameError, match="purple"):
        world.schedule_knock("purple block", 1.0)
    with pytest.raises(UnknownNameError):
        PickMotion(world, "purple block")
    with pytest.raises(ConfigError, match="push"):
        world.schedule_knock("red block", 1.0, kind="explode")
    with pytest.raises(WorldError, match="only blocks"):
        world.schedule_knock("fixture", 1.0)
    with ArmWorld(ArmWorldConfig(fixture=False)) as w:
        w.reset(np.random.default_rng(0))
        with pytest.raises(UnknownNameError):
            w.object_position("fixture")


# ---------------------------------------------------------------- suction
def test_suction_attaches_on_contact_and_releases(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    assert world.held_object() is None
    assert run(PickMotion(world, "red block"), world) == "succeeded"
    assert world.held_object() == "red block" and world.suction_on
    lifted_z = world.object_position("red block")[2]
    assert lifted_z > 0.08
    tip = world.tool_pose().position
    np.testing.assert_allclose(world.object_position("red block")[:2], tip[:2], atol=5e-3)
    world.set_suction(False)
    assert world.held_object() is None
    for _ in range(30):
        world.step()
    assert world.object_position("red block")[2] < lifted_z - 0.05  # it fell


def test_drop_probability_one_per_second_drops_within_seconds() -> None:
    with ArmWorld(ArmWorldConfig(drop_prob_per_s=1.0)) as w:
        delays = []
        for seed in range(6):
            w.reset(np.random.default_rng(seed))
            motion = PickMotion(w, "red block")
            attached_at = None
            for _ in range(200):
                motion.advance()
                w.step()
                if attached_at is None and w.held_object() == "red block":
                    attached_at = w.time_s
                if attached_at is not None and w.held_object() is None:
                    break
            assert attached_at is not None
            drops = [d for d in w.disturbances if d.kind == "drop"]
            assert len(drops) == 1 and drops[0].obj == "red block"
            assert not w.suction_on
            delays.append(drops[0].t_s - attached_at)
        # p·dt = 0.05 per control step: mean ~1 s; every one of these seeds drops within 5 s.
        assert max(delays) < 5.0
        assert 0.2 < float(np.mean(delays)) < 2.5


def test_zero_drop_probability_never_drops(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(3))
    assert run(PickMotion(world, "green block"), world) == "succeeded"
    for _ in range(200):  # 10 s
        world.step()
        assert world.held_object() == "green block"
    assert world.disturbances == []


# ---------------------------------------------------------------- knocks
def test_push_moves_the_block_and_is_recorded(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    before = world.object_position("brown block")
    world.schedule_knock("brown block", 0.5, "push")
    while world.time_s < 1.5:
        world.step()
    moved = np.linalg.norm(world.object_position("brown block")[:2] - before[:2])
    assert moved > 0.02
    (event,) = world.disturbances
    assert isinstance(event, Disturbance)
    assert event.kind == "push" and event.obj == "brown block"
    assert event.t_s == pytest.approx(0.5, abs=1 / 240 + 1e-9)
    assert "pushed" in event.description


def test_step_rejects_bad_durations(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    world.step(1 / 240)
    world.step(0.1)
    assert world.time_s == pytest.approx(1 / 240 + 0.1)
    with pytest.raises(ConfigError, match="1/240"):
        world.step(0.001)


# ---------------------------------------------------------------- camera
def test_camera_image_and_lazy_observation(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    image = world.render_rgb()
    assert image.shape == (CAMERA_SIZE_PX, CAMERA_SIZE_PX, 3) and image.dtype == np.uint8
    assert image.std() > 5.0  # not a uniform frame
    obs = world.observe()
    assert isinstance(obs, ArmObservation) and obs.time_s == world.time_s
    assert "not rendered" in repr(obs)
    assert obs.rgb is obs.rgb  # rendered once, cached
    np.testing.assert_array_equal(obs.rgb, image)
    stale = world.observe()
    world.step()
    with pytest.raises(WorldError, match="stale"):
        _ = stale.rgb


def test_camera_size_follows_the_config() -> None:
    with ArmWorld(ArmWorldConfig(camera_size_px=32, block_colors=("blue",))) as w:
        w.reset(np.random.default_rng(0))
        assert w.render_rgb().shape == (32, 32, 3)
        assert w.object_names() == ("blue block", "fixture")


def test_tool_pose_is_measured_anew_after_every_change_of_the_arm(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    home = world.tool_pose()
    assert world.tool_pose() is home  # asked twice at one instant: measured once
    world.set_arm_joint_positions(HOME_Q + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]))
    turned = world.tool_pose()
    assert np.linalg.norm(turned.position - home.position) > 0.05
    world.set_arm_targets(HOME_Q)
    for _ in range(10):
        world.step()
    assert np.linalg.norm(world.tool_pose().position - turned.position) > 0.01
    world.reset(np.random.default_rng(0))
    np.testing.assert_allclose(world.tool_pose().position, home.position, atol=1e-9)


def test_the_oracle_reads_the_state_anew_after_any_change(world: ArmWorld) -> None:
    from doremi_bt.plan import Constraint
    from robots.oracle import ArmOracle

    oracle = ArmOracle()
    held, stacked = (
        Constraint("The robot is holding red block"),
        Constraint("the red block is on the brown block"),
    )
    world.reset(np.random.default_rng(0))
    assert oracle.detect(world, [held, stacked]) == [False, False]
    world.attach_to_suction("red block")  # a suction change, no physics step: still read anew
    assert oracle.detect(world, [held]) == [True]
    world.set_suction(False)
    brown = world.object_position("brown block")
    world.set_object_pose(
        "red block", brown + np.array([0.0, 0.0, 2 * BLOCK_HALF_M]), np.array([0.0, 0.0, 0.0, 1.0])
    )
    assert oracle.detect(world, [held, stacked]) == [False, True]
    assert world.top_z("brown block") == pytest.approx(world.bottom_z("red block"), abs=1e-9)
    world.step()
    assert oracle.detect(world, [stacked]) == [True]  # it rests there
