"""The bundled arm weights' recipe as one command: ``doremi-bt detector reproduce``.

The weights in ``doremi_bt/vlm/weights`` were found step by step (docs/vlm.md, *The bundled
weights*): four scene sets, a 16-px model trained in three runs that each resume the one before,
then three more runs at 8-px patches. Every argument below is the one recorded in that run's
``training.json`` and in each scene set's stored config, so this is that chain, not the defaults
of ``detector train`` (which make its first model only).

A step whose output is already complete (a scene set on disk; a model folder whose
``training.json`` says ``done``) is skipped, so an interrupted run starts again at the step it was
in (a scene set is written under another name and renamed when complete). The loop frames come from
DoReMi episodes run by today's code, so a set drawn again is the same only while the episodes are;
the weights are comparable, not identical. ``scale`` shrinks every set and every stage's steps (a
smoke run of the whole chain in minutes; the tests use it).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.train_config import TrainConfig

DEFAULT_WORK_DIR = "out/vlm-recipe"
FINAL_MODEL = "vlm8-anneal"  # the folder that is copied to doremi_bt/vlm/weights to bundle it
TRAIN_SEED1 = ("train.npz", "train-seed1.npz")
THREE_SETS = ("train.npz", "train-seed1.npz", "loop-seed2.npz")


@dataclass(frozen=True)
class SceneSetStep:
    out: str  # file name under the work folder
    scenes: int
    episode_frames: int
    seed: int
    split: str = "train"


@dataclass(frozen=True)
class TrainStep:
    out: str  # folder name under the work folder
    train_sets: tuple[str, ...]
    language_steps: int
    joint_steps: int
    joint_lr: float
    language_lr: float = 1e-3
    resume_from: str | None = None
    patch_px: int | None = None
    minutes: int = 0  # measured on this 2-core machine (docs/vlm.md), for the plan it prints


STEPS: tuple[SceneSetStep | TrainStep, ...] = (
    SceneSetStep("train.npz", 26000, 18000, seed=0),
    SceneSetStep("heldout.npz", 600, 600, seed=0, split="heldout"),
    # Stage 1 (9,000 steps) too: the recorded run took its tower from an interrupted run of the
    # same stage on the same set and seed (out/vlm/tower), which this recomputes.
    TrainStep("blip2", ("train.npz",), 5000, 3000, 3e-4, minutes=80),
    SceneSetStep("train-seed1.npz", 26000, 18000, seed=1),
    TrainStep("blip2-data", TRAIN_SEED1, 3000, 2000, 3e-4, language_lr=3e-4, resume_from="blip2", minutes=13),
    SceneSetStep("loop-seed2.npz", 0, 12000, seed=2),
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
    TrainStep(FINAL_MODEL, THREE_SETS, 0, 4000, 1e-4, resume_from="vlm8-more", patch_px=8, minutes=32),
)
SET_MINUTES = {"train.npz": 8, "heldout.npz": 1, "train-seed1.npz": 9, "loop-seed2.npz": 4}


def scaled(count: int, scale: float) -> int:
    """A count shrunk by ``scale``, at least 1 where it was not 0."""
    return 0 if count == 0 else max(1, math.ceil(count * scale))


def step_done(step: SceneSetStep | TrainStep, work: Path) -> bool:
    target = work / step.out
    if isinstance(step, SceneSetStep):
        return target.is_file()
    record = target / "training.json"
    if not record.is_file():
        return False
    try:
        return bool(json.loads(record.read_text(encoding="utf-8")).get("stage") == "done")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False


def plan_lines(work: Path) -> list[str]:
    """One line a step: what it makes, whether it is done, and its measured time."""
    lines = []
    for number, step in enumerate(STEPS, 1):
        state = "done" if step_done(step, work) else "to do"
        minutes = SET_MINUTES.get(step.out, 0) if isinstance(step, SceneSetStep) else step.minutes
        lines.append(f"  {number:2d}. {step.out:<16} {state:<6} ~{minutes} min")
    total = sum(SET_MINUTES.get(s.out, 0) if isinstance(s, SceneSetStep) else s.minutes for s in STEPS)
    lines.append(f"  in all ~{total} min on this 2-core machine (docs/vlm.md, The bundled weights)")
    return lines


def train_config(step: TrainStep, work: Path, scale: float, threads: int) -> TrainConfig:
    config = TrainConfig(
        train_set=",".join(str(work / name) for name in step.train_sets),
        heldout_set=str(work / "heldout.npz"),
        out_dir=str(work / step.out),
        language_steps=step.language_steps,
        language_lr=step.language_lr,
        joint_steps=step.joint_steps,
        joint_lr=step.joint_lr,
        resume_from=str(work / step.resume_from) if step.resume_from else None,
        patch_px=step.patch_px,
        threads=threads,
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


def reproduce(
    work_dir: str = DEFAULT_WORK_DIR,
    workers: int = 2,
    threads: int = 2,
    scale: float = 1.0,
    echo: Callable[[str], None] = print,
) -> Path:
    """Run the steps not yet done; returns the final model folder."""
    from doremi_bt.vlm.dataset import DatasetConfig, generate_scenes
    from doremi_bt.vlm.train import train

    if not (isinstance(scale, int | float) and 0 < scale <= 1):
        raise ConfigError(f"scale={scale!r}; accepted: a number in (0, 1] (1: the recorded recipe)")
    for name, value in (("workers", workers), ("threads", threads)):
        if not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name}={value!r}; accepted: an integer >= 1")
    work = Path(work_dir)
    try:
        work.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(
            f"work folder {work_dir!r} cannot be made ({error.strerror}); accepted: a folder path"
        ) from None
    echo(f"the bundled weights' recipe in {work} (scale {scale:g}):")
    for line in plan_lines(work):
        echo(line)
    for number, step in enumerate(STEPS, 1):
        if step_done(step, work):
            continue
        start = time.perf_counter()
        echo(f"step {number}: {step.out}")
        if isinstance(step, SceneSetStep):
            palette = "mixed" if step.split == "train" else "named"
            config = DatasetConfig(
                scenes=scaled(step.scenes, scale),
                episode_frames=scaled(step.episode_frames, scale),
                seed=step.seed,
                split=step.split,
                palette=palette,
                camera_jitter=0.25 if step.split == "train" else 0.0,
            )
            # Written under another name and then renamed: a set cut off mid-write is not "done".
            partial = work / f"{Path(step.out).stem}.partial.npz"
            generate_scenes(config, workers=workers).save(partial)
            partial.replace(work / step.out)
        else:
            train(train_config(step, work, scale, threads), echo=echo)
        echo(f"step {number}: {step.out} done in {time.perf_counter() - start:.0f} s")
    final = work / FINAL_MODEL
    echo(f"the recipe's model: {final} (bundle it: copy its files into doremi_bt/vlm/weights)")
    return final
