"""The episode's event log: kept in memory and, when given a path, written as JSON lines and flushed
as each event happens, so nothing recorded is lost if the process dies."""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

from doremi_bt.errors import DoremiError


class EventLog:
    """Append-only record of what happened in an episode: ``log.emit("violation", t_s=1.2, ...)``."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.events: list[dict[str, Any]] = []
        self.path = Path(path) if path is not None else None
        self._file: IO[str] | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("w", encoding="utf-8")

    def emit(self, kind: str, **fields: Any) -> dict[str, Any]:
        event = {"kind": kind, **fields}
        self.events.append(event)
        if self._file is not None:
            self._file.write(json.dumps(event, default=str) + "\n")
            self._file.flush()
        return event

    def of_kind(self, *kinds: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] in kinds]

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> EventLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"EventLog({len(self.events)} events, path={str(self.path) if self.path else None!r})"


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """Read a JSONL event log back; a truncated last line (a killed run) is ignored."""
    events = []
    with Path(path).open(encoding="utf-8") as handle:
        for raw in handle:
            raw = raw.strip()
            if not raw:
                continue
            try:
                events.append(json.loads(raw))
            except json.JSONDecodeError:
                break
    return events


RUN_LOG = "events.jsonl"
_NOT_A_RUN = "accepted: a --dump-dir of 'doremi-bt run'"


def read_run_events(run_dir: str | Path) -> list[dict[str, Any]]:
    """The events of the run whose dumps are in ``run_dir``; a folder without a log is an error."""
    log = Path(run_dir) / RUN_LOG
    if not log.is_file():
        raise DoremiError(f"no {RUN_LOG} in {str(run_dir)!r}; {_NOT_A_RUN}")
    return read_events(log)


def not_a_run_log(run_dir: str | Path, error: Exception) -> DoremiError:
    """The error for a log whose events are not what 'doremi-bt run' writes."""
    log = Path(run_dir) / RUN_LOG
    return DoremiError(f"{log} is not an {RUN_LOG} from 'doremi-bt run' ({type(error).__name__}: {error})")
