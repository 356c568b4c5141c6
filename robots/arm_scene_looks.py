"""How a scene-set image draws the arm world: the blocks' colours (the palette) and where the
detector camera stands (a small jitter). The labels never depend on either: they are relations
between the blocks, read from the simulator."""

from __future__ import annotations

import re

import numpy as np
from scipy.spatial.transform import Rotation

from doremi_bt.vlm.colours import NAMED_COLOURS, UNSEEN_COLOURS, colour_rgb, random_training_colours
from doremi_bt.vlm.dataset import CAMERA_JITTER_DEG, CAMERA_JITTER_M, COLORS
from robots.arm_config import CAMERA_EYE_M, CAMERA_TARGET_M
from robots.arm_world import ArmWorld

RANDOM_COLOUR_SHARE = 0.5  # of a "mixed" palette's images (or episodes)
UNSEEN_PER_SCENE = 3  # of the five slots, drawn in colours the training never shows ("unseen")
_SLOT_WORD = re.compile(r"\b(" + "|".join(COLORS) + r")\b", re.IGNORECASE)


class Look:
    """One image's palette: the colour each slot is drawn in, and the word that names it."""

    def __init__(self, palette: str, rgb: np.ndarray, words: dict[str, str]) -> None:
        self.palette = palette  # one of doremi_bt.vlm.dataset.IMAGE_PALETTES
        self.rgb = rgb  # (len(COLORS), 3)
        self.words = words  # slot -> the colour word the questions use

    def rename(self, text: str) -> str:
        """A question about the slots, in the words of the colours drawn (unchanged unless "unseen")."""
        return _SLOT_WORD.sub(lambda m: _same_case(m.group(0), self.words[m.group(0).lower()]), text)


def draw_look(palette: str, rng: np.random.Generator) -> Look:
    """Pick one image's look for a palette of ``doremi_bt.vlm.dataset.PALETTES``."""
    named = {slot: slot for slot in COLORS}
    if palette == "named" or (palette == "mixed" and rng.random() >= RANDOM_COLOUR_SHARE):
        return Look("named", np.stack([colour_rgb(c) for c in COLORS]), named)
    if palette == "mixed":
        return Look("random", random_training_colours(len(COLORS), rng), named)
    unseen = [str(c) for c in rng.permutation(UNSEEN_COLOURS)[:UNSEEN_PER_SCENE]]
    seen = [str(c) for c in rng.permutation(COLORS)[: len(COLORS) - UNSEEN_PER_SCENE]]
    words = [unseen[i] if i < len(unseen) else seen[i - len(unseen)] for i in range(len(COLORS))]
    words = [words[i] for i in rng.permutation(len(words))]
    assert all(w in NAMED_COLOURS for w in words)
    return Look("unseen", np.stack([colour_rgb(w) for w in words]), dict(zip(COLORS, words, strict=True)))


def apply_look(world: ArmWorld, look: Look) -> None:
    for slot, rgb in zip(COLORS, look.rgb, strict=True):
        name = f"{slot} block"
        if name in world.block_names():
            world.set_block_rgb(name, rgb)


def place_camera(world: ArmWorld, share: float, rng: np.random.Generator) -> bool:
    """With probability ``share``, move the camera by up to +-3 deg of yaw and pitch and +-2 cm
    each way; else put it where the world keeps it. Returns whether it was moved."""
    eye, target = np.array(CAMERA_EYE_M), np.array(CAMERA_TARGET_M)
    if not share or rng.random() >= share:
        world.set_camera(eye, target)
        return False
    yaw, pitch = np.radians(rng.uniform(-CAMERA_JITTER_DEG, CAMERA_JITTER_DEG, size=2))
    view = target - eye
    across = np.cross(view, (0.0, 0.0, 1.0))
    turn = Rotation.from_rotvec(yaw * np.array([0.0, 0.0, 1.0])) * Rotation.from_rotvec(
        pitch * across / np.linalg.norm(across)
    )
    moved = eye + rng.uniform(-CAMERA_JITTER_M, CAMERA_JITTER_M, size=3)
    world.set_camera(moved, moved + turn.apply(view))
    return True


def _same_case(original: str, word: str) -> str:
    return word[0].upper() + word[1:] if original[0].isupper() else word
