"""The settings of one training run (``TrainConfig``) and their checks; numpy-free, torch-free.

The CLI builds its ``detector train`` defaults from these fields, so the CLI and the API share
one recipe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from doremi_bt.errors import ConfigError

# How often a run logs and checkpoints: settings that leave what it makes as it is (its threads do
# not: torch sums in another order). A resume point and the recipe's done-check both ignore them.
RUN_ONLY_SETTINGS = ("log_every", "checkpoint_every")


@dataclass(frozen=True)
class TrainConfig:
    """One training run; the same config and data give the same weights."""

    train_set: str  # one .npz, or several comma-separated
    out_dir: str
    heldout_set: str | None = None
    seed: int = 0
    vision_steps: int = 9000
    language_steps: int = 5000
    joint_steps: int = 3000
    batch_images: int = 48
    batch_questions: int = 128
    vision_lr: float = 1e-3
    language_lr: float = 1e-3
    joint_lr: float = 3e-4  # 3,000 steps at 3e-4 added 1.9 points held out, 1,000 at 1e-4 0.2 (docs/vlm.md)
    threads: int = 2  # the machine's two cores
    log_every: int = 100
    checkpoint_every: int = 1000
    shift_px: int = 2  # stage-1 augmentation: random image shifts up to this many pixels
    vision_from: str | None = None  # a model folder whose vision tower replaces stage 1 (resume)
    resume_from: str | None = None  # a model folder to continue from: all weights, stage 1 skipped
    # Sets without block masks (the humanoid's), both off in the bundled weights' recipe
    # (docs/vlm.md, the humanoid's steps 9-10): stage 1 also learns the set's object targets;
    # the query tokens are taught each asked sentence's answer in stages 2 and 3.
    object_targets: bool = False
    sentence_query_head: bool = False
    # Q-Former query tokens (the image tokens the language model reads); None: the model
    # spec's (8). More tokens keep more of the tower's view for the answers (docs/vlm.md).
    query_tokens: int | None = None
    # ViT patch size; None: an 8 x 8 grid over the set's images (16 px at 128). Finer patches see
    # more of a tower's lower blocks and cost more vision tokens (docs/vlm.md).
    patch_px: int | None = None
    # The vision tower reads its class token and this many salient patches; None: every patch.
    # 64 of the 256 8-px patches cost a third of the call (docs/vlm.md, *Salient patches*).
    kept_patches: int | None = None
    # Sets without block masks: the Q-Former reads the question too (InstructBLIP's form,
    # ``doremi_bt.vlm.image_features``), so its tokens keep what the asked sentence needs.
    question_conditioned: bool = False
    # Arm sets: every pair of every tower in the images asked this many times (0: the set's own
    # questions only), so "on" is contrasted with "above" (doremi_bt.vlm.tower_questions).
    tower_questions: int = 0

    def __post_init__(self) -> None:
        for name in ("vision_steps", "language_steps", "joint_steps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}={getattr(self, name)!r}; accepted: an integer >= 0")
        if not isinstance(self.shift_px, int) or not 0 <= self.shift_px <= 8:
            raise ConfigError(f"shift_px={self.shift_px!r}; accepted: an integer 0..8")
        for name in ("vision_lr", "language_lr", "joint_lr"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name}={value!r}; accepted: a number > 0")
        if self.query_tokens is not None and (
            not isinstance(self.query_tokens, int) or not 1 <= self.query_tokens <= 64
        ):
            raise ConfigError(f"query_tokens={self.query_tokens!r}; accepted: an integer 1..64")
        if self.patch_px is not None and (not isinstance(self.patch_px, int) or not 2 <= self.patch_px <= 64):
            raise ConfigError(
                f"patch_px={self.patch_px!r}; accepted: an integer 2..64 dividing the set's image size"
            )
        if self.kept_patches is not None and (
            isinstance(self.kept_patches, bool)
            or not isinstance(self.kept_patches, int)
            or self.kept_patches < 1
        ):  # the tower's grid bounds it too: checked with the model's sizes (SmallBlip2Spec)
            raise ConfigError(
                f"kept_patches={self.kept_patches!r}; accepted: an integer >= 1, fewer than the tower patches"
            )
        if not isinstance(self.tower_questions, int) or not 0 <= self.tower_questions <= 16:
            raise ConfigError(f"tower_questions={self.tower_questions!r}; accepted: an integer 0..16")
        for name in ("batch_images", "batch_questions", "threads", "log_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)!r}; accepted: an integer >= 1")


def tiny_config(config: TrainConfig) -> TrainConfig:
    """A few steps of every stage (for tests)."""
    return replace(
        config,
        vision_steps=3,
        language_steps=3,
        joint_steps=2,
        batch_images=4,
        batch_questions=8,
        log_every=1,
        checkpoint_every=1000,
    )
