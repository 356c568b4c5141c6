"""Carry a trained vision tower over to another ViT patch size or image size (``detector train
--patch-px`` or a set of another image size, with ``--resume-from`` or ``--vision-from`` a folder
of another size).

Only two tensors depend on the patch size: the patch embedding's kernel and the position
embeddings. The kernel is mapped so that a new patch embeds as the old kernel embeds that patch
resized to the old size, ``<resize(x), w_old> = <x, R^T w_old>`` (exact for every patch ``x``;
FlexiViT's resize, the direction that needs no pseudo-inverse). At 8 px from 16 px the tower
starts as the old one looking at the image upsampled 2x; the position grid is interpolated the
same way. At the same patch size on larger images only the position grid is interpolated: the
tower starts as the old one looking at the image upsampled. Training then adapts it (docs/vlm.md).
"""

from __future__ import annotations

from typing import Any

PATCH_KERNEL = "embeddings.patch_embedding.weight"
POSITIONS = "embeddings.position_embedding"


def _resize_matrix(new_px: int, old_px: int) -> Any:
    """R with ``R @ x.flatten() == resize(x).flatten()`` for a ``new_px`` square patch ``x``
    resized (bilinear, antialiased when shrinking) to ``old_px``: shape (old_px², new_px²)."""
    import torch
    import torch.nn.functional as F

    basis = torch.eye(new_px * new_px).reshape(new_px * new_px, 1, new_px, new_px)
    resized = F.interpolate(
        basis, size=(old_px, old_px), mode="bilinear", align_corners=False, antialias=True
    )
    return resized.reshape(new_px * new_px, old_px * old_px).T


def resize_patch_kernel(kernel: Any, new_px: int) -> Any:
    """A (hidden, channels, old, old) patch kernel as a (hidden, channels, new, new) one."""
    hidden, channels, old_px, _ = kernel.shape
    resize = _resize_matrix(new_px, old_px).to(kernel.dtype)
    flat = kernel.reshape(hidden * channels, old_px * old_px) @ resize
    return flat.reshape(hidden, channels, new_px, new_px).contiguous()


def resize_positions(positions: Any, new_grid: int) -> Any:
    """(1, 1 + old_grid², hidden) position embeddings (class token first) on a new_grid² grid."""
    import torch
    import torch.nn.functional as F

    cls, grid = positions[:, :1], positions[:, 1:]
    old_grid = round(grid.shape[1] ** 0.5)
    hidden = grid.shape[2]
    square = grid.reshape(1, old_grid, old_grid, hidden).permute(0, 3, 1, 2)
    resized = F.interpolate(square, size=(new_grid, new_grid), mode="bicubic", align_corners=False)
    return torch.cat([cls, resized.permute(0, 2, 3, 1).reshape(1, new_grid * new_grid, hidden)], dim=1)


def fit_patch_size(weights: dict[str, Any], target: dict[str, Any], prefix: str) -> bool:
    """Resize, in place, ``weights``' patch kernel and positions (keys ``prefix`` + the names
    above) to the shapes of ``target`` (a model's state dict, same keys); returns whether any was
    resized. Anything else of another shape is left for the loader to refuse."""
    kernel_key, positions_key = prefix + PATCH_KERNEL, prefix + POSITIONS
    if any(key not in weights or key not in target for key in (kernel_key, positions_key)):
        return False
    resized = False
    new_px = target[kernel_key].shape[-1]
    if weights[kernel_key].shape[-1] != new_px:
        weights[kernel_key] = resize_patch_kernel(weights[kernel_key], new_px)
        resized = True
    if weights[positions_key].shape != target[positions_key].shape:  # another grid: patch or image size
        new_grid = round((target[positions_key].shape[1] - 1) ** 0.5)
        weights[positions_key] = resize_positions(weights[positions_key], new_grid)
        resized = True
    return resized
