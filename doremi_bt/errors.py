"""One error family for the whole framework; every message says what was wrong and what is accepted."""

from __future__ import annotations


class DoremiError(Exception):
    """Base class of every error doremi_bt raises on purpose."""


class PlanParseError(DoremiError):
    """Planner text that does not follow the plan format."""


class UnknownNameError(DoremiError, KeyError):
    """A name (skill, task, strategy, object, ...) that no registry knows."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ConfigError(DoremiError, ValueError):
    """A configuration value out of its accepted range."""


class DetectorError(DoremiError):
    """A detector that failed or answered something unusable."""


class PlannerError(DoremiError):
    """A planner that failed or proposed something unusable."""


class WorldError(DoremiError):
    """A world (simulator) that cannot do what was asked."""
