"""Camera frames to a BLIP image processor's ``pixel_values``, without PIL where no resize is due.

Training normalises its uint8 scenes directly (``pixels_from_uint8``). The detector does the same
for frames already at the processor's size, which gives the processor's own values (no resize,
rescale by 1/255, normalise) at a sixth of its cost; any other frame goes through the processor.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def pixels_from_uint8(images: np.ndarray, image_processor: Any) -> Any:
    """(N, H, W, 3) uint8 -> normalised (N, 3, H, W) float32, as the image processor does at this size."""
    import torch

    mean = torch.tensor(image_processor.image_mean).view(1, 3, 1, 1)
    std = torch.tensor(image_processor.image_std).view(1, 3, 1, 1)
    values = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
    return (values - mean) / std


def needs_processor(images: Sequence[np.ndarray], image_processor: Any) -> bool:
    """Whether the processor would do more to these frames than rescale and normalise them."""
    size = getattr(image_processor, "size", None)
    height, width = getattr(size, "height", None), getattr(size, "width", None)
    plain = (
        height is not None
        and getattr(image_processor, "do_rescale", False)
        and abs(float(getattr(image_processor, "rescale_factor", 0.0)) - 1 / 255) < 1e-12
        and getattr(image_processor, "do_normalize", False)
        and not getattr(image_processor, "do_center_crop", False)
        and not getattr(image_processor, "do_pad", False)
    )
    return not plain or any(image.dtype != np.uint8 or image.shape[:2] != (height, width) for image in images)


VIEW_OFFSETS_PX = ((2, 2), (-2, -2))  # views=2: the frame moved 2 px down-right and up-left


def shifted_views(pixel_values: Any, views: int) -> Any:
    """(N, 3, H, W) ``pixel_values`` -> (views * N, 3, H, W), view-major: the frames themselves for
    one view; for two, the frames moved by each of ``VIEW_OFFSETS_PX`` (rows, columns; edges
    repeated). Shifting after normalising gives the same values as normalising shifted frames.

    Averaging the model over views moved both ways cancels most of its sensitivity to where a
    block falls on the 16 px patch grid (docs/vlm.md)."""
    import torch

    if views == 1:
        return pixel_values
    if views != len(VIEW_OFFSETS_PX):
        raise ValueError(f"views={views}; accepted: 1 or {len(VIEW_OFFSETS_PX)}")
    pad = max(max(abs(dy), abs(dx)) for dy, dx in VIEW_OFFSETS_PX)
    height, width = pixel_values.shape[2:]
    wide = torch.nn.functional.pad(pixel_values, (pad, pad, pad, pad), mode="replicate")
    # Content moved by (dy, dx) is the padded frame cropped starting at (pad - dy, pad - dx).
    return torch.cat(
        [wide[..., pad - dy : pad - dy + height, pad - dx : pad - dx + width] for dy, dx in VIEW_OFFSETS_PX]
    )


def frames_to_pixel_values(images: Sequence[np.ndarray], image_processor: Any) -> Any:
    """``pixel_values`` for (H, W, 3) RGB frames, as ``image_processor(images=...)`` returns them."""
    if needs_processor(images, image_processor):
        return image_processor(images=list(images), return_tensors="pt")["pixel_values"]
    return pixels_from_uint8(np.stack(images), image_processor)
