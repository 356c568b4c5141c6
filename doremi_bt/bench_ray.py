"""The sweep's Ray backend: episodes run in chunks, one Ray task per chunk.

One task per episode cost Ray's scheduling and a result transfer for every 0.3 s episode, and
scattered one setting's episodes over the workers, each of which keeps one world
(``doremi_bt.world_cache``): measured on 2 workers, 1.71x one process against the process pool's
1.91x. A chunk is a run of consecutive jobs (one setting's episodes, one world); chunks stay
small enough that every worker gets several and a killed sweep loses at most a chunk per worker
(a resume runs those episodes again).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from doremi_bt.errors import ConfigError

JobT = TypeVar("JobT")
CHUNK_JOBS = 8  # at most this many episodes per Ray task
CHUNKS_PER_WORKER = 4  # at least this many chunks per worker, so that the workers end together


def chunks(jobs: Sequence[JobT], workers: int) -> list[list[JobT]]:
    """``jobs`` cut, in order, into runs of at most :data:`CHUNK_JOBS`, and at least
    :data:`CHUNKS_PER_WORKER` runs per worker where there are enough jobs."""
    size = max(1, min(CHUNK_JOBS, len(jobs) // (CHUNKS_PER_WORKER * max(workers, 1))))
    return [list(jobs[start : start + size]) for start in range(0, len(jobs), size)]


def run_chunk(run_job: Callable[[JobT], dict[str, Any]], jobs: list[JobT]) -> list[dict[str, Any]]:
    """The rows of a chunk's episodes, run one after the other in one Ray worker."""
    return [run_job(job) for job in jobs]


def run_on_ray(
    jobs: list[JobT],
    workers: int,
    address: str | None,
    run_job: Callable[[JobT], dict[str, Any]],
    sink: Callable[[dict[str, Any]], None],
    error_row: Callable[[JobT, str], dict[str, Any]],
) -> None:
    """Run ``jobs`` on Ray (a local instance with ``workers`` CPUs, or the cluster at ``address``),
    handing each row to ``sink`` as its chunk finishes; a chunk Ray could not run gives every
    episode of it an ``error_row``."""
    try:
        import ray
    except ImportError as error:
        raise ConfigError("--backend ray needs the 'ray' package (pip install ray)") from error
    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            try:
                ray.init(address=address, **options)
            except (ConnectionError, RuntimeError, ValueError) as error:  # reachable, but not Ray
                raise ConfigError(f"cannot connect to the Ray cluster at {address!r}: {error}") from None
        else:  # a local Ray instance with one CPU per worker
            ray.init(num_cpus=workers, **options)
    try:
        remote: Any = ray.remote(run_chunk)
        futures = {remote.remote(run_job, chunk): chunk for chunk in chunks(jobs, workers)}
        pending = list(futures)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                try:
                    rows = ray.get(ref)
                except Exception as error:  # a worker that died, or a task Ray could not run
                    rows = [error_row(job, f"ray: {type(error).__name__}: {error}") for job in futures[ref]]
                for row in rows:
                    sink(row)
    finally:
        if started_here:
            ray.shutdown()
