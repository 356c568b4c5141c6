"""The vision tower reads the patches that show something, not the bare table.

A block spans a few 8-px patches of a 16 x 16 grid; the table fills most of the frame.
With ``kept_patches=K`` the tower keeps its class token and the K patches whose pixels stand out
most from their surroundings (each keeps its own position embedding), so its attention and
layers run on 1 + K tokens instead of 257: the call's cost falls with them (docs/vlm.md, *Salient
patches*). The choice is a fixed function of the pixels, the same in training and in the
detector, so a model fine-tuned with it is scored the way it was taught.

What stands out: a pixel's colourfulness (max - min channel) away from the frame's median, plus
half its distance from the mean colour of its patch's 3 x 3 patch neighbourhood; a patch scores
its most outstanding pixel. On 1,200 frames of each seed-43 held-out set (named and unseen
colours) 64 such patches held every patch with a block pixel; the fixture's uniform inside may be
dropped, its edges are kept. (A 17-px box around each pixel instead lost 18 block patches of the
unseen-colour frames and cost far more.)
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch
from transformers.models.blip_2.modeling_blip_2 import Blip2VisionEmbeddings

from doremi_bt.errors import ConfigError

NEIGHBOURHOOD_PATCHES = 3  # a block stands out from 3 x 3 patches around it, the table's shading does not
NEIGHBOURHOOD_WEIGHT = 0.5
CONFIG_KEY = "kept_patches"  # in the vision config: config.json carries the choice with the weights


def patch_saliency(pixel_values: Any, patch_px: int) -> Any:
    """(N, 3, H, W) normalised pixels -> (N, patches) scores, patches in the tower's row-major order."""
    count, channels, height, width = pixel_values.shape
    rows, cols = height // patch_px, width // patch_px
    chroma = pixel_values.amax(dim=1) - pixel_values.amin(dim=1)
    chroma_median = chroma.flatten(1).median(dim=1).values.view(count, 1, 1)
    surroundings = torch.nn.functional.avg_pool2d(
        torch.nn.functional.avg_pool2d(pixel_values, patch_px),
        NEIGHBOURHOOD_PATCHES,
        stride=1,
        padding=NEIGHBOURHOOD_PATCHES // 2,
        count_include_pad=False,
    )  # (N, 3, rows, cols)
    by_patch = pixel_values.view(count, channels, rows, patch_px, cols, patch_px)
    apart = (by_patch - surroundings.view(count, channels, rows, 1, cols, 1)).abs().sum(1)
    score = (chroma - chroma_median).abs().view(count, rows, patch_px, cols, patch_px)
    return (score + NEIGHBOURHOOD_WEIGHT * apart).amax(dim=(2, 4)).flatten(1)


def kept_token_index(pixel_values: Any, patch_px: int, kept: int) -> Any:
    """(N, 1 + kept) token indices: the class token (0), then the ``kept`` most salient patches
    (1-based, as the tower numbers them after its class token) in grid order."""
    chosen = patch_saliency(pixel_values, patch_px).topk(kept, dim=1).indices.sort(dim=1).values + 1
    return torch.cat([torch.zeros_like(chosen[:, :1]), chosen], dim=1)


class SalientPatchEmbeddings(Blip2VisionEmbeddings):  # type: ignore[misc]
    """BLIP-2's patch embeddings (the same weights and names), keeping the salient patches."""

    kept_patches: int | None  # None while a stage needs every patch (every_patch)
    patch_px: int

    def forward(self, pixel_values: Any, interpolate_pos_encoding: bool = False) -> Any:
        tokens = super().forward(pixel_values, interpolate_pos_encoding=interpolate_pos_encoding)
        if self.kept_patches is None:
            return tokens
        index = kept_token_index(pixel_values, self.patch_px, self.kept_patches)
        return tokens.gather(1, index.unsqueeze(-1).expand(-1, -1, tokens.shape[-1]))


def check_kept_patches(kept: Any, patches: int) -> None:
    if isinstance(kept, bool) or not isinstance(kept, int) or not 1 <= kept < patches:
        raise ConfigError(
            f"kept_patches={kept!r}; accepted: an integer 1..{patches - 1}, fewer than the tower's "
            f"{patches} patches (or none, to keep them all)"
        )


def keep_salient_patches(model: Any, kept: int) -> Any:
    """``model`` (a BLIP-2) with its vision tower keeping ``kept`` patches, recorded in its config."""
    vision = model.vision_model
    if not isinstance(vision.embeddings, Blip2VisionEmbeddings):  # InstructBLIP's tower, say
        raise ConfigError(
            f"kept_patches is for BLIP-2's vision tower, not {type(vision.embeddings).__name__}; "
            "accepted with this model: none (every patch)"
        )
    config = model.config.vision_config
    check_kept_patches(kept, (config.image_size // config.patch_size) ** 2)
    old = vision.embeddings
    with torch.device("meta"):  # no weights drawn (nor torch's global stream moved): they are old's
        new = SalientPatchEmbeddings(config)
    new.load_state_dict(old.state_dict(), assign=True)
    new.kept_patches = kept
    new.patch_px = int(config.patch_size)
    new.train(old.training)
    vision.embeddings = new
    setattr(config, CONFIG_KEY, kept)
    return model


def kept_patches_of(model: Any) -> int | None:
    """The patches the model's tower keeps, as its config records them (None: all)."""
    value = getattr(model.config.vision_config, CONFIG_KEY, None)
    return None if value is None else int(value)


@contextmanager
def every_patch(model: Any) -> Iterator[None]:
    """The tower reads every patch inside the block: stage 1's targets are per patch, dense."""
    embeddings = model.vision_model.embeddings
    if not isinstance(embeddings, SalientPatchEmbeddings):
        yield
        return
    kept = embeddings.kept_patches
    embeddings.kept_patches = None
    try:
        yield
    finally:
        embeddings.kept_patches = kept


def install_from_config(model: Any) -> Any:
    """A loaded model's tower keeps what its config says (the recorded choice, none by default)."""
    kept = getattr(model.config.vision_config, CONFIG_KEY, None)  # as written, for the check to word
    return model if kept is None else keep_salient_patches(model, kept)
