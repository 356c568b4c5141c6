"""Episode bounds, records, determinism and logs."""

import json

import numpy as np
import pytest
from py_trees.common import Status

from doremi_bt.clock import ManualClock, SimClock
from doremi_bt.episode import EpisodeLimits
from doremi_bt.errors import ConfigError, PlannerError
from doremi_bt.events import EventLog, read_events
from doremi_bt.rule_planner import RulePlanner
from doremi_bt.runner import RunSpec, run
from doremi_bt.symbolic import SymbolicWorld
from doremi_bt.testing import ScriptedDetector, ScriptedPlanner, make_symbolic_episode, node

PLAN = """
(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""


def test_replanning_is_bounded_with_a_clear_reason():
    detector = ScriptedDetector(fail_from_s={"The robot is holding red block": 1.2})
    episode = make_symbolic_episode(PLAN, detector=detector, limits=EpisodeLimits(max_replans=2))
    record = episode.run()
    assert not record.success and record.replans == 2
    assert record.failure_reason.startswith("replanning budget of 2 replans exhausted")
    assert len(record.violations) == 3


def test_time_limit_stops_the_episode_and_halts_the_skill():
    episode = make_symbolic_episode(PLAN, limits=EpisodeLimits(time_limit_s=0.5))
    record = episode.run()
    assert record.failure_reason == "time limit of 0.5 s reached"
    assert record.exec_time_s == pytest.approx(0.5)
    assert node(episode, "pick(red block)").status == Status.INVALID


def test_reaction_latency_runs_from_the_world_event_to_the_abort():
    world = SymbolicWorld()
    world.schedule(1.3, "drop", "red block")  # during the place
    episode = make_symbolic_episode(
        RulePlanner(), world=world, task="Stack blocks in the order of brown, and red"
    )
    record = episode.run()
    assert record.success
    assert record.violations[0]["t_s"] == pytest.approx(1.4)  # the next detector period
    assert record.reaction_latencies_s == [pytest.approx(0.1)]
    assert record.disturbances[0]["kind"] == "drop"


def test_planner_errors_fail_the_episode_but_keep_the_record(tmp_path):
    class Broken:
        def next_step(self, task, history, feedback):
            if history:
                raise PlannerError("the model server went away")
            return ScriptedPlanner(PLAN).next_step(task, history, feedback)

    episode = make_symbolic_episode(
        ScriptedPlanner(PLAN),
        detector=ScriptedDetector(fail_from_s={"The robot is holding red block": 1.3}),
    )
    episode.planner = Broken()
    record = episode.run()
    assert not record.success and "model server went away" in record.failure_reason
    assert record.violations and record.steps


@pytest.mark.parametrize("seed", [0, 3])
def test_same_seed_same_episode(tmp_path, seed):
    spec = {
        "task": "symbolic-stack",
        "seed": seed,
        "task_options": {"drop_prob_per_s": 0.5, "slip_prob": 0.4},
    }
    first = run(RunSpec(**spec, dump_dir=tmp_path / "a", images=False))
    second = run(RunSpec(**spec, dump_dir=tmp_path / "b", images=False))
    assert first.to_dict() == second.to_dict()
    assert read_events(tmp_path / "a" / "events.jsonl") == read_events(tmp_path / "b" / "events.jsonl")


def test_different_seeds_differ():
    records = {
        json.dumps(
            run(
                RunSpec(
                    task="symbolic-stack", seed=s, task_options={"drop_prob_per_s": 0.5, "slip_prob": 0.4}
                )
            ).to_dict()["disturbances"]
        )
        for s in range(5)
    }
    assert len(records) > 1


def test_the_event_log_is_flushed_as_it_goes(tmp_path):
    path = tmp_path / "events.jsonl"
    log = EventLog(path)
    log.emit("tick", t_s=0.0)
    assert read_events(path) == [{"kind": "tick", "t_s": 0.0}]  # readable before close
    log.close()
    path.write_text(path.read_text() + '{"kind": "tru')  # a killed run leaves half a line
    assert len(read_events(path)) == 1


def test_run_writes_dumps_log_and_record(tmp_path):
    record = run(RunSpec(task="symbolic-stack", seed=0, dump_dir=tmp_path))
    names = sorted(p.name for p in tmp_path.iterdir())
    assert "events.jsonl" in names and "record.json" in names and "00-start.txt" in names
    assert json.loads((tmp_path / "record.json").read_text()) == record.to_dict()
    replans = [n for n in names if n.endswith(".txt") and "replan" in n]
    assert len(replans) == 2 * record.replans  # before and after every replan


def test_bad_values_are_refused():
    with pytest.raises(ConfigError, match="time_limit_s"):
        EpisodeLimits(time_limit_s=0)
    with pytest.raises(ConfigError, match="max_replans"):
        EpisodeLimits(max_replans=-1)
    with pytest.raises(ConfigError, match="seed"):
        RunSpec(task="symbolic-stack", seed=-1)
    with pytest.raises(ConfigError, match="blocks"):
        run(RunSpec(task="symbolic-stack", task_options={"blocks": 9}))
    with pytest.raises(ConfigError, match="does not take"):
        run(RunSpec(task="symbolic-stack", task_options={"wind_speed": 3}))
    with pytest.raises(ConfigError, match=r"steps of 0\.05"):
        SimClock(0.05).advance(0.1)
    with pytest.raises(ConfigError, match="cannot go back"):
        clock = ManualClock(1.0)
        clock.now_s = 0.5


def test_symbolic_world_uses_only_its_generator():
    a, b = SymbolicWorld(slip_prob=0.5), SymbolicWorld(slip_prob=0.5)
    a.reset(np.random.default_rng(7))
    b.reset(np.random.default_rng(7))
    for world in (a, b):
        for _ in range(10):
            world.attach("red block")
            world.release("red block", "brown block")
    assert a.support == b.support and len(a.disturbances) == len(b.disturbances)


def test_a_world_that_fails_ends_the_episode_with_its_reason():
    from doremi_bt.errors import WorldError

    class Collapsing(SymbolicWorld):
        def step(self, dt_s):
            super().step(dt_s)
            if self.time_s > 0.3:
                raise WorldError("the simulator lost its connection")

    episode = make_symbolic_episode(PLAN, world=Collapsing())
    record = episode.run()
    assert record.failure_reason == "the world failed: the simulator lost its connection"
    assert node(episode, "pick(red block)").status == Status.INVALID and record.steps


def test_a_tree_without_visitors_ticks_as_py_trees_would_with_them():
    """The episode's tree skips py_trees' visitor walk when nothing listens; with a visitor (or a
    handler) it takes py_trees' own tick. Both give the same statuses, tick by tick."""
    from py_trees.visitors import VisitorBase

    class Counting(VisitorBase):  # type: ignore[misc]
        def __init__(self):
            super().__init__(full=True)
            self.visits = 0

        def run(self, behaviour):
            self.visits += 1

    failing = {"The robot is holding red block": 1.2}
    plain, visited = (
        make_symbolic_episode(PLAN, detector=ScriptedDetector(fail_from_s=failing)) for _ in range(2)
    )
    visitor = Counting()
    visited.tree.tree.visitors.append(visitor)
    trace = {"plain": [], "visited": []}
    for name, episode in (("plain", plain), ("visited", visited)):
        while not episode.tick():
            trace[name].append((episode.tree.count, episode._status_string()))
            episode.step_world()
    assert trace["plain"] == trace["visited"] and len(trace["plain"]) > 20
    assert plain.record.replans == visited.record.replans >= 1
    assert visitor.visits >= visited.tree.count  # every tick walked the whole tree for it
