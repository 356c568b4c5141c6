"""Run a registered task under a strategy: resolve names, build the episode, write dumps and logs.

``RunSpec`` names everything by string so the CLI, the benchmark and users' scripts share one path:

    record = run(RunSpec(task="symbolic-stack", strategy="doremi", seed=0, dump_dir="out"))
"""

from __future__ import annotations

import inspect
import json
import math
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

from doremi_bt import defaults
from doremi_bt.detector import ConfusionRates, Detector, LaggedDetector, NoisyDetector, TimedDetector
from doremi_bt.dumps import clear_run_files, write_tree_dumps
from doremi_bt.episode import Episode, EpisodeLimits, EpisodeRecord
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.events import EventLog
from doremi_bt.frames import FrameRecordingLog, require_camera
from doremi_bt.fused_detector import build_fused_detector, is_fused_spec
from doremi_bt.planner import Planner, ScriptedPlanner
from doremi_bt.registry import DETECTORS, PLANNERS, STRATEGIES, TASKS
from doremi_bt.streams import EpisodeStreams
from doremi_bt.task import Task
from doremi_bt.tree import EpisodeTree
from doremi_bt.world import World
from doremi_bt.world_cache import WorldCache


@dataclass(frozen=True)
class RunSpec:
    """Everything that determines an episode: the same spec gives the same episode."""

    task: str
    strategy: str = "doremi"
    seed: int = 0
    planner: str = "rule"
    planner_model: str | None = None  # a model name, for planners that serve several (openai:URL)
    detector: str = "oracle"
    task_options: Mapping[str, Any] = field(default_factory=dict)
    strategy_options: Mapping[str, Any] = field(default_factory=dict)
    detector_period_s: float = defaults.DETECTOR_PERIOD_S
    max_replans: int = defaults.MAX_REPLANS
    time_limit_s: float | None = None  # None: the task's own limit
    dump_dir: str | Path | None = None
    images: bool = True
    gui: bool = False
    frames: int = 0  # detector camera frames to keep in frames.jsonl for the viewer (0: none)

    def __post_init__(self) -> None:
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")


def make_task(name: str, options: Mapping[str, Any]) -> Task:
    factory = TASKS.get(name)
    try:
        inspect.signature(factory).bind(**options)
    except TypeError:
        accepted = [p for p in inspect.signature(factory).parameters if p != "self"]
        raise ConfigError(
            f"task {name!r} does not take the options {sorted(options)}; "
            f"it accepts: {', '.join(accepted) or 'none'}"
        ) from None
    task: Task = factory(**options)
    return task


def split_spec(spec: str) -> tuple[str, str]:
    """``"blip2:/models/x"`` -> ``("blip2", "/models/x")``; ``"oracle"`` -> ``("oracle", "")``."""
    name, _, argument = spec.partition(":")
    return name.strip(), argument.strip()


def make_detector(spec: str, task: Task, world: World, rng: np.random.Generator) -> Detector:
    """The detector ``spec`` names; ``rng`` is the detector's own stream (its noise, its sampling).

    A fused spec (``holding=suction,*=oracle``: an ``=`` with no ``:`` before it) routes each
    constraint kind to the detector of its sub-spec (``doremi_bt.fused_detector``); the members
    share ``rng``."""
    if is_fused_spec(spec):
        return build_fused_detector(spec, lambda sub_spec: make_detector(sub_spec, task, world, rng))
    name, argument = split_spec(spec)
    if name == "oracle":
        oracle = task.oracle(world)
        # "oracle:tpr=0.9,fpr=0.1" or "oracle:prepare_food/before_finetune": a confused oracle.
        return NoisyDetector(oracle, ConfusionRates.parse(argument), rng) if argument else oracle
    factory = DETECTORS.get(name, built_in=("oracle",))
    detector: Detector = factory(argument, task=task, world=world, rng=rng)
    return detector


def _seconds_and_spec(argument: str, name: str, zero_ok: bool, example: str) -> tuple[float, str]:
    """``"S:SPEC"`` of a wrapping detector (``timed``, ``lagged``) as (S, SPEC), or a one-line error."""
    seconds, sep, inner_spec = argument.partition(":")
    try:
        value = float(seconds)
    except ValueError:
        value = math.nan
    if (
        not sep
        or not inner_spec.strip()
        or not (math.isfinite(value) and (value > 0 or (zero_ok and value == 0)))
    ):
        bound = ">= 0" if zero_ok else "> 0"
        raise ConfigError(
            f"detector '{name}:{argument}' must look like '{name}:SECONDS:DETECTOR' with SECONDS {bound}, "
            f"e.g. '{example}'"
        )
    return value, inner_spec


def make_lagged_detector(argument: str, task: Any, world: Any, rng: Any) -> LaggedDetector:
    """The ``lagged`` detector: ``"S:SPEC"``, the detector ``SPEC`` whose answers arrive S s of sim
    time after the frame they judge, e.g. ``--detector lagged:1:oracle`` (``--detector-latency 1``)."""
    latency_s, inner_spec = _seconds_and_spec(argument, "lagged", True, "lagged:0.5:oracle")
    return LaggedDetector(make_detector(inner_spec, task, world, rng), latency_s)


def make_timed_detector(argument: str, task: Any, world: Any, rng: Any) -> TimedDetector:
    """The ``timed`` detector: ``"S:SPEC"``, the detector ``SPEC`` with a budget of S s per call,
    e.g. ``--detector timed:2:vlm``."""
    timeout_s, inner_spec = _seconds_and_spec(argument, "timed", False, "timed:2:oracle")
    return TimedDetector(make_detector(inner_spec, task, world, rng), timeout_s)


def make_planner(
    spec: str, task: Task, model: str | None = None, rng: np.random.Generator | None = None
) -> Planner:
    """The planner ``spec`` names; a registered factory gets ``rng``, the planner's own stream."""
    name, argument = split_spec(spec)
    if name == "rule":
        return task.planner()
    if name == "script":
        path = Path(argument)
        if not path.is_file():
            raise ConfigError(f"plan script {argument!r} not found; use --planner script:PATH/TO/PLAN.txt")
        return ScriptedPlanner(path.read_text(encoding="utf-8"), actions=task.skills.actions())
    factory = PLANNERS.get(name, built_in=("rule", "script"))
    planner: Planner = factory(argument, task=task, model=model, rng=rng)
    return planner


class TreeDumper:
    """Writes numbered tree dumps at the start, around every replan, and at the end, each titled
    with its tick and sim time. It watches every tick for the nodes that ran, so a dump can tell a
    halted node (INVALID after running: an abort, a replan) from one that never ran."""

    def __init__(self, out_dir: Path, images: bool, now_s: Callable[[], float] = lambda: 0.0) -> None:
        self.out_dir = out_dir
        self.images = images
        self.now_s = now_s
        self.count = 0
        self.written: list[Path] = []
        self.ran: set[object] = set()

    def watch(self, tree: EpisodeTree) -> None:
        """Call once the tree is built: from then on it notes the nodes each tick reaches."""
        tree.tree.add_post_tick_handler(self._note_ran)

    def _note_ran(self, tree: py_trees.trees.BehaviourTree) -> None:
        self.ran.update(node.id for node in tree.root.iterate() if node.status != Status.INVALID)

    def __call__(self, tree: EpisodeTree, reason: str) -> None:
        caption = f"{reason}: tick {tree.count}, sim time {self.now_s():.2f} s"
        stem = f"{self.count:02d}-{reason}"
        self.written += write_tree_dumps(tree.root, self.out_dir, stem, self.images, self.ran, caption)
        self.count += 1


def build_episode(
    spec: RunSpec, events: EventLog | None = None, worlds: WorldCache | None = None
) -> tuple[Episode, Task]:
    """Resolve the spec's names and return an un-built episode and its task. With ``worlds``, the
    world comes from that cache (a kept one, reset) and stays there: the caller must not close it."""
    task = make_task(spec.task, spec.task_options)
    strategy_cls = STRATEGIES.get(spec.strategy)
    strategy = strategy_cls(task.skills, detector_period_s=spec.detector_period_s, **spec.strategy_options)
    streams = EpisodeStreams.from_seed(spec.seed)
    planner = make_planner(spec.planner, task, spec.planner_model, streams.planner)
    if worlds is None:
        world, kept = task.make_world(streams.world, gui=spec.gui), False
    else:
        world, kept = worlds.world(task, streams.world, gui=spec.gui)
    try:
        detector = make_detector(spec.detector, task, world, streams.detector)
        limits = EpisodeLimits(
            time_limit_s=spec.time_limit_s if spec.time_limit_s is not None else task.time_limit_s,
            max_replans=spec.max_replans,
            settle_s=task.settle_s,
        )
    except DoremiError:
        if not kept:
            world.close()
        raise
    episode = Episode(
        task=task.instruction,
        task_name=spec.task,
        world=world,
        planner=planner,
        strategy=strategy,
        detector=detector,
        oracle=task.oracle(world),
        limits=limits,
        events=events,
        seed=spec.seed,
        goal_check=task.goal_reached,
        goal_shortfall=task.goal_shortfall,
        urgent_constraints=task.urgent_constraints,
    )
    return episode, task


def run(spec: RunSpec, worlds: WorldCache | None = None) -> EpisodeRecord:
    """Run one episode. Errors in setting it up raise; errors during it end it with a reason.

    ``worlds``: a cache to take the world from and leave it in for the next episode (reset, not
    rebuilt: the same record as a fresh world's); a world whose episode raised is closed.

    Whatever ends the episode, ``record.json`` and ``events.jsonl`` hold it to the end, with an
    ``episode_end`` event and a failure reason: the project's errors (a planner's, a
    detector's, a world's) end the episode and the record is returned; ``KeyboardInterrupt``
    ends it as "interrupted" and anything else as "crashed" (with an ``error`` event carrying
    the traceback), and then goes on up, so a Ctrl-C still stops the run and a bug is not hidden.
    """
    out = Path(spec.dump_dir) if spec.dump_dir is not None else None
    episode, _ = build_episode(spec, worlds=worlds)
    world, raised = episode.world, False

    def release() -> None:  # a world the cache keeps stays open, unless its episode raised
        if worlds is None or not worlds.holds(world):
            world.close()
        elif raised:
            worlds.discard(world)

    # Opened only once the setup succeeded: a bad spec must not empty an earlier run's log.
    try:
        events = episode.events = _event_log(spec, out, world)
    except DoremiError:
        raised = True
        release()
        raise
    dumper = TreeDumper(out, spec.images, lambda: episode.now_s) if out is not None else None
    try:
        try:
            tree = episode.build()
        except DoremiError as error:
            episode.fail(f"planning failed: {error}")
            return episode.finalise()
        if dumper is not None:
            dumper.watch(tree)
            dumper(tree, "start")
            tree.plan_changed.append(lambda t, reason: dumper(t, reason))
        record = episode.run()
        if dumper is not None:
            dumper(tree, "end")
        return record
    except BaseException as error:
        raised = True
        _record_abnormal_end(episode, error)
        raise
    finally:
        release()
        events.close()
        if out is not None:
            (out / "record.json").write_text(json.dumps(episode.finalise().to_dict(), indent=2) + "\n")


def _event_log(spec: RunSpec, out: Path | None, world: World) -> EventLog:
    """The episode's log; in a dump folder, once the earlier run's files there are removed (so
    none of them passes for this run's)."""
    if out is None:
        return EventLog(None)
    if spec.frames:
        require_camera(world, spec.frames)
    clear_run_files(out)
    if spec.frames:
        return FrameRecordingLog(out / "events.jsonl", world, spec.frames)
    return EventLog(out / "events.jsonl")


def _record_abnormal_end(episode: Episode, error: BaseException) -> None:
    """End an episode that an exception cut short, saying why, unless it had already ended."""
    if episode.finished:
        return
    try:
        if isinstance(error, KeyboardInterrupt):
            reason = f"interrupted (KeyboardInterrupt) at {episode.now_s:.2f} s"
        else:
            reason = f"crashed: {type(error).__name__}: {error}"
            episode.emit("error", message=reason, traceback=traceback.format_exc())
        episode.fail(reason)
    except Exception as late:  # the log itself failed: keep the first error, which goes on up
        episode.failure_reason = episode.failure_reason or f"{type(error).__name__}: {error} ({late!r})"
        episode.finished = True
