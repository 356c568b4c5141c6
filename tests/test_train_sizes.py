"""`detector train --patch-px`: the ViT's patch size is the user's to pick (an 8 x 8 grid over any
image size by default), the per-patch targets follow its grid, and a folder of another patch size
resumes with its tower resized (the patch kernel embeds a patch as the old kernel embeds it
resized; the position grid interpolated; at the same patch size on larger images, the grid alone)."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

torch = pytest.importorskip("torch")

from doremi_bt.errors import ConfigError  # noqa: E402
from doremi_bt.plan import Constraint  # noqa: E402
from doremi_bt.vlm.dataset import DatasetConfig, generate_scenes  # noqa: E402
from doremi_bt.vlm.detector import Blip2Detector  # noqa: E402
from doremi_bt.vlm.model import SmallBlip2Spec  # noqa: E402
from doremi_bt.vlm.patch_resize import fit_patch_size, resize_patch_kernel, resize_positions  # noqa: E402
from doremi_bt.vlm.train import train  # noqa: E402
from doremi_bt.vlm.train_config import TrainConfig, tiny_config  # noqa: E402
from tests.test_vlm_detector import TINY  # noqa: E402


def test_patch_px_sets_the_grid_and_a_resume_of_another_size_resizes_the_tower(tmp_path: Path) -> None:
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
    lines: list[str] = []
    back = Blip2Detector(train(coarse, spec=TINY, echo=lines.append))
    assert any("resized to 16-px patches on 32-px images" in line for line in lines)
    assert back.model.config.vision_config.patch_size == 16
    assert back.model.vision_model.embeddings.position_embedding.shape == (1, 1 + 2 * 2, TINY.vision_hidden)
    assert len(back.detect(frame, (Constraint("the red block is on the table"),))) == 1
    # larger images at the same patch size: the position grid is interpolated (4 x 4 -> 8 x 8)
    large = generate_scenes(DatasetConfig(scenes=6, image_size_px=64, seed=3)).save(tmp_path / "l.npz")
    larger = tiny_config(
        TrainConfig(
            train_set=str(large), out_dir=str(tmp_path / "large"), resume_from=str(folder), patch_px=8
        )
    )
    lines.clear()
    wide = Blip2Detector(train(larger, spec=replace(TINY, image_size_px=64), echo=lines.append))
    assert any("resized to 8-px patches on 64-px images" in line for line in lines)
    assert wide.model.vision_model.embeddings.position_embedding.shape == (1, 1 + 8 * 8, TINY.vision_hidden)
    wide_frame = generate_scenes(DatasetConfig(scenes=1, image_size_px=64, seed=9)).images[0]
    assert len(wide.detect(wide_frame, (Constraint("the red block is on the table"),))) == 1
    tower_only = tiny_config(
        TrainConfig(
            train_set=str(scenes),
            out_dir=str(tmp_path / "tower"),
            vision_from=str(tmp_path / "coarse"),
            patch_px=8,
        )
    )
    lines.clear()
    assert (
        Blip2Detector(train(tower_only, spec=TINY, echo=lines.append)).model.config.vision_config.patch_size
        == 8
    )
    assert any("vision tower from" in line and "resized to 8-px patches" in line for line in lines)
    fewer_tokens = tiny_config(
        TrainConfig(
            train_set=str(scenes),
            out_dir=str(tmp_path / "q"),
            resume_from=str(folder),
            patch_px=8,
            query_tokens=2,
        )
    )
    with pytest.raises(ConfigError, match=r"does not fit this model .*--query-tokens"):
        train(fewer_tokens, spec=TINY, echo=None)
    with pytest.raises(ConfigError, match="multiple of patch_size_px=12"):
        train(
            tiny_config(TrainConfig(train_set=str(scenes), out_dir=str(tmp_path / "x"), patch_px=12)),
            TINY,
            None,
        )


def test_fitting_another_grid_at_the_same_patch_size_keeps_the_kernel() -> None:
    kernel, positions = torch.randn(4, 3, 8, 8), torch.randn(1, 1 + 2 * 2, 4)
    weights = {"embeddings.patch_embedding.weight": kernel, "embeddings.position_embedding": positions}
    target = {
        "embeddings.patch_embedding.weight": kernel,
        "embeddings.position_embedding": torch.zeros(1, 17, 4),
    }
    assert fit_patch_size(weights, target, "")
    assert weights["embeddings.patch_embedding.weight"] is kernel
    assert weights["embeddings.position_embedding"].shape == (1, 17, 4)
    assert not fit_patch_size(weights, target, "")  # already this shape: nothing to do


def test_bad_patch_px_names_what_is_accepted() -> None:
    for bad in (0, 1, 65):
        with pytest.raises(ConfigError, match=r"patch_px=.*accepted: an integer 2\.\.64"):
            TrainConfig(train_set="a.npz", out_dir="m", patch_px=bad)


@pytest.mark.parametrize(("old_px", "new_px"), [(16, 8), (8, 16), (16, 12)])
def test_a_resized_kernel_embeds_a_patch_as_the_old_one_embeds_it_resized(old_px: int, new_px: int) -> None:
    import torch.nn.functional as F

    generator = torch.Generator().manual_seed(old_px * 100 + new_px)
    kernel = torch.randn(5, 3, old_px, old_px, generator=generator)
    patch = torch.rand(2, 3, new_px, new_px, generator=generator)
    resized = F.interpolate(
        patch, size=(old_px, old_px), mode="bilinear", align_corners=False, antialias=True
    )
    old_tokens = F.conv2d(resized, kernel, stride=old_px).flatten()
    new_tokens = F.conv2d(patch, resize_patch_kernel(kernel, new_px), stride=new_px).flatten()
    torch.testing.assert_close(new_tokens, old_tokens, rtol=1e-4, atol=1e-4)


def test_resized_positions_keep_the_class_token_and_a_smooth_grid() -> None:
    grid = torch.arange(4.0).reshape(1, 2, 2, 1).permute(0, 3, 1, 2)  # a ramp left to right, top to bottom
    flat = grid.permute(0, 2, 3, 1).reshape(1, 4, 1)
    positions = torch.cat([torch.full((1, 1, 1), -7.0), flat], dim=1)
    resized = resize_positions(positions, 4)
    assert resized.shape == (1, 17, 1)
    assert resized[0, 0, 0] == -7.0
    square = resized[0, 1:, 0].reshape(4, 4)
    assert bool((square[:, 1:] >= square[:, :-1]).all()) and bool((square[1:] >= square[:-1]).all())


def test_the_patch_grid_follows_the_image_size() -> None:
    spec = SmallBlip2Spec.for_image_size(96)
    assert (spec.image_size_px, spec.patch_size_px) == (96, 12)
    with pytest.raises(ConfigError, match="multiple of 8"):
        SmallBlip2Spec.for_image_size(100)


def test_the_default_image_size_is_the_arm_cameras() -> None:
    # doremi_bt.vlm may not import the simulator, so the size is written twice: keep them equal
    from doremi_bt.vlm.dataset import DEFAULT_IMAGE_SIZE_PX
    from robots.arm_world import CAMERA_SIZE_PX
    from robots.humanoid_config import CAMERA_SIZE_PX as HUMANOID_CAMERA_SIZE_PX

    assert (
        DEFAULT_IMAGE_SIZE_PX == CAMERA_SIZE_PX == HUMANOID_CAMERA_SIZE_PX == SmallBlip2Spec().image_size_px
    )
    assert SmallBlip2Spec() == SmallBlip2Spec.for_image_size(CAMERA_SIZE_PX)
