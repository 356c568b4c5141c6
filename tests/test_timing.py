"""The benchmark's paper-calibrated pace: the arm's ``timing`` and prepare-food's ``layout``.

Durations here are sim time (control periods), never wall-clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from doremi_bt.errors import ConfigError
from doremi_bt.runner import RunSpec, run
from robots.arm_motions import MoveTool
from robots.arm_world import ArmWorld, ArmWorldConfig
from trees.arm_tasks import ArmPickPlace, ArmStack
from trees.bench_grids import ARM
from trees.bench_grids_humanoid import HUMANOID
from trees.humanoid_tasks import PrepareFood

TARGET = np.array([0.55, -0.15, 0.12])  # [m] a tool position well inside the reach


def move_periods(scale: float) -> int:
    """Control periods a MoveTool from the reset pose to TARGET takes at ``scale``."""
    with ArmWorld(ArmWorldConfig(motion_time_scale=scale)) as world:
        world.reset(np.random.default_rng(0))
        motion = MoveTool(world, TARGET, "to the target")
        for periods in range(400):
            if motion.advance() != "running":
                assert motion.status == "succeeded", motion.message
                return periods
            world.step()
    raise AssertionError("the move did not end")


def test_motion_time_scale_stretches_planned_segments() -> None:
    fast, slow = move_periods(1.0), move_periods(2.0)
    assert fast >= 5
    assert abs(slow - 2 * fast) <= 1  # whole control periods: rounding moves it by at most one


@pytest.mark.parametrize("scale", [0.0, -1.0, 5.0, math.nan, True, "1.3"])
def test_motion_time_scale_out_of_range_is_a_config_error(scale: object) -> None:
    with pytest.raises(ConfigError, match="motion_time_scale"):
        ArmWorldConfig(motion_time_scale=scale)  # type: ignore[arg-type]


@pytest.mark.parametrize("task", [ArmStack, ArmPickPlace])
def test_unknown_timing_is_a_config_error(task: type) -> None:
    with pytest.raises(ConfigError, match="timing='slow' unknown; accepted: \\['fast', 'paper'\\]"):
        task(timing="slow")


def test_paper_timing_sets_the_task_scale_and_fast_is_the_default() -> None:
    assert ArmStack().config.motion_time_scale == 1.0
    assert ArmStack(timing="paper").config.motion_time_scale == ArmStack.PAPER_TIME_SCALE > 1.0
    assert ArmPickPlace(timing="paper").config.motion_time_scale == ArmPickPlace.PAPER_TIME_SCALE


def stack_time(timing: str) -> float:
    options = {"drop_prob_per_s": 0.0, "place_noise_cm": 0.0, "timing": timing}
    record = run(RunSpec(task="stack", seed=0, task_options=options))
    assert record.success, record.failure_reason
    return record.exec_time_s


def test_undisturbed_stack_takes_longer_at_the_paper_pace() -> None:
    fast, paper = stack_time("fast"), stack_time("paper")
    # The calibration (a mean over seeds) puts 3 blocks at the paper's 7.2 s; one seed is near it.
    assert fast < 6.0 < paper
    assert paper == pytest.approx(7.2, rel=0.1)


def test_unknown_layout_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="layout='near' unknown; accepted: \\['wide', 'paper'\\]"):
        PrepareFood(layout="near")


def test_paper_layout_scales_the_distances_and_keeps_the_draws() -> None:
    wide = PrepareFood(layout="wide").world_config(np.random.default_rng(3))
    paper = PrepareFood(layout="paper").world_config(np.random.default_rng(3))
    scale = PrepareFood.PAPER_LAYOUT_SCALE
    assert 0.0 < scale < 1.0
    assert [o.name for o in paper.objects] == [o.name for o in wide.objects]
    table_wide, table_paper = wide.places[0].xy_m, paper.places[0].xy_m
    assert np.hypot(*table_paper) == pytest.approx(scale * np.hypot(*table_wide))
    for near, far in zip(paper.places[1:], wide.places[1:], strict=True):
        gap_near = np.hypot(*np.subtract(near.xy_m, table_paper))
        gap_far = np.hypot(*np.subtract(far.xy_m, table_wide))
        assert gap_near == pytest.approx(scale * gap_far)


def test_the_benchmark_grids_use_the_paper_pace() -> None:
    assert {s.options.get("timing") for s in ARM.settings} == {"paper"}
    food = [s for s in HUMANOID.settings if s.task == "prepare-food"]
    assert food and {s.options.get("layout") for s in food} == {"paper"}
