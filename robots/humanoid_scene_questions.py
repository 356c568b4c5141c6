"""Cameras and labelled questions for the humanoid world's scene sets (``robots.humanoid_scenes``).

One camera per kind of sentence (``robots.humanoid_views``): ``head`` for the obstacle course's
sentences, ``hands`` for "The robot is holding the X", ``place`` (aimed at Y) for "The X is on the
Y", ``chase`` for "The robot is standing".

A question's kind is ``"<task>:<what>"`` (``KINDS``), so a trainer can tell the task families and
the camera (``CAMERA_OF_KIND``) apart; ``<what>`` is ``humanoid_views.question_what`` of the
sentence, the classification the observation's ``image_for`` uses too. Every label is the
humanoid oracle's verdict on the scene.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from doremi_bt.facts import parse_fact
from doremi_bt.vlm.dataset import CAMERA_JITTER_DEG, CAMERA_JITTER_M, Question
from robots.humanoid_config import OBSTACLE_SIDE_SENTENCES
from robots.humanoid_oracle import evaluate
from robots.humanoid_predicates import FRONT_HALF_WIDTH_M, FRONT_RANGE_M
from robots.humanoid_views import CAMERA_OF_WHAT, CAMERAS, question_what, world_view  # noqa: F401
from robots.humanoid_world import OBSTACLE_HALF_M, TABLE_HALF_M, HumanoidWorld
from robots.pybullet_world import CameraView
from trees.humanoid_planner import NO_OBSTACLE, NOT_ON_SIDE, STANDING
from trees.humanoid_tasks import FOODS, MoveBox, PrepareFood

COURSE, MOVE_BOX, PREPARE_FOOD = "obstacle-avoidance", "move-box", "prepare-food"
KINDS: tuple[str, ...] = (
    f"{COURSE}:obstacle",  # "There is no obstacle in front"
    f"{COURSE}:obstacle_side",  # "The obstacle is not on the left / right"
    f"{MOVE_BOX}:holding",
    f"{MOVE_BOX}:on_table",
    f"{PREPARE_FOOD}:holding",
    f"{PREPARE_FOOD}:on_table",
    f"{COURSE}:standing",  # asked on every walk: the course's chase-camera layouts and episode frames
    f"{MOVE_BOX}:standing",
    f"{PREPARE_FOOD}:standing",
)
CAMERA_OF_KIND: dict[str, str] = {kind: CAMERA_OF_WHAT[kind.split(":")[1]] for kind in KINDS}
BOX_DESTINATION = "gray table"
FOOD_DESTINATION = "dining table"
DESTINATION = {MOVE_BOX: BOX_DESTINATION, PREPARE_FOOD: FOOD_DESTINATION}
# Every receptacle of the task's world (the tasks' own list): Inner Monologue's scene description
# states where each object is (``HumanoidWorld.describable_constraints``), not only the destination.
RECEPTACLES: dict[str, tuple[str, ...]] = {
    MOVE_BOX: MoveBox.receptacles,
    PREPARE_FOOD: PrepareFood.receptacles,
}


def sentences_of(task: str, objects: Sequence[str]) -> list[tuple[str, str]]:
    """(kind, sentence) the planner states for ``task`` about ``objects``, in its exact words."""
    if task == COURSE:
        return [(f"{COURSE}:obstacle", NO_OBSTACLE)] + [(f"{COURSE}:obstacle_side", s) for s in NOT_ON_SIDE]
    destination = DESTINATION[task]
    out: list[tuple[str, str]] = []
    for obj in objects:
        out.append((f"{task}:holding", f"The robot is holding the {obj}"))
        out.append((f"{task}:on_table", f"The {obj} is on the {destination}"))
    return out


def described_sentences(task: str, objects: Sequence[str]) -> list[tuple[str, str]]:
    """(kind, sentence) a scene description states for ``task`` beyond :func:`sentences_of`: each
    object on each other receptacle ("The box is on the sofa") and the obstacle's side, so that
    a detector trained on the sets can describe the scene to Inner Monologue."""
    if task == COURSE:  # the description states sides as they are, the planner as they must not be
        return [(f"{COURSE}:obstacle_side", s) for s in OBSTACLE_SIDE_SENTENCES]
    others = [place for place in RECEPTACLES[task] if place != DESTINATION[task]]
    return [(f"{task}:on_table", f"The {obj} is on the {place}") for obj in objects for place in others]


def set_sentences(task: str, objects: Sequence[str]) -> list[tuple[str, str]]:
    """Every (kind, sentence) a scene set asks about ``objects``: the planner's, then the
    description's."""
    return sentences_of(task, objects) + described_sentences(task, objects)


def kind_of(task: str, sentence: str) -> str | None:
    """The kind of a sentence an episode asked, or None when no scene set question has its form."""
    if sentence.rstrip(".") == STANDING:  # only the planner's own standing sentence is asked
        return f"{task}:standing"
    fact = parse_fact(sentence)
    what = question_what(fact)
    if fact is None or what is None or what == "standing":
        return None
    if task == COURSE and what in ("obstacle", "obstacle_side"):
        return f"{COURSE}:{what}"
    if task in (MOVE_BOX, PREPARE_FOOD) and not fact.negated and what in ("holding", "on_table"):
        return f"{task}:{what}"
    return None


def oracle_label(world: HumanoidWorld, sentence: str) -> bool:
    fact = parse_fact(sentence)
    if fact is None:
        raise ValueError(f"not a sentence the humanoid oracle reads: {sentence!r}")
    return evaluate(world, fact)


def camera_view(
    world: HumanoidWorld,
    camera: str,
    size_px: int,
    jitter: np.ndarray | None = None,
    place: str | None = None,
) -> CameraView:
    """The ``camera`` view of the robot now (the ``place`` camera aimed at ``place``);
    ``jitter`` (dx, dy, dz [m], dyaw, dpitch [deg]) moves it a little, as a camera that is not
    mounted exactly."""
    view = world_view(world, camera, size_px, place)
    if jitter is None:
        return view
    return _moved(view, jitter)


def draw_jitter(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate(
        [
            rng.uniform(-CAMERA_JITTER_M, CAMERA_JITTER_M, 3),
            rng.uniform(-CAMERA_JITTER_DEG, CAMERA_JITTER_DEG, 2),
        ]
    )


def _moved(view: CameraView, jitter: np.ndarray) -> CameraView:
    eye = np.asarray(view.eye_m) + jitter[:3]
    sight = np.asarray(view.target_m) - np.asarray(view.eye_m)
    yaw = math.atan2(sight[1], sight[0]) + math.radians(jitter[3])
    pitch = math.atan2(sight[2], math.hypot(sight[0], sight[1])) + math.radians(jitter[4])
    length = float(np.linalg.norm(sight))
    direction = np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), math.sin(pitch)])
    target = eye + length * direction
    return CameraView(tuple(eye), tuple(target), view.fov_deg, view.near_m, view.far_m, view.size_px)  # type: ignore[arg-type]


# ------------------------------------------------------------------------ hard negatives
def _heading_frame(world: HumanoidWorld, xy: np.ndarray) -> tuple[float, float]:
    """(ahead, left) of a point in the torso's heading frame [m]."""
    x, y, _ = world.torso_position()
    yaw = world.yaw_rad()
    d = xy - np.array([x, y])
    return float(d[0] * math.cos(yaw) + d[1] * math.sin(yaw)), float(
        -d[0] * math.sin(yaw) + d[1] * math.cos(yaw)
    )


def is_near_miss(world: HumanoidWorld, kind: str, sentence: str) -> bool:
    """Whether the scene is a near miss for the sentence: the answer hinges on a small distance
    (an obstacle just beside or beyond the corridor, the centre near the heading line, an object
    just released beside the robot or beside the table, another object in the hands)."""
    what = kind.split(":")[1]
    if what in ("obstacle", "obstacle_side"):
        for _, centre, _ in world.obstacles():
            ahead, left = _heading_frame(world, centre)
            reach = max(OBSTACLE_HALF_M[:2])
            lateral_gap = abs(left) - reach - FRONT_HALF_WIDTH_M
            if what == "obstacle" and -1.0 < ahead < FRONT_RANGE_M + 2.0 and -0.3 < lateral_gap < 0.8:
                return True
            if (
                what == "obstacle"
                and abs(left) < 1.3
                and FRONT_RANGE_M - 0.8 < ahead - OBSTACLE_HALF_M[0] < 2.5 + FRONT_RANGE_M
            ):
                return True
            if what == "obstacle_side" and 0 < ahead < FRONT_RANGE_M + 0.5 and abs(left) < 0.35:
                return True
        return False
    fact = parse_fact(sentence)
    if fact is None or what == "standing":
        return False
    obj = fact.args[0]
    held = world.held_object()
    position = world.position_of(obj)
    if what == "holding":
        torso = world.torso_position()
        return held not in (None, obj) or (held is None and math.dist(position[:2], torso[:2]) < 1.5)
    table = world.position_of(fact.args[1])
    if held == obj:  # carried over or next to the table
        return math.dist(position[:2], table[:2]) < 1.5
    return bool(np.max(np.abs(position[:2] - table[:2])) < TABLE_HALF_M + 0.6)


# ------------------------------------------------------------------------ picking
def label_questions(
    world: HumanoidWorld,
    index: int,
    candidates: Sequence[tuple[str, str]],
    rng: np.random.Generator,
    per_scene: int,
    asked: Sequence[tuple[str, str]] = (),
    hidden: frozenset[str] = frozenset(),
) -> list[Question]:
    """Balanced yes/no questions about one image: as many Yes as No where the scene allows (one
    question of the only answer it has otherwise). The ``asked`` (kind, sentence) of an episode
    come first on each side, then near misses before easy ones. A Yes about an object in
    ``hidden`` (out of view or occluded) is not asked: the image cannot show it."""
    seen: set[str] = set()
    pools: dict[bool, tuple[list[Question], list[Question]]] = {True: ([], []), False: ([], [])}
    for rank, (kind, text) in enumerate([*asked, *candidates]):
        if text in seen:
            continue
        seen.add(text)
        question = _question(world, index, kind, text)
        fact = parse_fact(text)
        if question.label and fact is not None and fact.args and fact.args[0] in hidden:
            continue
        pools[question.label][0 if rank < len(asked) else 1].append(question)
    yes_count = sum(len(pool) for pool in pools[True])
    no_count = sum(len(pool) for pool in pools[False])
    n_yes = min(yes_count, per_scene // 2, max(no_count, 1))
    n_no = min(no_count, per_scene // 2, max(n_yes, 1))
    picked: list[Question] = []
    for label, count in ((True, n_yes), (False, n_no)):
        first, rest = pools[label]
        order = [first[i] for i in rng.permutation(len(first))]
        picked += order[:count] + _pick(rest, count - len(order[:count]), rng)
    return picked


def hidden_objects(world: HumanoidWorld, body_ids: np.ndarray, min_pixels: int = 4) -> frozenset[str]:
    """The world's objects that a view whose pixels show ``body_ids`` shows fewer than
    ``min_pixels`` of."""
    counts = dict(zip(*np.unique(body_ids, return_counts=True), strict=True))
    bodies = {name: world._objects[name].body for name in world.object_names()}  # no public body ids
    return frozenset(name for name, body in bodies.items() if counts.get(body, 0) < min_pixels)


def _question(world: HumanoidWorld, index: int, kind: str, text: str) -> Question:
    return Question(index, text, oracle_label(world, text), kind, is_near_miss(world, kind, text))


def _pick(pool: list[Question], count: int, rng: np.random.Generator) -> list[Question]:
    """``count`` of the pool, near misses first but keeping one easy one where there is one."""
    if count <= 0 or not pool:
        return []
    hard = [pool[i] for i in rng.permutation(len(pool)) if pool[i].hard]
    easy = [q for q in (pool[i] for i in rng.permutation(len(pool))) if not q.hard]
    n_hard = min(len(hard), max(count - 1, 1))
    chosen = hard[:n_hard] + easy[: count - n_hard]
    return chosen + hard[n_hard : n_hard + count - len(chosen)]


def food_names() -> tuple[str, ...]:
    return tuple(FOODS)
