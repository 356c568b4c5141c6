"""The contracts between the parts: every registered task's world passes check_world, a broken
world is told what it lacks, leaves talk only to a run context, and each consumer of randomness
draws from its own stream."""

import numpy as np
import py_trees
import pytest
from py_trees.common import ParallelPolicy, Status

from doremi_bt.condition import ConstraintCondition, StepMonitor
from doremi_bt.episode import Episode
from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.plan import Constraint, Feedback
from doremi_bt.planner import ScriptedPlanner
from doremi_bt.registry import TASKS
from doremi_bt.replan import Replan
from doremi_bt.runner import RunSpec, make_task, run
from doremi_bt.streams import EpisodeStreams
from doremi_bt.symbolic import SYMBOLIC_SKILLS, SymbolicWorld
from doremi_bt.testing import (
    BareContext,
    ManualClock,
    ScriptedDetector,
    WorldConformanceError,
    check_world,
    make_symbolic_episode,
)
from doremi_bt.tree import setup_subtree
from doremi_bt.world import Disturbance, World
from trees.doremi import DoReMi


@pytest.mark.parametrize("name", TASKS.names())
def test_every_registered_task_world_meets_the_world_contract(name):
    task = make_task(name, {})
    passed = check_world(lambda: task.make_world(np.random.default_rng(0)), steps=4)
    assert "same seed gives the same observations and disturbances" in passed
    assert "close can be called twice" in passed


class _TimeStampedAsTs:
    """The bug the contract caught: an observation stamped ``t_s`` where the contract says ``time_s``."""

    def __init__(self, t_s):
        self.t_s = t_s


class _FrozenClockWorld(SymbolicWorld):
    """Time never advances, and a negative step raises a plain ValueError."""

    def step(self, dt_s=None):
        if dt_s is not None and dt_s < 0:
            raise ValueError("negative")


def test_check_world_lists_every_broken_rule():
    with pytest.raises(WorldConformanceError) as caught:
        check_world(_FrozenClockWorld)
    message = str(caught.value)
    assert "observation time advances by control_dt_s a step" in message
    assert "ValueError" in message


def test_a_world_missing_members_is_named_before_the_episode_starts():
    class Half:
        def observe(self):
            return _TimeStampedAsTs(0.0)

    with pytest.raises(ConfigError, match="Half is not a World: it lacks control_dt_s, time_s, disturbances"):
        Episode(task="t", world=Half(), planner=ScriptedPlanner([]), strategy=DoReMi(SYMBOLIC_SKILLS))
    with pytest.raises(WorldConformanceError, match="lacks control_dt_s"):
        check_world(Half)


def test_the_worlds_share_one_disturbance_type():
    world = SymbolicWorld(colors=("red", "brown"))
    assert isinstance(world, World)
    world.attach("red block")
    world.schedule(0.1, "drop", "red block")
    world.step(0.1)
    assert world.disturbances == [Disturbance(0.1, "drop", "red block", "red block dropped")]


def test_scripted_detector_fail_from_s_reads_the_observation_time_and_refuses_an_untimed_one():
    detector = ScriptedDetector(fail_from_s={"The robot is holding red block": 0.3})
    episode = make_symbolic_episode(
        "(1) Pick the red block, [Constraint: The robot is holding red block],", detector=detector
    )
    episode.run()
    assert episode.violations[0].t_s == pytest.approx(0.5)  # the grasp arms it at 0.5 s: a fresh No
    with pytest.raises(DetectorError, match="needs an observation with time_s"):
        detector.detect(object(), [Constraint("The robot is holding red block")])


def test_a_bare_subtree_ticks_against_a_bare_context_without_an_episode():
    clock = ManualClock()
    detector = ScriptedDetector({"The robot is holding red block": [True, False]})
    constraint = Constraint("The robot is holding red block")
    monitor = StepMonitor([constraint], "(1) Pick the red block")
    skill = py_trees.behaviours.Running("skill")
    parallel = py_trees.composites.Parallel(
        "step",
        policy=ParallelPolicy.SuccessOnSelected([skill], synchronise=False),
        children=[skill, ConstraintCondition(constraint, monitor)],
    )
    context = BareContext(detector, clock)
    setup_subtree(parallel, context=context, clock=clock)
    parallel.tick_once()
    clock.advance(0.2)
    parallel.tick_once()
    assert parallel.status == Status.FAILURE
    assert [e["kind"] for e in context.events] == ["detector_query", "detector_query", "violation"]
    assert context.history.violations[0].t_s == pytest.approx(0.2)
    replan = Replan()
    replan.setup(context=context)
    replan.tick_once()
    ((feedback, reason, recovery),) = context.replans
    assert (
        feedback == (Feedback("the robot is not holding red block"),) and reason == "violation" and recovery
    )


def test_a_refused_replan_fails_the_node_with_the_reason():
    context = BareContext(ScriptedDetector(), max_replans=0)
    context.emit("violation", step="(1) Pick the red block", constraint="The robot is holding red block")
    replan = Replan()
    replan.setup(context=context)
    replan.tick_once()
    assert replan.status == Status.FAILURE
    assert replan.feedback_message == "replanning budget of 0 replans exhausted (violation)"


def test_streams_are_independent_of_each_others_draws():
    first, second = EpisodeStreams.from_seed(7), EpisodeStreams.from_seed(7)
    first.detector.random(1000)  # a chatty detector
    first.planner.random(10)
    assert first.world.random() == second.world.random()
    assert EpisodeStreams.from_seed(8).world.random() != EpisodeStreams.from_seed(7).world.random()


@pytest.mark.parametrize("seed", range(5))
def test_symbolic_disturbances_do_not_depend_on_the_detectors_draws(seed):
    options = {"drop_prob_per_s": 0.3, "slip_prob": 0.3}
    records = [
        run(RunSpec(task="symbolic-stack", seed=seed, detector=detector, task_options=options))
        for detector in ("oracle", "oracle:tpr=1.0,fpr=0.0")
    ]
    assert records[0].disturbances == records[1].disturbances
    assert records[0].to_dict() | {"detector_queries": 0} == records[1].to_dict() | {"detector_queries": 0}


def test_arm_disturbances_do_not_depend_on_the_detectors_draws():
    # Seed 3 dropped the red block with one detector and not with the other when they shared a stream.
    records = [run(RunSpec(task="stack", seed=3, detector=d)) for d in ("oracle", "oracle:tpr=1.0,fpr=0.0")]
    assert records[0].disturbances == records[1].disturbances
    assert records[0].success == records[1].success
