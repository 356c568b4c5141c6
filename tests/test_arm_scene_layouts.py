"""The arm's random layouts stand the states the loop asks about: 4-block towers, and a held block
right over a column's top (a place's approach) with the column's pairs below it in view."""

from __future__ import annotations

import numpy as np

from doremi_bt.vlm.dataset import COLORS, SUPPORT_CLASSES, DatasetConfig
from robots.arm_scenes import RandomScenes


def _tower_depth(supports: np.ndarray) -> int:
    """How many "on another block" links the longest chain of the image's supports has."""
    best = 0
    for start in range(len(COLORS)):
        links, slot, seen = 0, start, set()
        while SUPPORT_CLASSES[supports[slot]] in COLORS and slot not in seen:
            seen.add(slot)
            slot = COLORS.index(SUPPORT_CLASSES[supports[slot]])
            links += 1
        best = max(best, links)
    return best


def test_random_layouts_hold_four_block_towers_and_places_over_a_towers_top() -> None:
    scenes = RandomScenes(DatasetConfig(scenes=80, image_size_px=32, seed=5, split="heldout"))
    depths, over_a_tower = [], 0
    try:
        for index in range(80):
            frame = scenes.render(index, "heldout", scenes.rng, 8)
            depths.append(_tower_depth(frame.supports))
            world = scenes.world
            held = world.held_object()
            if held is None:
                continue
            under_cup = [
                n
                for n in world.block_names()
                if n != held
                and np.linalg.norm(world.object_position(n)[:2] - world.object_position(held)[:2]) < 0.015
                and world.object_position(n)[2] < world.object_position(held)[2]
            ]
            stacked = [
                n for n in under_cup if SUPPORT_CLASSES[frame.supports[COLORS.index(n.split()[0])]] in COLORS
            ]
            over_a_tower += bool(stacked)
    finally:
        scenes.close()
    assert max(depths) == 3  # a 4-block tower stands in some layout (the stack task's tallest)
    assert np.mean(np.array(depths) >= 2) > 0.1  # 3-block towers are common, not a rarity
    assert over_a_tower >= 3  # held blocks over a column whose pair below is "on"
