"""A detector whose answers arrive late (``LaggedDetector``, ``--detector-latency``): verdicts carry
their frame's time, a stale verdict never acts on a watch that began after its frame, at most one
query is in flight per step, and step ends wait for the answers about their own frame."""

import itertools

import pytest

from doremi_bt.btcpp import to_btcpp_xml
from doremi_bt.cli import main
from doremi_bt.detector import LaggedDetector, detector_latency
from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.replan import AwaitAnswers
from doremi_bt.testing import ScriptedDetector, make_symbolic_episode
from doremi_bt.world import Observation

PLAN = """
(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""
HOLDING = "The robot is holding red block"


class HoldsFrom:
    """Says the hold is there from ``from_s`` of sim time on (the symbolic pick grasps at 0.5 s)
    and No before; everything else holds. Keeps the frame time of every call."""

    def __init__(self, from_s: float = 0.5) -> None:
        self.from_s = from_s
        self.frames: list[float] = []

    def detect(self, observation: Observation, constraints):
        self.frames.append(observation.time_s)
        return [c.text != HOLDING or observation.time_s >= self.from_s - 1e-9 for c in constraints]


def run(episode, max_ticks: int = 400):
    for _ in range(max_ticks):
        if episode.tick():
            return episode.record
        episode.step_world()
    raise AssertionError("the episode did not finish")


def events(episode, kind):
    return episode.events.of_kind(kind)


@pytest.mark.parametrize("latency_s", [0.0, 0.3, 0.5, 1.0])
def test_a_stale_no_from_before_the_hold_was_achieved_never_aborts_the_pick(latency_s):
    # The pick's hold is pending until the grasp at 0.5 s; the answers in flight then judge earlier
    # frames, where the hold was truly absent. Acting on them would abort a pick that went right.
    detector = HoldsFrom(0.5)
    episode = make_symbolic_episode(PLAN, detector=LaggedDetector(detector, latency_s))
    record = run(episode)
    assert record.success, record.reason
    assert events(episode, "violation") == []
    assert any(t < 0.5 for t in detector.frames)  # the stale No answers were indeed asked for


@pytest.mark.parametrize("latency_s", [0.1, 0.2, 0.3])
def test_a_real_drop_is_caught_the_latency_after_its_frame(latency_s):
    drop_s = 0.7  # during the pick, after its grasp at 0.5 s (the place releases the block itself)
    detector = ScriptedDetector(fail_from_s={HOLDING: drop_s})
    episode = make_symbolic_episode(PLAN, detector=LaggedDetector(detector, latency_s))
    run(episode)
    violation = events(episode, "violation")[0]
    frames = [t for t, texts in detector.calls if HOLDING in texts]
    noes = [t for t in frames if t >= drop_s - 1e-9]
    # Called on the answer about a frame showing the drop, which arrived latency_s after it; at
    # most a period and two latencies after the drop (the query asked when the pick succeeded
    # cancels one in flight).
    assert any(violation["t_s"] == pytest.approx(t + latency_s) for t in noes)
    assert violation["t_s"] - drop_s <= 0.2 + 2 * latency_s + 1e-9
    # Every answer arrived latency_s after its frame, as the query events say.
    queries = [e for e in events(episode, "detector_query") if e["step"].startswith("(")]
    assert all(e["arrives_s"] == pytest.approx(e["t_s"] + latency_s) for e in queries)


def test_at_most_one_query_is_awaited_per_step():
    detector = ScriptedDetector()
    episode = make_symbolic_episode(PLAN, detector=LaggedDetector(detector, 0.5), detector_period_s=0.2)
    run(episode)
    # Every 0.2 s is due, but a query waits for the last one's answers; only a constraint just
    # achieved or the skill's success asks between (cancelling the one in flight).
    by_step: dict[str, list[float]] = {}
    for event in events(episode, "detector_query"):
        by_step.setdefault(event["step"], []).append(event["t_s"])
    assert set(by_step) >= {"(1) Pick the red block", "(2) Place the red block on the brown block"}
    for times in by_step.values():
        between = sum(1 for before, after in itertools.pairwise(times) if after - before < 0.5 - 1e-9)
        assert between <= 2, times  # one constraint achieved mid-skill, and the success
        assert len(times) <= (times[-1] - times[0]) / 0.5 + 3, times


@pytest.mark.parametrize("latency_s", [0.0, 0.4, 1.0])
def test_a_step_ends_only_when_the_answers_about_its_last_frame_have_arrived(latency_s):
    episode = make_symbolic_episode(PLAN, detector=LaggedDetector(ScriptedDetector(), latency_s))
    run(episode)
    ended = {e["step"]: e["t_s"] for e in events(episode, "skill_ended")}
    started = {e["step"]: e["t_s"] for e in events(episode, "skill_started")}
    pick_done = ended["(1) Pick the red block"]
    place_start = started["(2) Place the red block on the brown block"]
    # The place waits for the pick's final check on a frame from the pick's success on: one
    # latency (a query about an earlier frame still in flight is cancelled, not waited for).
    assert place_start - pick_done == pytest.approx(latency_s, abs=0.051)


def test_inner_monologue_waits_for_its_step_end_answers_before_acting_on_the_new_plan():
    episode = make_symbolic_episode(
        PLAN, strategy="inner-monologue", detector=LaggedDetector(ScriptedDetector(), 0.6)
    )
    run(episode)
    assert episode.tree is not None
    started = [e["t_s"] for e in events(episode, "skill_started")]
    replans = [e["t_s"] for e in events(episode, "replan")]
    assert started[1] - replans[0] == pytest.approx(0.6, abs=0.051)
    prompt = make_symbolic_episode(PLAN, strategy="inner-monologue", detector=ScriptedDetector())
    run(prompt)
    prompt_started = [e["t_s"] for e in events(prompt, "skill_started")]
    assert prompt_started[1] - next(e["t_s"] for e in events(prompt, "replan")) < 0.051


def test_the_wait_is_a_node_in_the_tree_and_exports_to_btcpp():
    episode = make_symbolic_episode(
        PLAN, strategy="inner-monologue", detector=LaggedDetector(ScriptedDetector(), 0.6)
    )
    for _ in range(60):
        episode.tick()
        episode.step_world()
        assert episode.tree is not None
        if isinstance(episode.tree.plan.children[0], AwaitAnswers):
            break
    else:
        raise AssertionError("no AwaitAnswers node after the first replan")
    xml = to_btcpp_xml(episode.tree.root)
    assert "<AwaitAnswers" in xml and 'until_s="' in xml


def test_latency_specs_are_checked():
    assert detector_latency(ScriptedDetector()) == 0.0
    assert detector_latency(LaggedDetector(ScriptedDetector(), 0.25)) == 0.25
    for bad in (-0.1, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ConfigError):
            LaggedDetector(ScriptedDetector(), bad)

    class Claims:
        latency_s = -1.0

    with pytest.raises(DetectorError, match="latency_s"):
        detector_latency(Claims())


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--detector-latency", "-1"], "--detector-latency -1.0: accepted"),
        (["--detector-latency", "inf"], "--detector-latency inf: accepted"),
        (["--detector", "lagged:soon:oracle"], "lagged:SECONDS:DETECTOR"),
        (["--detector", "lagged:0.5"], "lagged:SECONDS:DETECTOR"),
    ],
)
def test_bad_latency_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    code = main(["run", "symbolic-stack", "--dump-dir", str(tmp_path), "--no-images", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
