"""The detector's traced scoring path (doremi_bt/vlm/traced.py) answers as the eager modules do."""

import itertools

import numpy as np
import pytest

from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.vlm import traced
from doremi_bt.vlm.detector import BUNDLED_WEIGHTS, Blip2Detector, DetectorOptions

pytest.importorskip("torch")


def test_the_bundled_weights_are_there():  # committed with the code: missing is a failure, not a skip
    assert (BUNDLED_WEIGHTS / "config.json").is_file()


COLOURS = ("brown", "red", "green", "blue", "yellow")
QUESTIONS = [f"Is the {a} block on the {b} block?" for a, b in itertools.permutations(COLOURS, 2)] + [
    f"Is the robot holding {a} block?" for a in COLOURS
]


@pytest.fixture(scope="module")
def frames():
    from robots.arm_world import ArmWorld, ArmWorldConfig

    shots = []
    with ArmWorld(ArmWorldConfig(block_colors=COLOURS)) as world:
        for seed in (3, 4):
            world.reset(np.random.default_rng(seed))
            shots.append(world.render_rgb())
    return shots


@pytest.mark.parametrize(("dtype", "views"), [("qint8", 2), ("float32", 1)])
def test_traced_answers_equal_the_eager_answers_for_every_batch_size(frames, dtype, views):
    fast = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=views, dtype=dtype, traced=1))
    eager = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=views, dtype=dtype, traced=0))
    assert fast.traced is not None and eager.traced is None
    for frame, count in itertools.product(frames, (1, 3, 5, 9, len(QUESTIONS))):
        # 1..25 rows of several widths: padded to 4, 4, 8, 16 and 32 rows, the padding dropped again
        asked = QUESTIONS[:count] if count % 2 else QUESTIONS[-count:]
        assert np.allclose(fast.probabilities(frame, asked), eager.probabilities(frame, asked), atol=1e-6)
    assert fast.traced.graph_count == 1 + 4  # the image tokens; 4, 8, 16 and 32 rows (one width here)


def test_by_default_a_shape_is_traced_once_it_has_been_used_often_enough(frames):
    detector = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=2, dtype="qint8"))
    assert detector.traced.trace_after == traced.TRACE_AFTER_USES > 0
    detector.traced.trace_after = 3  # as 200 would, sooner
    answers = [detector.probabilities(frames[0], QUESTIONS[:3]) for _ in range(3)]
    assert detector.traced.graph_count == 0  # a single episode's few calls trace nothing
    answers.append(detector.probabilities(frames[0], QUESTIONS[:3]))
    assert detector.traced.graph_count == 2  # the image tokens, and 3 rows padded to 4
    assert all(a == answers[0] for a in answers)


def test_rows_are_padded_to_a_few_shapes():
    assert [traced.padded_rows(n) for n in (1, 3, 4, 5, 8, 9, 31)] == [4, 4, 4, 8, 8, 16, 32]


def test_a_detector_traces_each_shape_once_and_the_spec_loader_keeps_it(frames):
    from doremi_bt.vlm.detector import load_detector

    options = DetectorOptions(threads=1, views=2, dtype="qint8", traced=1)
    first = load_detector(BUNDLED_WEIGHTS, options)
    assert first.traced is not None
    first.traced.forget()
    first.probabilities(frames[0], QUESTIONS[:3])
    assert first.traced.graph_count == 2  # the image tokens, and 3 rows padded to 4
    first.probabilities(frames[1], QUESTIONS[3:7])  # 4 rows of the same width: no new trace
    assert first.traced.graph_count == 2
    assert load_detector(BUNDLED_WEIGHTS, options) is first  # the next episode's detector


def test_a_forward_hook_is_run_the_eager_way(frames):
    import torch

    detector = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=2, dtype="qint8", traced=1))
    asked = QUESTIONS[:3]
    plain = detector.probabilities(frames[0], asked)  # traced, before any hook
    head = detector.model.language_model.lm_head
    handle = head.register_forward_hook(lambda _m, _i, out: torch.zeros_like(out))  # Yes and No tie
    try:
        assert detector.probabilities(frames[0], asked) == pytest.approx([0.5] * 3)
    finally:
        handle.remove()
    assert detector.probabilities(frames[0], asked) == plain  # the graphs were not traced with it
    assert detector.traced.graph_count == 2


def test_the_traced_option_and_its_errors():
    assert DetectorOptions.parse("traced=0").traced == 0
    assert DetectorOptions.parse("").traced is None
    with pytest.raises(ConfigError, match=r"traced=2; accepted: 0 or 1"):
        DetectorOptions.parse("traced=2")
    with pytest.raises(ConfigError, match=r"'traced=yes' is not a number; accepted: traced=0\|1"):
        DetectorOptions.parse("traced=yes")
    with pytest.raises(ConfigError, match="traced=1 runs on the CPU only"):
        DetectorOptions(device="cuda", traced=1)
    with pytest.raises(ConfigError, match=r"accepted:.*traced=0\|1"):
        DetectorOptions.parse("trace=1")


def test_a_question_conditioned_checkpoint_runs_eager_and_refuses_traced_1():
    from doremi_bt.vlm.bundled import HUMANOID_WEIGHTS

    assert (HUMANOID_WEIGHTS / "config.json").is_file()  # committed with the code, like the arm's
    assert Blip2Detector(HUMANOID_WEIGHTS, DetectorOptions(threads=1)).traced is None
    with pytest.raises(DetectorError, match=r"traced=1: .* accepted here: traced=0"):
        Blip2Detector(HUMANOID_WEIGHTS, DetectorOptions(threads=1, traced=1))


def test_a_model_torch_jit_cannot_trace_runs_eager_with_a_warning_or_fails_with_traced_1(frames, monkeypatch):
    import torch

    def refuse(*_args, **_kwargs):
        raise RuntimeError("tracing is gone\nmore lines")

    monkeypatch.setattr(torch.jit, "trace", refuse)
    eager = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=2, dtype="qint8", traced=0))
    expected = eager.probabilities(frames[0], QUESTIONS[:2])
    detector = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=2, dtype="qint8"))
    detector.traced.trace_after = 0
    with pytest.warns(RuntimeWarning, match=r"cannot trace the scoring \(RuntimeError: tracing is gone\)"):
        assert detector.probabilities(frames[0], QUESTIONS[:2]) == expected
    assert detector.traced is None
    insisting = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=2, dtype="qint8", traced=1))
    with pytest.raises(
        DetectorError, match=r"traced=1, but torch.jit cannot trace .*accepted here: traced=0"
    ):
        insisting.probabilities(frames[0], QUESTIONS[:2])
