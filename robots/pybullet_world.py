"""What every pybullet world shares: its own physics client, closed once, usable with ``with``."""

from __future__ import annotations

from types import TracebackType
from typing import Self

import pybullet as p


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
