"""What every pybullet world shares: its own physics client, closed once, usable with ``with``; its
random streams; the guards that refuse use before a reset or after close; the camera; and the lazy
camera observation."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Generic, Self

import numpy as np
import pybullet as p

from doremi_bt.errors import WorldError
from robots.random_streams import StreamsT, spawn_streams

__all__ = ["CameraObservation", "CameraView", "PybulletWorld"]

_BODY_ID_BITS = (1 << 24) - 1  # pybullet packs (link + 1) << 24 | body into each segmentation pixel


@dataclass(frozen=True)
class CameraView:
    """A square pinhole camera: where it is, what it looks at, and the image it renders."""

    eye_m: tuple[float, float, float]  # [m]
    target_m: tuple[float, float, float]  # [m]
    fov_deg: float  # vertical field of view
    near_m: float  # [m] clipping planes
    far_m: float  # [m]
    size_px: int  # [px] the image is size_px x size_px


class PybulletWorld(Generic[StreamsT]):
    """Base of the worlds: its own physics client from construction on; ``reset`` spawns the world's
    random streams (a dataclass of generators) with :meth:`_spawn_streams` before building a scene."""

    _connected = False  # until __init__ connects: close() stays safe after a failed construction

    def __init__(self, gui: bool) -> None:
        self._gui = gui
        self._streams: StreamsT | None = None  # None until the first reset
        self._cid: int = p.connect(p.GUI if gui else p.DIRECT)
        if self._cid < 0:
            raise WorldError("pybullet could not connect (GUI needs a display; use gui=False)")
        self._connected = True

    def close(self) -> None:
        """Disconnect from pybullet (idempotent)."""
        if self._connected:
            p.disconnect(physicsClientId=self._cid)
            self._connected = False

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ guards
    def _require_connected(self) -> None:
        if not self._connected:
            raise WorldError(f"this {type(self).__name__} is closed; create a new one")

    def _require_reset(self) -> StreamsT:
        """The random streams of this episode; refuses a closed world or one never reset."""
        self._require_connected()
        if self._streams is None:
            raise WorldError(f"call {type(self).__name__}.reset(rng) before using the world")
        return self._streams

    @property
    def _is_reset(self) -> bool:
        return self._streams is not None

    def _spawn_streams(self, rng: np.random.Generator, streams: type[StreamsT]) -> StreamsT:
        """Start an episode's draws: one child generator of ``rng`` per field of ``streams``."""
        self._require_connected()
        self._streams = spawn_streams(rng, streams)
        return self._streams

    @contextmanager
    def _rebuilding(self) -> Iterator[None]:
        """Empty the simulation; with a GUI, draw nothing until the new scene is complete."""
        cid = self._cid
        p.resetSimulation(physicsClientId=cid)
        if self._gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=cid)
        yield
        if self._gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=cid)

    # ------------------------------------------------------------------ camera
    def _camera_image(self, view: CameraView, segmentation: bool) -> tuple[Any, Any]:
        """pybullet's (rgba, segmentation) of the view, TinyRenderer (the same on every machine)."""
        cid = self._cid
        matrix = p.computeViewMatrix(view.eye_m, view.target_m, (0, 0, 1), physicsClientId=cid)
        projection = p.computeProjectionMatrixFOV(
            view.fov_deg, 1.0, view.near_m, view.far_m, physicsClientId=cid
        )
        # Without a mask the render is cheaper; with one, pybullet's default flags.
        flags = {} if segmentation else {"flags": p.ER_NO_SEGMENTATION_MASK}
        _, _, rgba, _, seg = p.getCameraImage(
            view.size_px,
            view.size_px,
            matrix,
            projection,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=cid,
            **flags,
        )
        return rgba, seg

    def _render_view_rgb(self, view: CameraView) -> np.ndarray:
        """The view's colour image, (H, W, 3) uint8."""
        rgba, _ = self._camera_image(view, segmentation=False)
        size = view.size_px
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()

    def _render_view_body_ids(self, view: CameraView) -> np.ndarray:
        """Which body each pixel of the view shows, (H, W) int64 (-1 for none)."""
        _, seg = self._camera_image(view, segmentation=True)
        ids = np.asarray(seg, dtype=np.int64).reshape(view.size_px, view.size_px)
        return np.where(ids < 0, -1, ids & _BODY_ID_BITS)


class CameraObservation:
    """A snapshot handle: the world, the time, and the camera image rendered on first access.

    The image can only be rendered while the world is still at the observed step; reading
    :attr:`rgb` for the first time after the world stepped on raises :class:`WorldError`.
    The world provides ``time_s``, ``step_index`` and ``render_rgb()``.
    """

    def __init__(self, world: Any) -> None:
        self.world = world
        self.time_s: float = world.time_s
        self._step_index: int = world.step_index
        self._rgb: np.ndarray | None = None

    @property
    def rgb(self) -> np.ndarray:
        if self._rgb is None:
            if self.world.step_index != self._step_index:
                raise WorldError(
                    f"observation from t={self.time_s:.3f} s is stale (world now at "
                    f"t={self.world.time_s:.3f} s); read .rgb before stepping the world, "
                    "or call observe() again"
                )
            self._rgb = self.world.render_rgb()
        return self._rgb

    def __repr__(self) -> str:
        rendered = "rendered" if self._rgb is not None else "not rendered"
        return f"{type(self).__name__}(t={self.time_s:.3f} s, image {rendered})"
