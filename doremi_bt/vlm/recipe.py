"""The bundled arm weights' recipe as one command: ``doremi-bt detector reproduce``.

The weights in ``doremi_bt/vlm/weights`` were found step by step (docs/vlm.md, *The bundled
weights*): four scene sets, a vision tower, a 16-px model trained on it in three runs that each
resume the one before, then three more runs at 8-px patches and two whose tower keeps 64 salient
patches (``doremi_bt.vlm.salient_patches``). Every argument below is the one
recorded in that run's ``training.json`` and in each scene set's stored config, so this is that
chain, not the defaults of ``detector train`` (which make its first model only). Each run also
keeps its recorded thread count: torch's sums come out in another order on another count, which
moves the weights by float rounding (the same threads repeat a run bit for bit).

A step whose output is already complete (a scene set on disk; a model folder whose
``training.json`` says ``done``), made with the same arguments, is skipped, so an interrupted run
starts again at the step it was in (a scene set is written under another name and renamed when
complete), a training step at its last checkpoint (``doremi_bt.vlm.resume_point``: the same
bits). One made with other arguments (a shrunk run's in the same folder) is an error, never taken
as done. A training step on fewer threads than the machine has cores draws the later sets beside
it (:func:`sets_beside`). The loop frames come from DoReMi episodes run by today's code, so a set
drawn again is the same only while the episodes are, and the weights with it (they changed on
2026-12-25, when a failed step began to get a scene description: docs/vlm.md, *The bundled
weights*). Before it draws a set, a run therefore draws the first loop frames of one and compares
them with those recorded beside the bundled weights (``loop_frames.json``), and says whether it
makes the bundled bits or comparable weights (:func:`check_loop_frames`). ``scale`` shrinks every
set and every stage's steps (a smoke run of the whole chain in minutes; the tests use it).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import DatasetConfig
from doremi_bt.vlm.train_config import RUN_ONLY_SETTINGS, TrainConfig

DEFAULT_WORK_DIR = "out/vlm-recipe"
FINAL_MODEL = "k64-anneal"  # the folder that is copied to doremi_bt/vlm/weights to bundle it
TRAIN_SEED1 = ("train.npz", "train-seed1.npz")
LOOP_SET = "loop-seed2.npz"  # the set of loop frames alone, whose first frames are checked
THREE_SETS = ("train.npz", "train-seed1.npz", LOOP_SET)
LOOP_FRAMES_RECORD = "loop_frames.json"  # in the bundled weights' folder and in each final model's
CHECKED_LOOP_FRAMES = 60  # 4 s of episodes; the code of 2026-12-25 parts from the record at frame 47


@dataclass(frozen=True)
class SceneSetStep:
    out: str  # file name under the work folder
    scenes: int
    episode_frames: int
    seed: int
    split: str = "train"
    palette: str = "mixed"
    camera_jitter: float = 0.25
    minutes: int = 0  # measured on this 2-core machine (docs/vlm.md), for the plan it prints


@dataclass(frozen=True)
class TrainStep:
    out: str  # folder name under the work folder
    train_sets: tuple[str, ...]
    language_steps: int
    joint_steps: int
    joint_lr: float
    language_lr: float = 1e-3
    resume_from: str | None = None
    vision_from: str | None = None
    patch_px: int | None = None
    kept_patches: int | None = None
    threads: int = 2  # as recorded; another count gives comparable weights, not the same bits
    minutes: int = 0


def _kept_64(out: str, joint_lr: float, resume_from: str) -> TrainStep:
    """One of the last two runs, as recorded: 3,000 joint steps on one thread, 64 salient patches."""
    return TrainStep(
        out,
        ("train.npz",),
        0,
        3000,
        joint_lr,
        resume_from=resume_from,
        patch_px=8,
        kept_patches=64,
        threads=1,
        minutes=20,
    )


STEPS: tuple[SceneSetStep | TrainStep, ...] = (
    SceneSetStep("train.npz", 26000, 18000, seed=0, minutes=8),
    SceneSetStep(
        "heldout.npz", 600, 600, seed=0, split="heldout", palette="named", camera_jitter=0.0, minutes=1
    ),
    # Stage 1 alone (9,000 steps): the recorded run took its tower from a run stopped in its
    # language stage (out/vlm/tower, 2 threads); this one stops there by design.
    TrainStep("tower", ("train.npz",), 0, 0, 3e-4, minutes=22),
    TrainStep("blip2", ("train.npz",), 5000, 3000, 3e-4, vision_from="tower", threads=1, minutes=37),
    SceneSetStep("train-seed1.npz", 26000, 18000, seed=1, minutes=9),
    TrainStep("blip2-data", TRAIN_SEED1, 3000, 2000, 3e-4, language_lr=3e-4, resume_from="blip2", minutes=13),
    SceneSetStep("loop-seed2.npz", 0, 12000, seed=2, minutes=4),
    TrainStep(
        "blip2-loop",
        ("loop-seed2.npz", "train-seed1.npz"),
        0,
        1500,
        1e-4,
        resume_from="blip2-data",
        minutes=7,
    ),
    TrainStep(
        "vlm8-resumed", ("train.npz",), 0, 3000, 3e-4, resume_from="blip2-loop", patch_px=8, minutes=21
    ),
    TrainStep("vlm8-more", THREE_SETS, 0, 4000, 3e-4, resume_from="vlm8-resumed", patch_px=8, minutes=33),
    TrainStep("vlm8-anneal", THREE_SETS, 0, 4000, 1e-4, resume_from="vlm8-more", patch_px=8, minutes=32),
    # The tower reads its class token and 64 salient patches (doremi_bt.vlm.salient_patches): half
    # the detector's call, every held-out row as good or better (docs/vlm.md, *Salient patches*).
    _kept_64("k64", 3e-4, resume_from="vlm8-anneal"),
    _kept_64(FINAL_MODEL, 1e-4, resume_from="k64"),
)
# Settings that may differ between a step and its resumption without changing what it makes (a
# scene set's shard is its part of the whole).
RUN_SETTINGS = (*RUN_ONLY_SETTINGS, "shard")
PATH_SETTINGS = ("train_set", "heldout_set", "out_dir", "resume_from", "vision_from")  # names compared
# A record written before a setting existed was made with that setting's default.
SETTING_DEFAULTS = {
    f.name: f.default for f in (*fields(TrainConfig), *fields(DatasetConfig)) if f.default is not MISSING
}


def scaled(count: int, scale: float) -> int:
    """A count shrunk by ``scale``, at least 1 where it was not 0."""
    return 0 if count == 0 else max(1, math.ceil(count * scale))


def dataset_config(step: SceneSetStep, scale: float) -> DatasetConfig:
    return DatasetConfig(
        scenes=scaled(step.scenes, scale),
        episode_frames=scaled(step.episode_frames, scale),
        seed=step.seed,
        split=step.split,
        palette=step.palette,
        camera_jitter=step.camera_jitter,
    )


def train_config(step: TrainStep, work: Path, scale: float, threads: int | None = None) -> TrainConfig:
    """The step's run; ``threads`` None: the count it was recorded with."""
    config = TrainConfig(
        train_set=",".join(str(work / name) for name in step.train_sets),
        heldout_set=str(work / "heldout.npz"),
        out_dir=str(work / step.out),
        language_steps=step.language_steps,
        language_lr=step.language_lr,
        joint_steps=step.joint_steps,
        joint_lr=step.joint_lr,
        resume_from=str(work / step.resume_from) if step.resume_from else None,
        vision_from=str(work / step.vision_from) if step.vision_from else None,
        patch_px=step.patch_px,
        kept_patches=step.kept_patches,
        threads=threads or step.threads,
    )
    if scale >= 1.0:
        return config
    return replace(
        config,
        vision_steps=scaled(config.vision_steps, scale),
        language_steps=scaled(config.language_steps, scale),
        joint_steps=scaled(config.joint_steps, scale),
        batch_images=min(config.batch_images, 4),
        batch_questions=min(config.batch_questions, 16),
        log_every=1,
    )


def step_done(step: SceneSetStep | TrainStep, work: Path, scale: float, threads: int | None = None) -> bool:
    """Whether the step's output is complete. One made with other arguments (another ``scale`` or
    ``threads``, a run of another recipe in the same folder) is an error, never taken as done nor
    overwritten."""
    target = work / step.out
    if isinstance(step, SceneSetStep):
        if not target.is_file():
            return False
        made, wanted = _stored_set_config(target), asdict(dataset_config(step, scale))
    else:
        record = _read_json(target / "training.json")
        if record is None or record.get("stage") != "done":
            return False  # absent or cut off: that step runs again
        made, wanted = dict(record.get("train", {})), asdict(train_config(step, work, scale, threads))
    made_as, wanted_as = _comparable(made, wanted), _comparable(wanted, wanted)
    differing = [
        f"{key}={made_as[key]!r} where it has {wanted_as[key]!r}"
        for key in wanted_as
        if made_as[key] != wanted_as[key]
    ]
    if differing:
        raise ConfigError(
            f"{str(target)!r} was made with other arguments than this recipe at scale {scale:g} "
            f"({', '.join(differing)}); accepted: "
            "the --scale and --threads it was made with, another --work-dir, or delete it"
        )
    return True


def _comparable(settings: dict[str, Any], keys: dict[str, Any]) -> dict[str, Any]:
    """``settings`` on the keys of ``keys`` that decide what a step makes, paths by file name (the
    work folder may be named another way on resuming)."""
    out: dict[str, Any] = {}
    for key in keys:
        if key in RUN_SETTINGS:
            continue
        value = settings.get(key, SETTING_DEFAULTS.get(key))
        if key in PATH_SETTINGS and isinstance(value, str):
            value = [Path(part).name for part in value.split(",")]
        out[key] = value
    return out


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        loaded = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return loaded if isinstance(loaded, dict) else None


def _stored_set_config(path: Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as stored:
            loaded = json.loads(str(stored["config"]))
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return {}  # unreadable: not this recipe's set
    return loaded if isinstance(loaded, dict) else {}


def image_digests(images: np.ndarray) -> list[str]:
    return [hashlib.sha256(image.tobytes()).hexdigest()[:16] for image in images]


def loop_frame_digests(frames: int) -> list[str]:
    """A digest of each of the first ``frames`` images of the recipe's loop-frame set, drawn by
    this code (a set's first frames do not depend on its size)."""
    from doremi_bt.vlm.dataset import generate_scenes

    (loop_set,) = [s for s in STEPS if isinstance(s, SceneSetStep) and s.out == LOOP_SET]
    config = replace(dataset_config(loop_set, 1.0), episode_frames=frames)
    return image_digests(generate_scenes(config, workers=1).images)


def record_loop_frames(work: Path, model: Path, frames: int) -> None:
    """Write into ``model`` the digests of the first ``frames`` images of the loop-frame set in
    ``work`` it was trained on: what a later run is checked against once it is bundled."""
    with np.load(work / LOOP_SET, allow_pickle=False) as stored:
        digests = image_digests(stored["images"][:frames])
    record = json.dumps({"frames": digests}, indent=1) + "\n"
    (model / LOOP_FRAMES_RECORD).write_text(record, encoding="utf-8")


def check_loop_frames(recorded_in: Path, frames: int, echo: Callable[[str], None] = print) -> bool:
    """Whether this code draws the first ``frames`` loop frames that the folder ``recorded_in``
    records (``loop_frames.json``: those the bundled weights were trained on), saying so."""
    drawn = loop_frame_digests(frames)
    record = _read_json(recorded_in / LOOP_FRAMES_RECORD) or {}
    recorded = record.get("frames")
    if not isinstance(recorded, list) or len(recorded) < frames:
        echo(f"no record of {frames} loop frames in {recorded_in}: whether the run makes its bits is unknown")
        return False
    differing = [i for i, (mine, theirs) in enumerate(zip(drawn, recorded, strict=False)) if mine != theirs]
    if differing:
        echo(
            f"this code draws other loop frames than those {recorded_in} was trained on (frame "
            f"{differing[0]} of the first {frames} on): the run makes comparable weights, not those "
            "bits (docs/vlm.md, The bundled weights)"
        )
        return False
    echo(f"the first {frames} loop frames drawn are those {recorded_in} was trained on")
    return True


def check_scale(scale: float) -> None:
    if not (isinstance(scale, int | float) and 0 < scale <= 1):
        raise ConfigError(f"scale={scale!r}; accepted: a number in (0, 1] (1: the recorded recipe)")


def plan_lines(work: Path, scale: float = 1.0, threads: int | None = None) -> list[str]:
    """One line a step: what it makes, whether it is done, and its measured time."""
    check_scale(scale)
    lines = []
    beside = {n: at for at, numbers in sets_beside(threads, os.cpu_count() or 1).items() for n in numbers}
    for number, step in enumerate(STEPS, 1):
        state = "done" if step_done(step, work, scale, threads) else "to do"
        where = f" (beside step {beside[number]})" if number in beside else ""
        lines.append(f"  {number:2d}. {step.out:<16} {state:<6} ~{step.minutes} min{where}")
    total = sum(step.minutes for number, step in enumerate(STEPS, 1) if number not in beside)
    lines.append(f"  in all ~{total} min on this 2-core machine (docs/vlm.md, The bundled weights)")
    lines.append(
        f"  before its first set, a run draws {scaled(CHECKED_LOOP_FRAMES, scale)} loop frames and compares "
        "them with those the bundled weights were trained on (the same frames: the same bits)"
    )
    return lines


def sets_beside(threads: int | None, cores: int) -> dict[int, list[int]]:
    """Which scene sets (step numbers) are drawn beside which training step: each set after the
    first training step that leaves a core free (a run on fewer threads than ``cores``), on that
    core, since no set depends on a model. Their bits do not change (a set is the same on any
    number of processes), nor the run's (its sums are its own threads')."""
    for number, step in enumerate(STEPS, 1):
        if isinstance(step, TrainStep) and (threads or step.threads) < cores:
            later = [n for n, s in enumerate(STEPS, 1) if n > number and isinstance(s, SceneSetStep)]
            return {number: later} if later else {}
    return {}


def _draw_set(step: SceneSetStep, work: Path, scale: float, workers: int) -> None:
    """Render the step's set under a name of this process's, renamed when complete: a set cut off
    mid-write is never taken as done, and a drawer left running by a run cut off never writes into
    the file of the run after it."""
    from doremi_bt.vlm.dataset import generate_scenes

    partial = work / f"{Path(step.out).stem}.partial-{os.getpid()}.npz"
    generate_scenes(dataset_config(step, scale), workers=workers).save(partial)
    partial.replace(work / step.out)


def _draw_sets_aside(numbers: list[int], work: Path, scale: float, times: Any) -> None:
    """The process beside a training step: draw the sets of ``numbers`` in turn on one core,
    putting each one's (number, seconds) on ``times``."""
    for number in numbers:
        start = time.perf_counter()
        step = STEPS[number - 1]
        assert isinstance(step, SceneSetStep)
        _draw_set(step, work, scale, workers=1)
        times.put((number, time.perf_counter() - start))


def _train_beside_sets(
    config: TrainConfig, number: int, aside: list[int], work: Path, scale: float, echo: Callable[[str], None]
) -> None:
    """Run training step ``number`` while a process of its own draws the sets ``aside``; a set it
    did not finish (it failed, or the run was cut off) is drawn later in the chain's order."""
    import multiprocessing
    import queue

    from doremi_bt.vlm.train import train

    if not aside:
        train(config, echo=echo)
        return
    context = multiprocessing.get_context("spawn")
    times = context.Queue()
    drawer = context.Process(target=_draw_sets_aside, args=(aside, work, scale, times), daemon=True)
    names = ", ".join(STEPS[n - 1].out for n in aside)
    echo(f"step {number}: {names} drawn beside it, on the core its {config.threads} thread(s) leave free")
    drawer.start()
    try:
        train(config, echo=echo)
    except BaseException:
        drawer.terminate()  # its set cut off mid-write stays a partial file, drawn again later
        raise
    drawer.join()
    for _ in aside:
        try:
            drawn, seconds = times.get(timeout=1.0)
        except queue.Empty:
            stopped = f"exit code {drawer.exitcode}"
            echo(f"step {number}: drawing beside it stopped ({stopped}); what is left is drawn in turn")
            break
        echo(f"step {drawn}: {STEPS[drawn - 1].out} done in {seconds:.0f} s (beside step {number})")


def reproduce(
    work_dir: str = DEFAULT_WORK_DIR,
    workers: int = 2,
    threads: int | None = None,
    scale: float = 1.0,
    echo: Callable[[str], None] = print,
) -> Path:
    """Run the steps not yet done; returns the final model folder. ``threads`` None: each run on
    the thread count it was recorded with (the weights bit for bit)."""
    from doremi_bt.vlm.detector import BUNDLED_WEIGHTS

    check_scale(scale)
    for name, value in (("workers", workers), ("threads", 1 if threads is None else threads)):
        if not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name}={value!r}; accepted: an integer >= 1")
    work = Path(work_dir)
    try:
        work.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(
            f"work folder {work_dir!r} cannot be made ({error.strerror}); accepted: a folder path"
        ) from None
    for cut_off in work.glob("*.partial*.npz"):  # sets an earlier run did not finish
        cut_off.unlink()
    echo(f"the bundled weights' recipe in {work} (scale {scale:g}):")
    for line in plan_lines(work, scale, threads):
        echo(line)
    to_draw = [s for s in STEPS if isinstance(s, SceneSetStep) and not step_done(s, work, scale, threads)]
    if any(s.episode_frames for s in to_draw):
        check_loop_frames(BUNDLED_WEIGHTS, scaled(CHECKED_LOOP_FRAMES, scale), echo)
    beside = sets_beside(threads, os.cpu_count() or 1)
    final = work / FINAL_MODEL
    for number, step in enumerate(STEPS, 1):
        if step_done(step, work, scale, threads):
            continue  # a set drawn beside an earlier step is done by now
        start = time.perf_counter()
        echo(f"step {number}: {step.out}")
        if isinstance(step, SceneSetStep):
            _draw_set(step, work, scale, workers)
        else:
            aside = [n for n in beside.get(number, []) if not step_done(STEPS[n - 1], work, scale, threads)]
            _train_beside_sets(train_config(step, work, scale, threads), number, aside, work, scale, echo)
        echo(f"step {number}: {step.out} done in {time.perf_counter() - start:.0f} s")
        if step.out == FINAL_MODEL:  # written with the model, not re-read from the set each run
            record_loop_frames(work, final, scaled(CHECKED_LOOP_FRAMES, scale))
    echo(f"the recipe's model: {final} (bundle it: copy its files into doremi_bt/vlm/weights)")
    return final
