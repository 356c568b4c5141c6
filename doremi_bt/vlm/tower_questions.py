"""Tower questions: "on" asked against "above" on every tower of a scene set's images.

The recipe's sets ask a few questions per image, so on a tower of three the pair "top on bottom"
(false: a block lies between) is one hard negative among many: out/vlm/train.npz asks 1,565 of
its 3,522 such pairs, 0.6% of its questions, and the bundled weights answer it "yes" five times
in six (docs/vlm.md): they read "on" as "above". :func:`with_tower_questions` adds, from each
image's supports, every such pair as a "no" question beside the tower's true pairs as "yes"
ones, so each image holding a tower contrasts the two (towers of two have no such pair and get
nothing). Pairs the set's split keeps out
(held-out pairs in a train set) are never asked.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.facts import Fact
from doremi_bt.vlm.dataset import COLORS, HELDOUT_ON_PAIRS, SUPPORT_CLASSES, Question, SceneSet


def towers_of(supports: np.ndarray) -> list[list[int]]:
    """The towers of one image's support row, each its block slots from the bottom: a block
    resting on another extends that one's tower. Blocks on something else (table, fixture,
    "other") start one; held and absent blocks are in none."""
    below: dict[int, int] = {}
    for slot, support in enumerate(supports):
        name = SUPPORT_CLASSES[int(support)]
        if name in COLORS:
            below[slot] = COLORS.index(name)
    above = {under: top for top, under in below.items()}
    towers = []
    for slot, support in enumerate(supports):
        if SUPPORT_CLASSES[int(support)] in ("held", "absent") or slot in below:
            continue
        tower = [slot]
        while tower[-1] in above and above[tower[-1]] not in tower:
            tower.append(above[tower[-1]])
        if len(tower) >= 2:
            towers.append(tower)
    return towers


def tower_pairs(tower: list[int]) -> list[tuple[int, int, bool]]:
    """(upper slot, lower slot, directly on) for every pair of a tower's blocks, upper above."""
    return [(tower[j], tower[i], j == i + 1) for i in range(len(tower)) for j in range(i + 1, len(tower))]


def above_not_on(supports: np.ndarray, upper: int, lower: int) -> bool:
    """Whether slot ``upper`` stands on ``lower``'s tower with a block between (``supports`` one
    image's row): "upper on lower" is then false though the block is above."""
    pairs = [pair for tower in towers_of(supports) for pair in tower_pairs(tower)]
    return (upper, lower, False) in pairs


def with_tower_questions(scenes: SceneSet, seed: int, copies: int = 1) -> SceneSet:
    """``scenes`` with every tower pair of every image asked ``copies`` times, counting the set's
    own question (``copies`` > 1 weighs these questions that much more in training)."""
    if not isinstance(copies, int) or copies < 1:
        raise ConfigError(f"tower question copies={copies!r}; accepted: an integer >= 1")
    rng = np.random.default_rng([seed, 31])  # its own stream: the training's draws do not shift
    asked = {(q.scene, q.text.lower()) for q in scenes.questions}
    train_split = scenes.config.split == "train"
    added: list[Question] = []
    assert scenes.palettes is not None
    for scene in range(len(scenes.images)):
        if str(scenes.palettes[scene]) == "unseen":  # its words name the colours drawn, not the slots
            continue
        for tower in towers_of(scenes.supports[scene]):
            if len(tower) < 3:  # two blocks: no pair is above without being on
                continue
            for upper, lower, direct in tower_pairs(tower):
                top, bottom = COLORS[upper], COLORS[lower]
                if train_split and (top, bottom) in HELDOUT_ON_PAIRS:
                    continue
                text = Fact("on", (f"{top} block", f"{bottom} block")).sentence()
                if rng.random() < 0.5:  # the planner writes both "The ..." and "the ..."
                    text = text[0].upper() + text[1:]
                extra = copies - 1 if (scene, text.lower()) in asked else copies
                added += [Question(scene, text, direct, "on", not direct)] * extra
    return replace(scenes, questions=[*scenes.questions, *added])
