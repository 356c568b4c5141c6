"""Stage 1 of the training recipe: the vision tower learns the scene's ground truth directly.

Dense per-patch targets that never name a colour: whether the patch shows a block or the
fixture, and for a block's patches the block's drawn colour, what it rests on (``ROLES``) and the
colour of the block under it. Colour-indexed targets ("what does the red block rest on") let the
earlier tower learn "on" per colour pair; these make it a relation between whatever colours are
drawn. The head is dropped afterwards. ``shifted`` is the image augmentation stage 1 and the
joint stage share; ``describe_loss`` is shared with the query head of stage 2.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from doremi_bt.vlm.dataset import COLORS, SUPPORT_CLASSES, SceneSet
from doremi_bt.vlm.optim import StepLog, adamw, seeded_head, take_step, warmup_cosine
from doremi_bt.vlm.pixels import pixels_from_uint8
from doremi_bt.vlm.resume_point import ResumePoint, StageStart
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
    # Per class, its pixels in each patch ("nothing", -1, is not counted): one comparison per
    # class instead of a one-hot of every pixel, which was most of a step's time at 9 classes.
    counts = torch.stack([(pixels == k).sum(-1) for k in range(colors + 1)], dim=-1)
    presence = (counts > 0).float()
    block_counts = counts[..., :colors]
    dominant = block_counts.argmax(-1)
    dominant[block_counts.amax(-1) == 0] = -1
    return presence, dominant


# What a block rests on, without naming colours: the stage-1 and query heads' classes.
ROLES: tuple[str, ...] = ("held", "table", "fixture", "other", "block")


def role_targets(supports: Any) -> tuple[Any, Any]:
    """Per slot: its role index in ``ROLES`` (-100 when absent) and the slot below it (-1 if none)."""
    import torch

    first_block = SUPPORT_CLASSES.index(COLORS[0])
    below = torch.where(supports >= first_block, supports - first_block, torch.full_like(supports, -1))
    role = torch.where(supports >= first_block, torch.full_like(supports, ROLES.index("block")), supports - 1)
    role = role.masked_fill(supports == SUPPORT_CLASSES.index("absent"), -100)
    return role, below


def describe_loss(logits: Any, role: Any, below: Any, own_rgb: Any, below_rgb: Any) -> tuple[Any, Any]:
    """Loss of a head that states, for some blocks, the block's colour, its role and the colour of
    the block under it: ``logits`` (..., 3 + len(ROLES) + 3), targets per item (role -100: none,
    below -1: not on a block); returns the loss and the role accuracy."""
    import torch

    valid = role >= 0
    if not bool(valid.any()):
        return logits.sum() * 0.0, torch.tensor(float("nan"))
    own, role_logits, under = logits.split([3, len(ROLES), 3], dim=-1)
    loss = torch.nn.functional.cross_entropy(role_logits[valid], role[valid])
    said_own, said_below = torch.sigmoid(own), torch.sigmoid(under)
    loss = loss + 4.0 * torch.nn.functional.mse_loss(said_own[valid], own_rgb[valid])
    on_block = valid & (below >= 0)
    if bool(on_block.any()):
        loss = loss + 4.0 * torch.nn.functional.mse_loss(said_below[on_block], below_rgb[on_block])
    accuracy = (role_logits[valid].argmax(-1) == role[valid]).float().mean()
    return loss, accuracy


def slot_colour(colours: Any, slot: Any) -> Any:
    """``colours`` (B, slots, 3) at ``slot`` (B, K) -> (B, K, 3); slot -1 reads slot 0 (masked later)."""
    import torch

    return torch.gather(colours, 1, slot.clamp(min=0).unsqueeze(-1).expand(-1, -1, 3))


def train_vision(
    model: Any,
    processor: Any,
    scenes: SceneSet,
    config: TrainConfig,
    log: Callable[[str], None],
    resume: ResumePoint | None = None,
) -> None:
    """Stage 1, without naming colours: per patch, whether it shows a block or the fixture, and
    for a block's patches its colour, what it rests on and the colour of the block under it
    (from ``resume``'s point when it is in this stage, writing one every ``checkpoint_every``)."""
    import torch

    vision = model.vision_model
    head = seeded_head(vision.config.hidden_size, 2 + 3 + len(ROLES) + 3, config.seed + 1)
    parameters = [*vision.parameters(), *head.parameters()]
    optimizer = adamw(parameters, config.vision_lr)
    schedule = warmup_cosine(optimizer, config.vision_steps)
    rng = np.random.default_rng([config.seed, 1])
    start = resume.start("vision", config.vision_steps) if resume is not None else StageStart()
    start.restore(rng, head=head, optimizer=optimizer, schedule=schedule)
    roles, belows = role_targets(torch.from_numpy(scenes.supports))
    slot_rgb = torch.from_numpy(np.asarray(scenes.block_rgb, dtype=np.float32))
    patch_px = vision.config.patch_size
    vision.train()
    progress = StepLog(log, "vision", config.vision_steps, config.log_every, "role accuracy", " (patch)")
    for step in range(start.done, config.vision_steps):
        batch = rng.integers(0, len(scenes.images), size=config.batch_images)
        images, batch_masks = shifted(scenes.images[batch], scenes.masks[batch], config.shift_px, rng)
        out = vision(pixel_values=pixels_from_uint8(images, processor))
        logits = head(out.last_hidden_state[:, 1:])
        presence, dominant = patch_targets(torch.from_numpy(batch_masks), patch_px, len(COLORS))
        shows = torch.stack([presence[..., : len(COLORS)].amax(-1), presence[..., len(COLORS)]], dim=-1)
        presence_loss = torch.nn.functional.binary_cross_entropy_with_logits(logits[..., :2], shows)
        index = torch.from_numpy(batch)
        slot = dominant.clamp(min=0)
        role = torch.gather(roles[index], 1, slot).masked_fill(dominant < 0, -100)
        below = torch.gather(belows[index], 1, slot)
        colours = slot_rgb[index]  # (B, slots, 3)
        describe, accuracy = describe_loss(
            logits[..., 2:], role, below, slot_colour(colours, slot), slot_colour(colours, below)
        )
        loss = presence_loss + describe
        take_step(loss, optimizer, schedule, parameters)
        progress.add(step, float(loss.detach()), float(accuracy))
        if resume is not None and (step + 1) % config.checkpoint_every == 0:
            resume.save("vision", step + 1, model, rng, head=head, optimizer=optimizer, schedule=schedule)
    vision.eval()
