"""Stage 1 of the training recipe: the vision tower learns the scene's ground truth directly.

For every colour, what its block rests on (table, fixture, another block), or that it is held or
absent, through a linear head on the pooled output, plus dense per-patch targets (what each patch
shows and what its block rests on); both heads are dropped afterwards. ``shifted`` is the image
augmentation stage 1 and the joint stage share.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from doremi_bt.vlm.dataset import COLORS, SUPPORT_CLASSES, SceneSet
from doremi_bt.vlm.optim import adamw, warmup_cosine
from doremi_bt.vlm.pixels import pixels_from_uint8
from doremi_bt.vlm.train_config import TrainConfig


def shifted(
    images: np.ndarray, masks: np.ndarray, max_px: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Each image and its mask moved by up to ``max_px`` pixels each way (edges repeated, mask -1):
    the labels are relations between blocks, which a small shift does not change."""
    if max_px == 0:
        return images, masks
    size = images.shape[1]
    pad = ((0, 0), (max_px, max_px), (max_px, max_px))
    wide_images = np.pad(images, (*pad, (0, 0)), mode="edge")
    wide_masks = np.pad(masks, pad, constant_values=-1)
    out_images = np.empty_like(images)
    out_masks = np.empty_like(masks)
    for i, (dy, dx) in enumerate(rng.integers(0, 2 * max_px + 1, size=(len(images), 2))):
        out_images[i] = wide_images[i, dy : dy + size, dx : dx + size]
        out_masks[i] = wide_masks[i, dy : dy + size, dx : dx + size]
    return out_images, out_masks


def patch_targets(masks: Any, patch_px: int, colors: int) -> tuple[Any, Any]:
    """Per patch: the objects it shows (B, P, colors + 1) and its dominant block (B, P), -1 if none."""
    import torch

    batch, size, _ = masks.shape
    grid = size // patch_px
    pixels = (
        masks.view(batch, grid, patch_px, grid, patch_px)
        .permute(0, 1, 3, 2, 4)
        .reshape(batch, grid * grid, -1)
    )
    counts = torch.nn.functional.one_hot(pixels.long() + 1, colors + 2).sum(2)[..., 1:]  # drop "nothing"
    presence = (counts > 0).float()
    block_counts = counts[..., :colors]
    dominant = block_counts.argmax(-1)
    dominant[block_counts.amax(-1) == 0] = -1
    return presence, dominant


def train_vision(
    model: Any, processor: Any, scenes: SceneSet, config: TrainConfig, log: Callable[[str], None]
) -> None:
    """Stage 1: scene-level support classes, plus dense per-patch targets (what each patch shows and
    what its block rests on) so that every patch token gets a direct signal."""
    import torch

    vision = model.vision_model
    hidden = vision.config.hidden_size
    classes = len(SUPPORT_CLASSES)
    scene_head = torch.nn.Linear(2 * hidden, len(COLORS) * classes)
    patch_head = torch.nn.Linear(hidden, len(COLORS) + 1 + classes)
    generator = torch.Generator().manual_seed(config.seed + 1)
    with torch.no_grad():
        for head in (scene_head, patch_head):
            head.weight.copy_(torch.randn(head.weight.shape, generator=generator) * 0.02)
            head.bias.zero_()
    parameters = [*vision.parameters(), *scene_head.parameters(), *patch_head.parameters()]
    optimizer = adamw(parameters, config.vision_lr)
    schedule = warmup_cosine(optimizer, config.vision_steps)
    rng = np.random.default_rng([config.seed, 1])
    targets = torch.from_numpy(scenes.supports)
    patch_px = vision.config.patch_size
    vision.train()
    running = []
    for step in range(config.vision_steps):
        batch = rng.integers(0, len(scenes.images), size=config.batch_images)
        images, batch_masks = shifted(scenes.images[batch], scenes.masks[batch], config.shift_px, rng)
        out = vision(pixel_values=pixels_from_uint8(images, processor))
        patches = out.last_hidden_state[:, 1:]
        pooled = torch.cat([out.pooler_output, patches.mean(1)], dim=-1)
        logits = scene_head(pooled).view(-1, len(COLORS), classes)
        scene_loss = torch.nn.functional.cross_entropy(logits.flatten(0, 1), targets[batch].flatten())
        presence, dominant = patch_targets(torch.from_numpy(batch_masks), patch_px, len(COLORS))
        patch_logits = patch_head(patches)
        presence_loss = torch.nn.functional.binary_cross_entropy_with_logits(
            patch_logits[..., : len(COLORS) + 1], presence
        )
        support = torch.gather(targets[batch], 1, dominant.clamp(min=0)).masked_fill(dominant < 0, -100)
        support_loss = torch.nn.functional.cross_entropy(
            patch_logits[..., len(COLORS) + 1 :].flatten(0, 1), support.flatten(), ignore_index=-100
        )
        loss = scene_loss + presence_loss + support_loss
        optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        torch.nn.utils.clip_grad_norm_(parameters, 1.0)
        optimizer.step()
        schedule.step()
        with torch.no_grad():
            scene_acc = (logits.argmax(-1) == targets[batch]).float().mean()
            valid = support >= 0
            patch_acc = (
                (patch_logits[..., len(COLORS) + 1 :].argmax(-1)[valid] == support[valid]).float().mean()
            )
        running.append((float(scene_loss.detach()), float(scene_acc), float(patch_acc)))
        if (step + 1) % config.log_every == 0:
            loss_mean, acc, patch_mean = np.mean(running, axis=0)
            log(
                f"vision step {step + 1}/{config.vision_steps}: scene loss {loss_mean:.4f}, "
                f"support accuracy {acc:.3f} (scene), {patch_mean:.3f} (patch)"
            )
            running = []
    vision.eval()
