"""Colour words and the colours they name: the detector's colour lexicon, and the training palette.

A real VLM knows what "orange" looks like from its pretraining; the small model trained here
gets that prior as this lexicon. Its colour words' embeddings are computed from their colours
(``doremi_bt.vlm.colour_words``), and training draws block colours at random away from every
named colour, so "on" cannot be read from which colours are stacked and a colour the training
images never showed (``UNSEEN_COLOURS``) is still a colour the model can ground.
"""

from __future__ import annotations

import numpy as np

# Word -> linear RGB (0..1) that the arm world renders a block of that colour with.
NAMED_COLOURS: dict[str, tuple[float, float, float]] = {
    "brown": (0.55, 0.35, 0.17),
    "red": (0.85, 0.12, 0.10),
    "green": (0.15, 0.65, 0.20),
    "blue": (0.12, 0.30, 0.85),
    "yellow": (0.95, 0.85, 0.10),
    "orange": (0.95, 0.50, 0.05),
    "purple": (0.50, 0.20, 0.70),
    "pink": (0.95, 0.55, 0.75),
    "cyan": (0.10, 0.75, 0.80),
}
# The named colours training images show (the blocks' slots in a scene set, doremi_bt.vlm.dataset);
# the rest appear only in the held-out split's "unseen" palette.
SEEN_COLOURS: tuple[str, ...] = ("brown", "red", "green", "blue", "yellow")
UNSEEN_COLOURS: tuple[str, ...] = tuple(c for c in NAMED_COLOURS if c not in SEEN_COLOURS)
# A random training colour is at least this far (RGB distance) from every named colour and from
# the fixture, so no training image holds an unseen colour, or a held-out pair's two colours.
MIN_DISTANCE_FROM_NAMED = 0.2
FIXTURE_RGB = (0.75, 0.75, 0.78)


def colour_rgb(word: str) -> np.ndarray:
    return np.asarray(NAMED_COLOURS[word], dtype=np.float32)


def far_from_named(rgb: np.ndarray) -> bool:
    """Whether ``rgb`` is at least ``MIN_DISTANCE_FROM_NAMED`` from every named colour and the fixture."""
    anchors = np.array([*NAMED_COLOURS.values(), FIXTURE_RGB])
    return bool(np.linalg.norm(anchors - rgb, axis=1).min() >= MIN_DISTANCE_FROM_NAMED)


def random_training_colours(count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` distinct-looking random colours (count, 3), each far from every named colour."""
    chosen: list[np.ndarray] = []
    while len(chosen) < count:
        rgb = rng.uniform(0.02, 0.98, size=3).astype(np.float32)
        if far_from_named(rgb) and all(np.linalg.norm(rgb - c) >= 0.25 for c in chosen):
            chosen.append(rgb)
    return np.stack(chosen)
