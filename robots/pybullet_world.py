"""What every pybullet world shares: its own physics client, closed once, usable with ``with``."""

from __future__ import annotations

from types import TracebackType
from typing import Any, Self

import numpy as np
import pybullet as p

from doremi_bt.errors import WorldError


class PybulletWorld:
    """Base of the worlds: subclasses connect in ``__init__`` and set ``_cid`` and ``_connected``."""

    _cid: int
    _connected: bool = False

    @property
    def physics_client_id(self) -> int:
        return int(self._cid)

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
