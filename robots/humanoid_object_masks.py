"""Object-level targets of the humanoid scene sets: which object each pixel shows, and where each
object is.

The arm's sets teach the vision tower per-patch block targets (``doremi_bt.vlm.vision_stage``);
the humanoid's first taught only whole-image sentence answers, one output per sentence
("The cheese is on the cabinet"), so each food-on-place pair was learnt apart from the others
from a few hundred images, and "on" read 73% held out. These targets are shared by every
sentence: per patch, the food (or box) it shows, and for that object whether it is held, on the
floor or on which place.
"""

from __future__ import annotations

import numpy as np

from robots.humanoid_scene_questions import oracle_label
from robots.humanoid_world import HumanoidWorld
from trees.humanoid_tasks import FOODS, MoveBox, PrepareFood

# A mask pixel is the object's index here, or -1 (the robot, a place, the floor, the sky, a wall).
MASK_OBJECTS: tuple[str, ...] = ("box", *FOODS)
# Where an object is: held, on the floor, or on one of the tasks' receptacles; a role index per
# object, -1 where the object is not in the world.
PLACE_ROLES: tuple[str, ...] = (*MoveBox.receptacles, *PrepareFood.receptacles)
ROLES: tuple[str, ...] = ("held", "floor", *PLACE_ROLES)


def object_mask(world: HumanoidWorld, body_ids: np.ndarray) -> np.ndarray:
    """(H, W) int8: per pixel of a view whose body ids are ``body_ids``, the :data:`MASK_OBJECTS`
    index of the object it shows, else -1."""
    mask = np.full(body_ids.shape, -1, dtype=np.int8)
    for name in world.object_names():
        if name in MASK_OBJECTS:
            mask[body_ids == world._objects[name].body] = MASK_OBJECTS.index(name)  # no public ids
    return mask


def object_roles(world: HumanoidWorld, mask: np.ndarray) -> np.ndarray:
    """(len(MASK_OBJECTS),) int8: the :data:`ROLES` index of each object that ``mask`` shows, -1
    for the others (only a shown object's patches are taught its role)."""
    roles = np.full(len(MASK_OBJECTS), -1, dtype=np.int8)
    held = world.held_object()
    places = [place for place in world.place_names() if place in PLACE_ROLES]
    shown = {MASK_OBJECTS[int(index)] for index in np.unique(mask) if index >= 0}
    for name in world.object_names():
        if name not in shown:
            continue
        if name == held:
            role = "held"
        else:
            on = [place for place in places if oracle_label(world, f"The {name} is on the {place}")]
            role = on[0] if on else "floor"
        roles[MASK_OBJECTS.index(name)] = ROLES.index(role)
    return roles
