"""The vision tower that keeps its salient patches (doremi_bt/vlm/salient_patches.py)."""

import json

import numpy as np
import pytest

from doremi_bt.errors import ConfigError

torch = pytest.importorskip("torch")

from doremi_bt.vlm import salient_patches  # noqa: E402
from doremi_bt.vlm.model import (  # noqa: E402
    SmallBlip2Spec,
    build_small_blip2,
    load_checkpoint,
    quantize_linear_layers,
    save_small_blip2,
)
from doremi_bt.vlm.pixels import pixels_from_uint8  # noqa: E402

SPEC = SmallBlip2Spec(patch_size_px=8, kept_patches=64, vision_layers=1, qformer_layers=1, text_layers=1)


@pytest.fixture(scope="module")
def scenes():
    """Rendered arm frames with their block masks: named colours, then colours no training shows."""
    from robots.arm_world import ArmWorld, ArmWorldConfig

    frames, masks = [], []
    for colours in (("red", "green", "blue", "yellow", "brown"), ("orange", "purple", "pink", "cyan", "red")):
        with ArmWorld(ArmWorldConfig(block_colors=colours, camera_size_px=128)) as world:
            blocks = [world.object_names().index(name) for name in world.block_names()]
            for seed in range(6):
                world.reset(np.random.default_rng(seed))
                frames.append(world.render_rgb().copy())
                masks.append(np.isin(world.render_object_mask(), blocks))
    return np.stack(frames), np.stack(masks)


def test_the_kept_patches_hold_every_block(scenes):
    images, masks = scenes
    _, _, processor = build_small_blip2(SPEC, 0)
    pixels = pixels_from_uint8(images, processor)
    index = salient_patches.kept_token_index(pixels, 8, 64)
    assert index.shape == (len(images), 65) and bool((index[:, 0] == 0).all())
    assert bool((index[:, 1:].diff(dim=1) > 0).all())  # grid order, each patch once
    grid = images.shape[1] // 8
    block_patches = masks.reshape(len(images), grid, 8, grid, 8).any(axis=(2, 4)).reshape(len(images), -1)
    for row, kept in enumerate(index[:, 1:].numpy() - 1):
        shown = set(np.flatnonzero(block_patches[row]))
        assert shown, "each frame shows blocks"
        assert shown <= set(kept), f"frame {row}: block patches {sorted(shown - set(kept))} dropped"


def test_the_tower_reads_the_class_token_and_the_kept_patches():
    model, _, _ = build_small_blip2(SPEC, 0)
    pixels = torch.randn(2, 3, 128, 128)
    with torch.inference_mode():
        kept = model.vision_model(pixel_values=pixels).last_hidden_state
    assert kept.shape == (2, 65, SPEC.vision_hidden)
    full, _, _ = build_small_blip2(
        SmallBlip2Spec(patch_size_px=8, vision_layers=1, qformer_layers=1, text_layers=1), 0
    )
    with torch.inference_mode():
        assert full.vision_model(pixel_values=pixels).last_hidden_state.shape == (2, 257, SPEC.vision_hidden)
        # the same weights: each kept token starts as that patch's embedding, position included
        every = full.vision_model.embeddings(pixels)
        index = salient_patches.kept_token_index(pixels, 8, 64)
        chosen = every.gather(1, index.unsqueeze(-1).expand(-1, -1, every.shape[-1]))
        assert torch.equal(model.vision_model.embeddings(pixels), chosen)


def test_the_choice_travels_with_the_weights(tmp_path):
    model, tokenizer, processor = build_small_blip2(SPEC, 0)
    save_small_blip2(model, tokenizer, processor, tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["vision_config"]["kept_patches"] == 64
    loaded, *_ = load_checkpoint(tmp_path)
    assert salient_patches.kept_patches_of(loaded) == 64
    pixels = torch.randn(3, 3, 128, 128)
    with torch.inference_mode():
        before = model.get_image_features(pixel_values=pixels).pooler_output
        assert torch.equal(loaded.get_image_features(pixel_values=pixels).pooler_output, before)
        quantized = quantize_linear_layers(loaded)
        assert salient_patches.kept_patches_of(quantized) == 64
        assert quantized.vision_model(pixel_values=pixels).last_hidden_state.shape[1] == 65


def test_a_folder_without_the_choice_keeps_every_patch(tmp_path):
    spec = SmallBlip2Spec(patch_size_px=8, vision_layers=1, qformer_layers=1, text_layers=1)
    save_small_blip2(*build_small_blip2(spec, 0), tmp_path)
    loaded, *_ = load_checkpoint(tmp_path)
    assert salient_patches.kept_patches_of(loaded) is None
    assert type(loaded.vision_model.embeddings) is not salient_patches.SalientPatchEmbeddings


@pytest.mark.parametrize("kept", [0, 256, 300, -1, True, 2.5])
def test_a_count_outside_the_grid_is_refused(kept):
    with pytest.raises(
        ConfigError, match=r"kept_patches=.*accepted: an integer 1\.\.255, fewer than the tower's 256 patches"
    ):
        SmallBlip2Spec(patch_size_px=8, kept_patches=kept)


def test_instructblip_is_refused_built_and_loaded(tmp_path):
    with pytest.raises(ConfigError, match="for BLIP-2's vision tower, not InstructBlipVisionEmbeddings"):
        build_small_blip2(SPEC, 0, question_conditioned=True)
    plain = SmallBlip2Spec(patch_size_px=8, vision_layers=1, qformer_layers=1, text_layers=1)
    save_small_blip2(*build_small_blip2(plain, 0, question_conditioned=True), tmp_path)
    config = json.loads((tmp_path / "config.json").read_text())
    config["vision_config"]["kept_patches"] = 64  # a folder asking for what its tower cannot do
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ConfigError, match="accepted with this model: none"):
        load_checkpoint(tmp_path)


def test_the_detector_answers_alike_traced_and_eager(tmp_path, scenes):
    from doremi_bt.vlm.detector import Blip2Detector, DetectorOptions

    save_small_blip2(*build_small_blip2(SPEC, 0), tmp_path)
    asked = ["Is the red block on the blue block?", "Is the robot holding green block?"]
    fast = Blip2Detector(tmp_path, DetectorOptions(threads=1, views=2, dtype="qint8", traced=1))
    eager = Blip2Detector(tmp_path, DetectorOptions(threads=1, views=2, dtype="qint8", traced=0))
    for frame in scenes[0][:4]:
        assert np.allclose(fast.probabilities(frame, asked), eager.probabilities(frame, asked), atol=1e-6)
    assert fast.traced is not None and fast.traced.graph_count >= 1


def test_training_with_kept_patches_runs_every_stage_and_records_the_choice(tmp_path):
    """Stage 1 is taught per patch, on every patch; stages 2 and 3 on the kept ones."""
    from doremi_bt.vlm.dataset import DatasetConfig, generate_scenes
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    scenes = generate_scenes(DatasetConfig(scenes=6, episode_frames=0, seed=5))
    scenes.save(tmp_path / "set.npz")
    config = tiny_config(
        TrainConfig(str(tmp_path / "set.npz"), str(tmp_path / "m"), patch_px=8, kept_patches=40)
    )
    out = train(config, echo=None)
    loaded, *_ = load_checkpoint(out)
    assert salient_patches.kept_patches_of(loaded) == 40
    assert json.loads((out / "training.json").read_text())["spec"]["kept_patches"] == 40
