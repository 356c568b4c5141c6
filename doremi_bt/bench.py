"""Benchmark sweeps: many episodes over tasks, disturbances, strategies, seeds and episode indices,
run in a local process pool or on a Ray cluster, appended to ``episodes.csv`` as each finishes.

Every episode is determined by its job key: (task, disturbance, strategy, seed, episode) and
the configuration it ran under (detector, planner and model, and the task's, strategy's and
episode's options). Its generator's seed is derived from (task, disturbance, seed, episode)
alone, so every strategy meets the same layouts and disturbances, and results do not depend on
the backend or the number of workers. Re-running with the same output folder skips the
episodes recorded under the same key and runs again those that crashed.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
import traceback
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt import defaults
from doremi_bt.bench_ray import run_on_ray
from doremi_bt.bench_safety import check_ray_address, die_with_parent
from doremi_bt.detector import ConfusionRates
from doremi_bt.errors import ConfigError
from doremi_bt.fused_detector import is_fused_spec, parse_fused_spec
from doremi_bt.progress import Progress
from doremi_bt.registry import DETECTORS, PLANNERS, STRATEGIES, TASKS
from doremi_bt.runner import RunSpec, make_task, run, split_spec
from doremi_bt.strategy_spec import parse_strategy_spec, strategy_name
from doremi_bt.sweep_weights import check_detector_weights
from doremi_bt.world_cache import WorldCache

BACKENDS = ("process", "ray")
# Everything that changes an episode: rows recorded under another configuration are not reused.
KEY_FIELDS = (
    "task",
    "disturbance",
    "strategy",
    "seed",
    "episode",
    "detector",
    "planner",
    "planner_model",
    "config",  # JSON: task options, strategy options, detector period, replan budget, time limit
)
ROW_FIELDS = (
    *KEY_FIELDS,
    "episode_seed",
    "success",
    "exec_time_s",
    "replans",
    "detector_queries",
    "aborts",
    "false_aborts",
    "settled_s",
    "ticks",
    "failure_reason",
    "violations",
    "reaction_latencies_s",
    "steps",
    "disturbances",
    "error",
    "wall_s",
)
JSON_FIELDS = ("violations", "reaction_latencies_s", "steps", "disturbances")
# Fields that vary from run to run on the same inputs (timing), left out of comparisons.
NONDETERMINISTIC_FIELDS = ("wall_s",)
MAX_ATTEMPTS = 2  # a job whose worker process died is tried once more, then recorded as an error
# This process's kept world: a worker's episodes with the same world configuration reset it
# rather than build a new one (doremi_bt.world_cache; the records are the same either way).
WORLDS = WorldCache()


@dataclass(frozen=True)
class Setting:
    """One disturbance setting of a task: a label as the paper writes it and the task options."""

    task: str
    disturbance: str
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Job:
    """One episode of a sweep."""

    setting: Setting
    strategy: str  # a registered name, or a spec's label ("doremi:confirmations=2"): the column
    seed: int
    episode: int
    detector: str = "oracle"
    planner: str = "rule"
    planner_model: str | None = None  # for planners serving several models (openai:URL)
    strategy_options: Mapping[str, Any] = field(default_factory=dict)
    detector_period_s: float = defaults.DETECTOR_PERIOD_S
    max_replans: int = defaults.MAX_REPLANS
    time_limit_s: float | None = None  # None: the task's own limit

    @property
    def config(self) -> str:
        """The options beside the names, as canonical JSON (a column of the key)."""
        return json.dumps(
            {
                "task_options": dict(self.setting.options),
                "strategy_options": dict(self.strategy_options),
                "detector_period_s": self.detector_period_s,
                "max_replans": self.max_replans,
                "time_limit_s": self.time_limit_s,
            },
            sort_keys=True,
            separators=(",", ":"),
            default=repr,
        )

    @property
    def key(self) -> tuple[str, ...]:
        return (
            self.setting.task,
            self.setting.disturbance,
            self.strategy,
            str(self.seed),
            str(self.episode),
            self.detector,
            self.planner,
            self.planner_model or "",
            self.config,
        )

    @property
    def episode_seed(self) -> int:
        return episode_seed(self.setting.task, self.setting.disturbance, self.seed, self.episode)

    def spec(self) -> RunSpec:
        return RunSpec(
            task=self.setting.task,
            strategy=strategy_name(self.strategy),
            seed=self.episode_seed,
            planner=self.planner,
            planner_model=self.planner_model,
            detector=self.detector,
            task_options=dict(self.setting.options),
            strategy_options=dict(self.strategy_options),
            detector_period_s=self.detector_period_s,
            max_replans=self.max_replans,
            time_limit_s=self.time_limit_s,
        )


def episode_seed(task: str, disturbance: str, seed: int, episode: int) -> int:
    """A stable 32-bit seed from the episode's identity (``hash()`` is salted per process)."""
    words = [seed, episode, zlib.crc32(task.encode()), zlib.crc32(disturbance.encode())]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def make_jobs(
    settings: Sequence[Setting],
    strategies: Sequence[str],
    seeds: int,
    episodes: int,
    detector: str = "oracle",
    planner: str = "rule",
    planner_model: str | None = None,
    **options: Any,
) -> list[Job]:
    """Every episode of the grid; ``options`` are further ``Job`` fields (``strategy_options``,
    ``detector_period_s``, ``max_replans``, ``time_limit_s``). The names are checked first.

    Each of ``strategies`` is a name or a spec, ``NAME:key=value,...``
    (:mod:`doremi_bt.strategy_spec`): its jobs are labelled by the spec and run with
    ``strategy_options`` updated by the spec's options."""
    if seeds < 1 or episodes < 1:
        raise ConfigError(f"need at least one seed and one episode, got seeds={seeds}, episodes={episodes}")
    if not settings or not strategies:
        raise ConfigError(
            f"the sweep is empty: {len(settings)} settings and {len(strategies)} strategies selected"
        )
    unknown = sorted(set(options) - {"strategy_options", "detector_period_s", "max_replans", "time_limit_s"})
    if unknown:
        raise ConfigError(f"make_jobs does not take {unknown}")
    specs = [parse_strategy_spec(strategy) for strategy in strategies]
    labels = [spec.label for spec in specs]
    twice = sorted({label for label in labels if labels.count(label) > 1})
    if twice:
        raise ConfigError(f"the strategy {twice[0]!r} is selected twice")
    shared = dict(options.pop("strategy_options", None) or {})
    jobs = [
        Job(
            setting,
            spec.label,
            seed,
            episode,
            detector,
            planner,
            planner_model,
            strategy_options={**shared, **spec.options},
            **options,
        )
        for setting in settings
        for spec in specs
        for seed in range(seeds)
        for episode in range(episodes)
    ]
    validate_jobs(jobs)
    return jobs


def validate_jobs(jobs: Sequence[Job]) -> None:
    """Check every name a sweep uses before its first episode: tasks, strategies (with their
    options), detector and planner specs, and the episode options; raise a one-line
    ``ConfigError`` or ``UnknownNameError`` for the first bad one. Task option values are the
    task's to check, episode by episode (an out-of-range setting is a crashed row)."""
    seen: set[tuple[Any, ...]] = set()
    for job in jobs:
        names = (job.setting.task, job.strategy, job.detector, job.planner, job.config)
        if names in seen:
            continue
        seen.add(names)
        TASKS.get(job.setting.task)
        strategy = STRATEGIES.get(strategy_name(job.strategy))
        _check_episode_options(job)
        _check_detector(job.detector)
        _check_planner(job.planner)
        if job.strategy_options:
            skills = make_task(job.setting.task, {}).skills
            try:
                strategy(skills, detector_period_s=job.detector_period_s, **job.strategy_options)
            except TypeError as error:
                raise ConfigError(f"strategy {job.strategy!r}: {error}") from None
            except ValueError as error:  # an option the strategy refuses by its value
                raise ConfigError(f"strategy {job.strategy!r}: {error}") from None


def _check_episode_options(job: Job) -> None:
    period, limit, replans = job.detector_period_s, job.time_limit_s, job.max_replans
    if not (isinstance(period, int | float) and math.isfinite(period) and period > 0):
        raise ConfigError(f"the detector period must be a finite number of seconds > 0, got {period!r}")
    if limit is not None and not (isinstance(limit, int | float) and math.isfinite(limit) and limit > 0):
        raise ConfigError(f"the time limit must be a finite number of seconds > 0, got {limit!r}")
    if not (isinstance(replans, int) and replans >= 0):
        raise ConfigError(f"max replans must be an integer >= 0, got {replans!r}")


def _check_detector(spec: str) -> None:
    if is_fused_spec(spec):  # each member of "holding=suction,*=vlm" on its own
        for members in parse_fused_spec(spec).values():
            for member in members:
                _check_detector(member)
        return
    name, argument = split_spec(spec)
    if name == "oracle":
        if argument:
            ConfusionRates.parse(argument)
        return
    DETECTORS.get(name, built_in=("oracle",))


def _check_planner(spec: str) -> None:
    name, argument = split_spec(spec)
    if name == "rule":
        return
    if name == "script":
        if not Path(argument).is_file():
            raise ConfigError(f"plan script {argument!r} not found; use --planner script:PATH/TO/PLAN.txt")
        return
    PLANNERS.get(name, built_in=("rule", "script"))


def run_job(job: Job) -> dict[str, Any]:
    """Run one episode and return its CSV row; an exception becomes the row's ``error``."""
    start = time.perf_counter()
    row: dict[str, Any] = {name: "" for name in ROW_FIELDS}
    row.update(zip(KEY_FIELDS, job.key, strict=True))
    row.update(episode_seed=job.episode_seed)
    try:
        record = run(job.spec(), worlds=WORLDS).to_dict()
        for name in ROW_FIELDS:
            if name in record and name not in KEY_FIELDS:
                row[name] = json.dumps(record[name]) if name in JSON_FIELDS else record[name]
    except Exception as error:  # one broken episode must not end the sweep
        row.update(success=False, error=f"{type(error).__name__}: {error}", failure_reason="crashed")
        row["steps"] = json.dumps(traceback.format_exc().splitlines()[-3:])
    row["wall_s"] = round(time.perf_counter() - start, 4)
    return row


def read_rows(path: Path) -> list[dict[str, str]]:
    """Complete rows of an episodes.csv; a row cut short by a killed run is dropped. Every row
    has every field of ``ROW_FIELDS`` (a file from an older version lacks some: empty)."""
    if not path.is_file():
        return []
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    return [
        {**dict.fromkeys(ROW_FIELDS, ""), **r}
        for r in rows
        if None not in r.values() and None not in r and r.get("wall_s", "") != ""
    ]


def row_key(row: Mapping[str, Any]) -> tuple[str, ...]:
    return tuple(str(row.get(k, "")) for k in KEY_FIELDS)


def crashed(row: Mapping[str, Any]) -> bool:
    """A row whose episode raised or whose worker died: it is run again on resume."""
    return bool(row.get("error"))


class EpisodeSink:
    """Appends rows to episodes.csv, flushing each, after rewriting the old complete rows: one
    per key (a finished one before a crashed one), without the crashed rows of ``retry``."""

    def __init__(self, path: Path, retry: Iterable[tuple[str, ...]] = ()) -> None:
        self.path = path
        kept: dict[tuple[str, ...], dict[str, str]] = {}
        for row in read_rows(path):
            key = row_key(row)
            if key not in kept or crashed(kept[key]) or not crashed(row):
                kept[key] = row
        again = set(retry)
        old = [r for key, r in kept.items() if not (crashed(r) and key in again)]
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(".csv.tmp")
        with temporary.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=ROW_FIELDS)
            writer.writeheader()
            writer.writerows({k: r.get(k, "") for k in ROW_FIELDS} for r in old)
        os.replace(temporary, path)
        self.done = {row_key(r) for r in old if not crashed(r)}
        self._handle = path.open("a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._handle, fieldnames=ROW_FIELDS)

    def write(self, row: Mapping[str, Any]) -> None:
        self._writer.writerow(row)
        self._handle.flush()
        if not crashed(row):
            self.done.add(row_key(row))

    def close(self) -> None:
        self._handle.close()


def _run_in_processes(jobs: list[Job], workers: int, sink: Callable[[dict[str, Any]], None]) -> None:
    attempts = dict.fromkeys((job.key for job in jobs), 0)
    queue = list(jobs)
    while queue:
        pool = ProcessPoolExecutor(workers, initializer=die_with_parent, initargs=(os.getpid(),))
        with pool:
            futures: dict[Future[dict[str, Any]], Job] = {pool.submit(run_job, job): job for job in queue}
            queue = []
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    job = futures[future]
                    try:
                        sink(future.result())
                    except BrokenProcessPool:
                        attempts[job.key] += 1
                        if attempts[job.key] < MAX_ATTEMPTS:
                            queue.append(job)
                        else:
                            sink(_error_row(job, "a worker process died while running this episode"))


def _error_row(job: Job, message: str) -> dict[str, Any]:
    row: dict[str, Any] = {name: "" for name in ROW_FIELDS}
    row.update(zip(KEY_FIELDS, job.key, strict=True))
    row.update(
        episode_seed=job.episode_seed,
        success=False,
        failure_reason="crashed",
        error=message,
        wall_s=0.0,
    )
    return row


def run_sweep(
    jobs: Iterable[Job],
    out_dir: str | Path,
    *,
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
) -> Path:
    """Run every job not yet in ``out_dir/episodes.csv``; return the CSV's path."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; accepted: {', '.join(BACKENDS)}")
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    all_jobs = list(jobs)
    validate_jobs(all_jobs)  # before any episode, and before the CSV is touched
    if backend == "ray" and address:
        check_ray_address(address)  # Ray itself would retry for minutes without a word
    path = Path(out_dir) / "episodes.csv"
    ran = {(row["detector"], row["task"]) for row in read_rows(path)}
    runs = ((job.detector, job.setting.task) for job in all_jobs)
    check_detector_weights(runs, Path(out_dir), ran)  # before the CSV is rewritten
    sink = EpisodeSink(path, retry={job.key for job in all_jobs})
    todo = [job for job in all_jobs if job.key not in sink.done]
    workers = min(workers, max(len(todo), 1))  # no idle processes: at most one per episode
    bar = Progress(len(todo), skipped=len(all_jobs) - len(todo), enabled=progress)

    def record(row: dict[str, Any]) -> None:
        sink.write(row)
        bar.advance(failed=bool(row.get("error")))

    try:
        if not todo:
            pass
        elif backend == "ray":
            run_on_ray(todo, workers, address, run_job, record, _error_row)
        elif workers == 1:
            for job in todo:
                record(run_job(job))
        else:
            _run_in_processes(todo, workers, record)
    finally:
        WORLDS.close()  # the kept world of the episodes run in this process
        sink.close()
        bar.close()
    return path


def comparable(rows: Iterable[Mapping[str, Any]]) -> list[tuple[tuple[str, str], ...]]:
    """Rows as sorted, hashable tuples without the timing fields, for determinism checks."""
    keyed = []
    for row in rows:
        items = tuple(sorted((k, str(v)) for k, v in row.items() if k not in NONDETERMINISTIC_FIELDS))
        keyed.append(items)
    return sorted(keyed)


def iter_settings(
    settings: Sequence[Setting], tasks: Sequence[str] | None, disturbances: Sequence[str] | None
) -> Iterator[Setting]:
    """The settings of ``tasks`` (all when None) whose labels are in ``disturbances`` (all when None)."""
    known_tasks = sorted({s.task for s in settings})
    for task in tasks or ():
        if task not in known_tasks:
            raise ConfigError(f"unknown benchmark task {task!r}; known: {', '.join(known_tasks)}")
    known = sorted({s.disturbance for s in settings})
    for label in disturbances or ():
        if label not in known:
            raise ConfigError(f"unknown disturbance {label!r}; known: {', '.join(known)}")
    for setting in settings:
        if (tasks is None or setting.task in tasks) and (
            disturbances is None or setting.disturbance in disturbances
        ):
            yield setting
