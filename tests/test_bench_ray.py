"""The Ray backend's chunks: every job once, in order, small enough to share the work out."""

from __future__ import annotations

import pytest

from doremi_bt.bench_ray import CHUNK_JOBS, CHUNKS_PER_WORKER, chunks


@pytest.mark.parametrize(("jobs", "workers"), [(0, 2), (1, 2), (7, 2), (64, 2), (2640, 2), (100, 16)])
def test_chunks_keep_every_job_once_in_order(jobs: int, workers: int) -> None:
    parts = chunks(list(range(jobs)), workers)
    assert [job for part in parts for job in part] == list(range(jobs))
    assert all(1 <= len(part) <= CHUNK_JOBS for part in parts)
    if jobs >= CHUNKS_PER_WORKER * workers:
        assert len(parts) >= CHUNKS_PER_WORKER * workers  # no worker left idle at the end
    if jobs >= CHUNK_JOBS * CHUNKS_PER_WORKER * workers:
        assert len(parts[0]) == CHUNK_JOBS  # long sweeps: full chunks (one Ray task per 8 episodes)
