"""`detector train --patch-px`: the ViT's patch size is the user's to pick, the per-patch targets
follow its grid, and a folder of another patch size is refused on resume, not half loaded."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

torch = pytest.importorskip("torch")

from doremi_bt.errors import ConfigError  # noqa: E402
from doremi_bt.plan import Constraint  # noqa: E402
from doremi_bt.vlm.dataset import DatasetConfig, generate_scenes  # noqa: E402
from doremi_bt.vlm.detector import Blip2Detector  # noqa: E402
from doremi_bt.vlm.train import train  # noqa: E402
from doremi_bt.vlm.train_config import TrainConfig, tiny_config  # noqa: E402
from tests.test_vlm_detector import TINY  # noqa: E402


def test_patch_px_sets_the_grid_and_a_resume_of_another_size_is_refused(tmp_path: Path) -> None:
    scenes = generate_scenes(DatasetConfig(scenes=6, image_size_px=32, seed=2)).save(tmp_path / "s.npz")
    config = tiny_config(TrainConfig(train_set=str(scenes), out_dir=str(tmp_path / "fine"), patch_px=8))
    folder = train(config, spec=TINY, echo=None)
    detector = Blip2Detector(folder)
    assert detector.model.config.vision_config.patch_size == 8  # a 4 x 4 grid over 32 px
    frame = generate_scenes(DatasetConfig(scenes=1, image_size_px=32, seed=9)).images[0]
    assert len(detector.detect(frame, (Constraint("the red block is on the table"),))) == 1
    coarse = tiny_config(
        TrainConfig(train_set=str(scenes), out_dir=str(tmp_path / "coarse"), resume_from=str(folder))
    )
    with pytest.raises(ConfigError, match=r"does not fit this model .*--patch-px"):
        train(coarse, spec=TINY, echo=None)
    with pytest.raises(ConfigError, match="multiple of patch_size_px=12"):
        train(
            tiny_config(TrainConfig(train_set=str(scenes), out_dir=str(tmp_path / "x"), patch_px=12)),
            TINY,
            None,
        )


def test_bad_patch_px_names_what_is_accepted() -> None:
    for bad in (0, 1, 65):
        with pytest.raises(ConfigError, match=r"patch_px=.*accepted: an integer 2\.\.64"):
            TrainConfig(train_set="a.npz", out_dir="m", patch_px=bad)
