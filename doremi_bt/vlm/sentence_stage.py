"""Stage 1 for scene sets without object masks (the humanoid's): the vision tower learns each
image's answers directly.

An arm set teaches the tower per-patch object targets (``vision_stage``); a humanoid set has no
masks, only its questions. Every distinct question sentence ("The robot is holding the box",
"The obstacle is not on the left", ...) gets one output of a per-patch linear head, pooled over
the image's tokens by a soft maximum (so a small object's few patches can carry the answer and
the side of an obstacle stays readable), and is taught the labels of the images that were asked
it. Without this stage the tower learns only through the language model, whose first thousand
steps learn each question's prior (measured: answers constant per question kind, 78.6% held-out).
With ``TrainConfig.object_targets`` (the set must carry ``SceneSet.object_masks``), a second
per-patch head is taught beside it what every sentence shares: which food or box the patch
shows, and whether that object is held, on the floor or on which place (a sentence output alone
learns each food-place pair from its own few hundred images). The heads are dropped afterwards;
stages 2 and 3 then run as for an arm set.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import SceneSet
from doremi_bt.vlm.optim import StepLog, adamw, seeded_head, take_step, warmup_cosine
from doremi_bt.vlm.pixels import pixels_from_uint8
from doremi_bt.vlm.train_config import TrainConfig
from doremi_bt.vlm.vision_stage import patch_targets, shifted


def sentence_targets(scenes: SceneSet) -> tuple[list[str], np.ndarray]:
    """The set's distinct question sentences (sorted, case kept) and per image each one's label:
    (N, S) of 1 (holds), 0 (does not) or -1 (not asked of that image)."""
    sentences = sorted({q.text for q in scenes.questions})
    column = {text: k for k, text in enumerate(sentences)}
    targets = np.full((len(scenes.images), len(sentences)), -1, dtype=np.int8)
    for question in scenes.questions:
        targets[question.scene, column[question.text]] = int(question.label)
    return sentences, targets


def pooled_logits(head: Any, tokens: Any) -> Any:
    """Per sentence, the soft maximum over the image's tokens of the head's per-token logits."""
    import torch

    return torch.logsumexp(head(tokens), dim=1) - math.log(tokens.shape[1])


def object_loss(head: Any, patches: Any, masks: Any, roles: Any, patch_px: int) -> tuple[Any, Any]:
    """Loss of the per-patch object head on patch tokens (B, P, H): which objects each patch
    shows (masks (B, H, W), object index or -1) and the role of its dominant object (roles
    (B, K), -1 unknown); returns the loss and the role accuracy."""
    import torch

    objects = roles.shape[1]
    logits = head(patches)
    presence, dominant = patch_targets(masks, patch_px, objects)
    shown = presence[..., :objects]  # patch_targets' last column is the arm's fixture
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits[..., :objects], shown)
    role = torch.gather(roles, 1, dominant.clamp(min=0)).masked_fill(dominant < 0, -1)
    valid = role >= 0
    if not bool(valid.any()):
        return loss, torch.tensor(float("nan"))
    role_logits = logits[..., objects:][valid]
    loss = loss + torch.nn.functional.cross_entropy(role_logits, role[valid])
    return loss, (role_logits.argmax(-1) == role[valid]).float().mean()


def train_vision_on_sentences(
    model: Any, processor: Any, scenes: SceneSet, config: TrainConfig, log: Callable[[str], None]
) -> None:
    """Stage 1 without masks: ``config.vision_steps`` steps of the tower and a sentence head."""
    import torch

    vision = model.vision_model
    sentences, targets = sentence_targets(scenes)
    head = seeded_head(vision.config.hidden_size, len(sentences), config.seed + 1)
    parameters = [*vision.parameters(), *head.parameters()]
    object_head = None
    if config.object_targets and scenes.object_roles is None:
        raise ConfigError(
            "object_targets: the set has no object targets; accepted: a humanoid set rendered "
            "by this version of 'doremi-bt detector dataset --world humanoid'"
        )
    if config.object_targets and scenes.object_roles is not None:
        roles = torch.from_numpy(scenes.object_roles.astype(np.int64))
        role_classes = max(int(roles.max()) + 1, 1)  # the head is dropped: the set's roles suffice
        outputs = roles.shape[1] + role_classes
        object_head = seeded_head(vision.config.hidden_size, outputs, config.seed + 2)
        parameters += list(object_head.parameters())
        log(f"with object targets: {roles.shape[1]} objects, {role_classes} roles per patch")
    optimizer = adamw(parameters, config.vision_lr)
    schedule = warmup_cosine(optimizer, config.vision_steps)
    rng = np.random.default_rng([config.seed, 1])
    log(f"vision stage on {len(sentences)} question sentences (no block masks in the set)")
    vision.train()
    progress = StepLog(
        log, "vision", config.vision_steps, config.log_every, "answer accuracy", " (sentence head)"
    )
    masks = scenes.masks if object_head is None or scenes.object_masks is None else scenes.object_masks
    for step in range(config.vision_steps):
        batch = rng.integers(0, len(scenes.images), size=config.batch_images)
        images, batch_masks = shifted(scenes.images[batch], masks[batch], config.shift_px, rng)
        tokens = vision(pixel_values=pixels_from_uint8(images, processor)).last_hidden_state
        logits = pooled_logits(head, tokens)
        wanted = torch.from_numpy(targets[batch].astype(np.float32))
        asked = wanted >= 0
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits[asked], wanted[asked])
        if object_head is not None:
            patch_px = vision.config.patch_size
            extra, _ = object_loss(
                object_head, tokens[:, 1:], torch.from_numpy(batch_masks), roles[batch], patch_px
            )
            loss = loss + extra
        take_step(loss, optimizer, schedule, parameters)
        accuracy = ((logits.detach()[asked] > 0).float() == wanted[asked]).float().mean()
        progress.add(step, float(loss.detach()), float(accuracy))
    vision.eval()
