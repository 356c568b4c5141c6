"""What every training stage shares: the optimiser, the learning-rate schedule, a seeded head,
one optimiser step and the progress lines (torch imported on call)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np


def adamw(parameters: list[Any], lr: float) -> Any:
    """AdamW with the recipe's weight decay (0.01)."""
    import torch

    return torch.optim.AdamW(parameters, lr=lr, weight_decay=0.01)


def warmup_cosine(optimizer: Any, steps: int) -> Any:
    """Linear warm-up over the first 5% of ``steps``, then a cosine decay to zero."""
    import torch

    warmup = max(1, steps // 20)

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, steps - warmup))))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def seeded_head(in_features: int, out_features: int, seed: int) -> Any:
    """A linear head of small weights drawn from its own generator (``seed``), bias zero."""
    import torch

    head = torch.nn.Linear(in_features, out_features)
    with torch.no_grad():
        head.weight.copy_(
            torch.randn(head.weight.shape, generator=torch.Generator().manual_seed(seed)) * 0.02
        )
        head.bias.zero_()
    return head


def take_step(loss: Any, optimizer: Any, schedule: Any, parameters: list[Any]) -> None:
    """One optimiser step on ``loss``: gradients clipped to norm 1, then the schedule advances."""
    import torch

    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(parameters, 1.0)
    optimizer.step()
    schedule.step()


class StepLog:
    """A training loop's progress lines: the means of each step's (loss, accuracy) since the last
    line, every ``every`` steps, as "<label> step k/<total>: loss L, <accuracy> A<suffix>" (an
    accuracy of NaN, a step with nothing to score, is left out of its mean)."""

    def __init__(
        self,
        log: Callable[[str], None],
        label: str,
        total: int,
        every: int,
        accuracy: str = "accuracy",
        suffix: str = "",
    ) -> None:
        self.log, self.label, self.total, self.every = log, label, total, every
        self.accuracy, self.suffix = accuracy, suffix
        self.values: list[tuple[float, float]] = []

    def add(self, step: int, loss: float, accuracy: float) -> None:
        """Record step ``step`` (counted from 0); print a line after every ``every``-th."""
        self.values.append((loss, accuracy))
        if (step + 1) % self.every:
            return
        losses, accuracies = np.array(self.values).T
        self.values = []
        self.log(
            f"{self.label} step {step + 1}/{self.total}: loss {np.mean(losses):.4f}, "
            f"{self.accuracy} {np.nanmean(accuracies):.3f}{self.suffix}"
        )
