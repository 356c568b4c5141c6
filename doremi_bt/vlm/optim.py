"""The optimiser and learning-rate schedule every training stage uses (torch imported on call)."""

from __future__ import annotations

import math
from typing import Any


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
