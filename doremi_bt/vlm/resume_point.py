"""A training run's resume point: a run cut off mid-stage goes on where it was, bit for bit.

At every checkpoint (every ``checkpoint_every`` steps of each stage) ``train`` writes
``resume.pt`` into its output folder: the stage, the steps it has done, the model's weights with
the colour networks, and that stage's optimiser, learning-rate schedule, random stream and heads.
A later run with the same arguments into the same folder loads it, skips what was done and goes
on; the steps left see the same weights, moments and draws as in a run never stopped, so the
weights at the end are the same bits (on the same thread count, which is an argument like the
others). A point made with other arguments is not used (the run starts afresh and says so); the
file is removed once the run is done. ``torch.load`` reads it with ``weights_only`` (tensors and
plain values, no code).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.vlm.train_config import RUN_ONLY_SETTINGS, TrainConfig

RESUME_FILE = "resume.pt"
STAGES = ("vision", "language", "joint")
AFRESH = "not used, the run starts afresh"
POINT_KEYS = ("config", "stage", "done", "model", "parts")  # what save writes


@dataclass
class StageStart:
    """Where a stage starts: the steps already done and, when resumed inside it, its saved parts."""

    done: int = 0
    parts: dict[str, Any] = field(default_factory=dict)

    def restore(self, rng: np.random.Generator, **parts: Any) -> None:
        """Load the saved states into ``parts`` (an optimiser, schedule or head by name) and
        the random stream into ``rng``; nothing when the stage starts from its first step."""
        if not self.parts:
            return
        rng.bit_generator.state = self.parts["rng"]
        for name, part in parts.items():
            if part is not None:
                part.load_state_dict(self.parts[name])


class ResumePoint:
    """The resume point of the run writing ``out`` with ``config`` (see the module doc)."""

    def __init__(self, out: Path, config: TrainConfig) -> None:
        self.path = out / RESUME_FILE
        self.config = {k: v for k, v in asdict(config).items() if k not in RUN_ONLY_SETTINGS}
        self.saved: dict[str, Any] | None = None

    def load(self, log: Any) -> bool:
        """Read a point this run can go on from; True when there is one."""
        import torch

        if not self.path.is_file():
            return False
        try:
            saved = torch.load(self.path, weights_only=True)
        except Exception as error:  # a file cut off mid-write, or not ours: start afresh
            log(f"resume point {self.path} unreadable ({type(error).__name__}): {AFRESH}")
            return False
        if (
            not isinstance(saved, dict)
            or any(k not in saved for k in POINT_KEYS)
            or not isinstance(saved["config"], dict)
        ):
            log(f"resume point {self.path} is not one this code writes: {AFRESH}")
            return False
        differing = sorted(k for k in self.config if saved["config"].get(k, object()) != self.config[k])
        if differing:
            log(f"resume point {self.path} was made with other {', '.join(differing)}: {AFRESH}")
            return False
        self.saved = saved
        log(f"resuming from {self.path}: {saved['stage']} step {saved['done']}")
        return True

    def model_state(self) -> dict[str, Any] | None:
        return None if self.saved is None else self.saved["model"]

    def start(self, stage: str, steps: int) -> StageStart:
        """Where ``stage`` (of ``steps`` steps) starts: done, for a stage before the saved one."""
        if self.saved is None:
            return StageStart()
        saved_at = STAGES.index(self.saved["stage"])
        if STAGES.index(stage) < saved_at:
            return StageStart(done=steps)
        if STAGES.index(stage) > saved_at:
            return StageStart()
        return StageStart(done=self.saved["done"], parts=self.saved["parts"])

    def save(self, stage: str, done: int, model: Any, rng: np.random.Generator, **parts: Any) -> None:
        """Write the point after ``done`` steps of ``stage``; ``parts`` are objects with a
        ``state_dict`` (the stage's optimiser, schedule and heads; None for a missing head)."""
        import torch

        states = {name: part.state_dict() for name, part in parts.items() if part is not None}
        point = {
            "config": self.config,
            "stage": stage,
            "done": done,
            "model": model.state_dict(),
            "parts": {"rng": rng.bit_generator.state, **states},
        }
        partial = self.path.with_suffix(".partial")
        torch.save(point, partial)
        partial.replace(self.path)  # a point cut off mid-write is never the one read

    def finish(self) -> None:
        self.path.unlink(missing_ok=True)
