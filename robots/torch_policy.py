"""The torch side of the humanoid's locomotion: the roboschool network and the policy wrapper
around any torch module. Imported only when a policy is built (``robots.policy_loading.load_policy``),
so torch, the ``humanoid`` extra, is needed by the humanoid alone."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from doremi_bt.errors import ConfigError
from robots.locomotion import (
    ACTION_DIM,
    OBSERVATION_DIM,
    HumanoidState,
    ObservationBuilder,
    PolicyError,
    WalkCommand,
    read_policy_weights,
    roboschool_observation,
)

__all__ = ["RoboschoolPolicy", "RunningMLP", "TorchPolicy", "load_torchscript"]


class RunningMLP(torch.nn.Module):
    """The roboschool policy network: 44 → 256 → 128 → 17, ReLU between layers."""

    def __init__(self) -> None:
        super().__init__()
        self.dense1 = torch.nn.Linear(OBSERVATION_DIM, 256)
        self.dense2 = torch.nn.Linear(256, 128)
        self.final = torch.nn.Linear(128, ACTION_DIM)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        hidden = torch.relu(self.dense1(observation))
        hidden = torch.relu(self.dense2(hidden))
        out: torch.Tensor = self.final(hidden)
        return out

    @classmethod
    def from_installed_file(cls, path: Path | None = None) -> RunningMLP:
        weights = read_policy_weights(path)
        module = cls()
        with torch.no_grad():
            for layer, stem in (
                (module.dense1, "dense1"),
                (module.dense2, "dense2"),
                (module.final, "final"),
            ):
                # The script multiplies x @ W; torch's Linear stores W transposed.
                layer.weight.copy_(torch.from_numpy(weights[f"weights_{stem}_w"].T.copy()))
                layer.bias.copy_(torch.from_numpy(weights[f"weights_{stem}_b"]))
        return module.eval()


class TorchPolicy:
    """A torch module (or TorchScript program) behind an observation builder.

    ``TorchPolicy(module)`` feeds it the roboschool layout; pass ``observation=`` for another
    layout, e.g. a velocity-command policy's ``[commanded speed, yaw rate, ...]``.
    """

    def __init__(
        self,
        module: torch.nn.Module,
        observation: ObservationBuilder = roboschool_observation,
        threads: int | None = 1,
    ) -> None:
        if threads is not None and not (isinstance(threads, int) and threads >= 1):
            raise ConfigError(f"policy threads must be an integer >= 1 or None (torch's), got {threads!r}")
        self.module = module.eval()
        self.observation = observation
        self.threads = threads

    def act(self, state: HumanoidState, command: WalkCommand) -> np.ndarray:
        observation = torch.from_numpy(np.asarray(self.observation(state, command), dtype=np.float32))
        # A batch of one through a small MLP: extra intra-op threads only contend (measured 4 ms
        # per call with 2 threads on a busy 2-core machine, 45 µs with one). Restored afterwards.
        previous = torch.get_num_threads()
        if self.threads is not None and previous != self.threads:
            torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                action = self.module(observation.unsqueeze(0))[0].numpy()
        finally:
            if torch.get_num_threads() != previous:
                torch.set_num_threads(previous)
        if action.shape != (ACTION_DIM,) or not np.all(np.isfinite(action)):
            raise PolicyError(
                f"policy {type(self.module).__name__} returned actions of shape {action.shape} "
                f"(finite: {bool(np.all(np.isfinite(action)))}); expected {ACTION_DIM} finite values"
            )
        clipped: np.ndarray = np.clip(action, -1.0, 1.0)
        return clipped

    def __repr__(self) -> str:
        return f"TorchPolicy({type(self.module).__name__}, observation={self.observation.__name__})"


class RoboschoolPolicy(TorchPolicy):
    """The trained roboschool running policy, read from the installed pybullet wheel."""

    def __init__(self, path: Path | None = None) -> None:
        super().__init__(RunningMLP.from_installed_file(path), roboschool_observation)

    def __repr__(self) -> str:
        return "RoboschoolPolicy()"


def load_torchscript(path: Path, **kwargs: Any) -> TorchPolicy:
    """A TorchScript program behind :class:`TorchPolicy` (the roboschool observation layout)."""
    program = torch.jit.load(str(path), map_location="cpu")  # type: ignore[no-untyped-call]
    return TorchPolicy(program, **kwargs)
