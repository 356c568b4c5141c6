"""The arm world's detector camera and how its blocks look: mixed into ``ArmWorld``.

The camera is rendered at most once per physics state (``ArmWorld._changed`` forgets it) and the
image shared read-only by every asker: the tree's conditions, the ground truth, the detector, the
frame log. Scene sets move the camera and recolour blocks; a reset paints the named colours back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any, cast

import numpy as np
import pybullet as p

from doremi_bt.errors import ConfigError
from robots.arm_config import BLOCK_COLORS
from robots.pybullet_world import CameraView


class ArmCamera:
    """The camera half of ``ArmWorld`` (it lends the world's client, scene and state)."""

    _camera: CameraView
    _rgb: np.ndarray | None

    def set_camera(self, eye_m: Sequence[float], target_m: Sequence[float]) -> None:
        """Move the detector camera (scene sets jitter it); ``reset`` does not move it back."""
        eye, target = (tuple(float(v) for v in point) for point in (eye_m, target_m))
        self._camera = replace(self._camera, eye_m=eye, target_m=target)  # type: ignore[arg-type]
        cast(Any, self)._changed()

    def set_block_rgb(self, name: str, rgb: Sequence[float]) -> None:
        """Draw a block in another colour until the next reset (scene sets randomise colours)."""
        world = cast(Any, self)
        world._require_reset()
        if not world.is_block(name):
            raise ConfigError(f"{name!r} is not a block; accepted: {list(world.block_names())}")
        rgba = (*(float(c) for c in rgb), 1.0)
        p.changeVisualShape(world._body(name), -1, rgbaColor=rgba, physicsClientId=world._cid)
        world._changed()

    def _paint_named_colours(self) -> None:
        """Every block in its configured colour again (pybullet's saved states keep no colours)."""
        world = cast(Any, self)
        for name, colour in zip(world.block_names(), world.config.block_colors, strict=True):
            rgba = BLOCK_COLORS[colour]
            p.changeVisualShape(world._body(name), -1, rgbaColor=rgba, physicsClientId=world._cid)

    def render_rgb(self) -> np.ndarray:
        """Third-person camera image, (H, W, 3) uint8, TinyRenderer; rendered once per physics
        state, read-only (copy it to draw on it)."""
        world = cast(Any, self)
        world._require_reset()
        if self._rgb is None:
            rgb = world._render_view_rgb(self._camera)
            rgb.setflags(write=False)
            self._rgb = rgb
        return self._rgb

    def render_object_mask(self) -> np.ndarray:
        """Which object each camera pixel shows: (H, W) int16, an index into ``object_names()``, or -1.

        Same camera as :meth:`render_rgb`; -1 is the table, the floor, the robot or the sky.
        """
        world = cast(Any, self)
        world._require_reset()
        bodies = world._render_view_body_ids(self._camera)
        mask = np.full(bodies.shape, -1, dtype=np.int16)
        for index, name in enumerate(world.object_names()):
            mask[bodies == world._scene.bodies[name]] = index
        return mask
