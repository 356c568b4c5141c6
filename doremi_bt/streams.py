"""One independent random stream per consumer of an episode, spawned from its seed.

What the detector draws never moves the world's drops, and what the planner samples never moves
the detector's noise: strategies and detectors meet the same disturbances as long as the robot
does the same thing. New consumers are appended at the end, so existing streams keep their draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CONSUMERS = ("world", "detector", "planner")


@dataclass(frozen=True)
class EpisodeStreams:
    """``world``: layout and disturbances; ``detector``: its noise (a confused oracle, a sampling
    VLM); ``planner``: the sampling of a language model. (The oracle is exact and draws nothing.)"""

    world: np.random.Generator
    detector: np.random.Generator
    planner: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> EpisodeStreams:
        children = np.random.SeedSequence(seed).spawn(len(CONSUMERS))
        return cls(*(np.random.default_rng(child) for child in children))
