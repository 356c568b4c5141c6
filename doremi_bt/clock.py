"""Simulation time. Trees read time from an injected clock, never from the wall clock, so tests are
deterministic and episodes run faster than real time."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from doremi_bt.errors import ConfigError

# Two times closer than this are the same instant; it absorbs float drift in period checks.
TIME_EPSILON_S = 1e-9


@runtime_checkable
class Clock(Protocol):
    @property
    def now_s(self) -> float: ...

    def advance(self, dt_s: float) -> None: ...


class SimClock:
    """Time advanced by the runner in control periods: ``now_s = ticks * dt_s`` (no float drift)."""

    def __init__(self, dt_s: float) -> None:
        if not dt_s > 0:
            raise ConfigError(f"clock period must be > 0 s, got {dt_s!r}")
        self.dt_s = dt_s
        self.ticks = 0

    @property
    def now_s(self) -> float:
        return round(self.ticks * self.dt_s, 9)  # 24 * 0.05 is 1.2000000000000002 otherwise

    def advance(self, dt_s: float | None = None) -> None:
        """One control period on; ``dt_s``, if given, must be that period."""
        if dt_s is not None and abs(dt_s - self.dt_s) > TIME_EPSILON_S:
            raise ConfigError(f"this clock advances in steps of {self.dt_s} s, not {dt_s} s")
        self.ticks += 1

    def __repr__(self) -> str:
        return f"SimClock(dt_s={self.dt_s}, now_s={self.now_s:.3f})"


class ManualClock:
    """A clock a test sets by hand: ``clock.now_s = 0.4`` or ``clock.advance(0.2)``."""

    def __init__(self, now_s: float = 0.0) -> None:
        self._now_s = now_s

    @property
    def now_s(self) -> float:
        return self._now_s

    @now_s.setter
    def now_s(self, value: float) -> None:
        if value < self._now_s:
            raise ConfigError(f"time cannot go back: {value} s < {self._now_s} s")
        self._now_s = value

    def advance(self, dt_s: float) -> None:
        self.now_s = self._now_s + dt_s

    def __repr__(self) -> str:
        return f"ManualClock(now_s={self._now_s:.3f})"
