"""``dtype=qint8``: the detector's linear layers in int8 (CPU), the bundled weights' default."""

import numpy as np
import pytest

from doremi_bt.errors import ConfigError
from doremi_bt.plan import Constraint
from doremi_bt.vlm.detector import (
    BUNDLED_DTYPE,
    BUNDLED_WEIGHTS,
    Blip2Detector,
    DetectorOptions,
    default_dtype,
)

pytest.importorskip("torch")


QUESTIONS = (
    Constraint("The robot is holding red block"),
    Constraint("the red block is on the brown block"),
    Constraint("the green block is on the table"),
)


def _frame() -> np.ndarray:
    from robots.arm_world import ArmWorld, ArmWorldConfig

    with ArmWorld(ArmWorldConfig(block_colors=("brown", "red", "green"))) as world:
        world.reset(np.random.default_rng(3))
        return world.render_rgb()


def test_int8_answers_as_float32_does_on_a_camera_frame():
    frame = _frame()
    full = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=2)).detect(frame, QUESTIONS)
    small = Blip2Detector(BUNDLED_WEIGHTS, DetectorOptions(threads=1, views=2, dtype="qint8"))
    quantized = small.detect(frame, QUESTIONS)
    assert type(small.model.vision_model.encoder.layers[0].mlp.fc1).__name__ == "Linear"
    assert "quantized" in type(small.model.vision_model.encoder.layers[0].mlp.fc1).__module__
    assert np.allclose(quantized, full, atol=0.05)
    assert [p >= 0.5 for p in quantized] == [p >= 0.5 for p in full] == [False, False, True]


def test_the_bundled_weights_run_in_int8_unless_told_and_int8_is_cpu_only():
    from doremi_bt.vlm.bundled import make_bundled_detector

    assert default_dtype(None) == default_dtype(BUNDLED_WEIGHTS) == BUNDLED_DTYPE == "qint8"
    assert default_dtype("/elsewhere") == "float32"
    assert make_bundled_detector("").inner.options.dtype == "qint8"
    assert make_bundled_detector("dtype=float32").inner.options.dtype == "float32"
    with pytest.raises(ConfigError, match="dtype=qint8 runs on the CPU only"):
        DetectorOptions.parse("device=cuda,dtype=qint8")
    with pytest.raises(ConfigError, match=r"accepted:.*qint8"):
        DetectorOptions.parse("dtype=int4")
