"""Rendered arm-world scenes labelled from the simulator's ground truth.

Each scene places 2 to 5 blocks (towers, blocks beside or hovering over others, toppled blocks, a
block held by the suction cup) and renders the detector camera. Labels come from the oracle
(``robots.oracle.evaluate``), never from the generator's intent, so they mean what the detector
is judged on in the loop. Every scene carries:

- per-colour *support* classes (what the block rests on, or held/absent) for the vision tower's
  direct head (stage 1 of the training recipe);
- balanced yes/no constraint questions in the planner's words, with hard negatives (reversed
  stacks, hovering, beside, the wrong block held) preferred over easy ones.

Splits differ in their layouts (disjoint seeds) and in colour pairs: ``HELDOUT_ON_PAIRS`` are
never stacked or asked about in the train split.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError

# Imported lazily by callers that need the simulator: keeps `doremi_bt` free of `robots` imports
# at module import time.
COLORS: tuple[str, ...] = ("brown", "red", "green", "blue", "yellow")
SPLITS: tuple[str, ...] = ("train", "heldout")
# (top, bottom) colour pairs kept out of training; the arm tasks' default pairs are not among them.
HELDOUT_ON_PAIRS: frozenset[tuple[str, str]] = frozenset(
    {("yellow", "blue"), ("blue", "green"), ("brown", "yellow")}
)
# Support classes of a block, for the stage-1 head: what it rests on, or that it is held/absent.
SUPPORT_CLASSES: tuple[str, ...] = ("absent", "held", "table", "fixture", "other", *COLORS)
QUESTION_KINDS: tuple[str, ...] = ("holding", "on", "in_fixture", "on_table")
OFF_CAMERA_M = (3.0, 0.0, 0.5)  # [m] behind the camera: where absent blocks wait
SPLIT_SEED_OFFSET = {"train": 0, "heldout": 1_000_003}


@dataclass(frozen=True)
class DatasetConfig:
    """What to render: how many scenes, at which size, from which seed and split."""

    scenes: int = 2000
    image_size_px: int = 64
    seed: int = 0
    split: str = "train"
    questions_per_scene: int = 8  # half yes, half no where the scene allows

    def __post_init__(self) -> None:
        if not isinstance(self.scenes, int) or self.scenes < 1:
            raise ConfigError(f"scenes={self.scenes!r}; accepted: an integer >= 1")
        if not isinstance(self.image_size_px, int) or not 16 <= self.image_size_px <= 512:
            raise ConfigError(f"image_size_px={self.image_size_px!r}; accepted: integers 16..512")
        if self.split not in SPLITS:
            raise ConfigError(f"split={self.split!r}; accepted: {list(SPLITS)}")
        if not isinstance(self.questions_per_scene, int) or not 2 <= self.questions_per_scene <= 32:
            raise ConfigError(f"questions_per_scene={self.questions_per_scene!r}; accepted: 2..32")


@dataclass(frozen=True)
class Question:
    """One constraint sentence about a scene and whether it holds there."""

    scene: int
    text: str
    label: bool
    kind: str  # one of QUESTION_KINDS
    hard: bool  # a near miss: reversed stack, hovering, beside, another block held


@dataclass
class SceneSet:
    """Images (N, H, W, 3) uint8, object masks (N, H, W) int8, support classes (N, len(COLORS)) and
    the questions on them. A mask pixel is the index of the block's colour in ``COLORS``,
    ``len(COLORS)`` for the fixture, or -1."""

    images: np.ndarray
    masks: np.ndarray
    supports: np.ndarray
    questions: list[Question]
    config: DatasetConfig

    def save(self, path: str | Path) -> Path:
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            out,
            images=self.images,
            masks=self.masks,
            supports=self.supports,
            q_scene=np.array([q.scene for q in self.questions], dtype=np.int32),
            q_text=np.array([q.text for q in self.questions]),
            q_label=np.array([q.label for q in self.questions], dtype=bool),
            q_kind=np.array([q.kind for q in self.questions]),
            q_hard=np.array([q.hard for q in self.questions], dtype=bool),
            config=np.array(json.dumps(asdict(self.config))),
        )
        return out

    @classmethod
    def load(cls, path: str | Path) -> SceneSet:
        source = Path(path)
        if not source.is_file():
            raise ConfigError(
                f"scene set {str(source)!r} not found; write one with 'doremi-bt detector dataset --out PATH'"
            )
        try:
            data = np.load(source, allow_pickle=False)
            config = DatasetConfig(**json.loads(str(data["config"])))
            questions = [
                Question(int(s), str(t), bool(label), str(k), bool(h))
                for s, t, label, k, h in zip(
                    data["q_scene"],
                    data["q_text"],
                    data["q_label"],
                    data["q_kind"],
                    data["q_hard"],
                    strict=True,
                )
            ]
            return cls(data["images"], data["masks"], data["supports"], questions, config)
        except (KeyError, ValueError, TypeError, OSError) as error:
            raise ConfigError(
                f"{str(source)!r} is not a scene set written by 'doremi-bt detector dataset': {error}"
            ) from None


def _sentence(kind: str, a: str, b: str | None, capital: bool) -> str:
    if kind == "holding":
        text = f"the robot is holding {a} block"
    elif kind == "on":
        text = f"the {a} block is on the {b} block"
    elif kind == "in_fixture":
        text = f"the {a} block is in the fixture"
    else:
        text = f"the {a} block is on the table"
    return text[0].upper() + text[1:] if capital else text


class SceneGenerator:
    """Builds random scenes in one arm world holding all five blocks (absent ones off camera)."""

    def __init__(self, config: DatasetConfig) -> None:
        from robots.arm_world import ArmWorld, ArmWorldConfig

        self.config = config
        self.rng = np.random.default_rng([config.seed, SPLIT_SEED_OFFSET[config.split]])
        self.world = ArmWorld(ArmWorldConfig(block_colors=COLORS, camera_size_px=config.image_size_px))
        self.world.reset(np.random.default_rng([config.seed, SPLIT_SEED_OFFSET[config.split], 1]))

    def close(self) -> None:
        self.world.close()

    # ---------------------------------------------------------------- scene layout
    def _place_scene(self) -> tuple[list[str], dict[str, Any]]:
        from robots.arm_world import BLOCK_HALF_M, FIXTURE_NAME, LAYOUT_X_M, LAYOUT_Y_M

        rng, world = self.rng, self.world
        world.set_suction(False)
        count = int(rng.choice([2, 3, 3, 4, 4, 5]))
        present = [str(c) for c in rng.permutation(COLORS)[:count]]
        for color in COLORS:
            if color not in present:
                world.set_object_pose(f"{color} block", np.array(OFF_CAMERA_M), np.array([0, 0, 0, 1.0]))
        # Towers: split the present blocks into columns; a column's order is bottom first.
        order = list(present)
        columns: list[list[str]] = []
        while order:
            height = int(min(len(order), rng.choice([1, 1, 2, 2, 3])))
            column = order[:height]
            # the train split never stacks a held-out pair (and the held-out split favours them)
            if self.config.split == "train":
                for i in range(1, len(column)):
                    if (column[i], column[i - 1]) in HELDOUT_ON_PAIRS:
                        column = column[:i]
                        break
            columns.append(column)
            order = order[len(column) :]
        spots = self._spots(len(columns) + 1, rng)
        fixture_xy = spots.pop()
        world.set_object_pose(FIXTURE_NAME, np.array([*fixture_xy, 0.005]), np.array([0, 0, 0, 1.0]))
        scene: dict[str, Any] = {"fixture": fixture_xy}
        top_z: dict[str, float] = {}
        for column, xy in zip(columns, spots, strict=True):
            base_z = 0.0
            if rng.random() < 0.2:  # the column stands on the fixture
                xy = fixture_xy + rng.uniform(-0.03, 0.03, size=2)
                base_z = 0.01
                fixture_xy = np.array([9.0, 9.0])  # one column at most
            z = base_z
            for level, color in enumerate(column):
                jitter = rng.uniform(-0.012, 0.012, size=2) if level else np.zeros(2)
                gap = 0.0
                kind = "rest"
                if level and rng.random() < 0.25:  # hard negative: hovering over the block below
                    gap = float(rng.uniform(0.012, 0.06))
                    kind = "hover"
                pos = np.array([*(xy + jitter), z + gap + BLOCK_HALF_M])
                yaw = float(rng.uniform(-np.pi / 4, np.pi / 4))
                world.set_object_pose(f"{color} block", pos, _yaw_quaternion(yaw))
                z = z + gap + 2 * BLOCK_HALF_M
                top_z[color] = z
                scene[color] = kind
        # Hard negatives: a single block moved beside another, or toppled onto the table.
        singles = [c[0] for c in columns if len(c) == 1]
        if singles and rng.random() < 0.5:
            mover = singles[int(rng.integers(len(singles)))]
            others = [c for c in present if c != mover]
            target = others[int(rng.integers(len(others)))]
            target_pos = world.object_position(f"{target} block")
            angle = rng.uniform(0, 2 * np.pi)
            distance = rng.uniform(0.045, 0.08)
            xy = target_pos[:2] + distance * np.array([np.cos(angle), np.sin(angle)])
            xy = np.clip(xy, [LAYOUT_X_M[0], LAYOUT_Y_M[0]], [LAYOUT_X_M[1], LAYOUT_Y_M[1]])
            world.set_object_pose(
                f"{mover} block", np.array([*xy, BLOCK_HALF_M]), _yaw_quaternion(rng.uniform(-0.7, 0.7))
            )
            scene[mover] = "beside"
        if singles and rng.random() < 0.15:
            mover = singles[int(rng.integers(len(singles)))]
            quat = _random_quaternion(rng)
            pos = world.object_position(f"{mover} block")
            world.set_object_pose(f"{mover} block", pos, quat)
            lift = BLOCK_HALF_M * float(np.abs(world.object_pose(f"{mover} block").rotation[2]).sum())
            world.set_object_pose(f"{mover} block", np.array([pos[0], pos[1], lift]), quat)
            scene[mover] = "toppled"
        self._pose_arm(present, top_z, rng)
        return present, scene

    def _spots(self, count: int, rng: np.random.Generator) -> list[np.ndarray]:
        from robots.arm_world import LAYOUT_X_M, LAYOUT_Y_M

        spots: list[np.ndarray] = []
        for _ in range(2000):
            xy = np.array([rng.uniform(*LAYOUT_X_M), rng.uniform(*LAYOUT_Y_M)])
            need = 0.1 if len(spots) == count - 1 else 0.07  # the last spot is the fixture
            if all(np.linalg.norm(xy - s) >= need for s in spots):
                spots.append(xy)
                if len(spots) == count:
                    return spots
        raise ConfigError(f"could not lay out {count} spots without overlap")

    def _pose_arm(self, present: list[str], top_z: dict[str, float], rng: np.random.Generator) -> None:
        """Hold a block (sometimes right above another: hovering) or park the tool clear of all."""
        from robots.arm_world import BLOCK_HALF_M, HOME_Q, LAYOUT_X_M, LAYOUT_Y_M, TOOL_DOWN_ROTATION
        from robots.ik import Pose

        world = self.world
        holding = rng.random() < 0.45
        # a held block is the top of its column (as after a pick)
        tops = [
            c
            for c in present
            if not any(top_z.get(o, -1) > top_z.get(c, -1) and _same_column(world, c, o) for o in present)
        ]
        held = str(tops[int(rng.integers(len(tops)))]) if holding and tops else None
        others = [c for c in present if c != held]
        branch = rng.random()
        if held is not None and branch < 0.35:  # just picked: lifted a little off where it rested
            xy = world.object_position(f"{held} block")[:2] + rng.uniform(-0.004, 0.004, size=2)
            lift = float(rng.choice([rng.uniform(0.003, 0.015), rng.uniform(0.015, 0.08)]))
            tip_z = world.bottom_z(f"{held} block") + lift + 2 * BLOCK_HALF_M
        elif held is None and present and branch < 0.35:  # about to pick: the cup just above a block
            target_block = present[int(rng.integers(len(present)))]
            xy = world.object_position(f"{target_block} block")[:2] + rng.uniform(-0.005, 0.005, size=2)
            # as during a pick's descent, or right after a place released the block (cup just above it)
            gap = float(rng.choice([rng.uniform(0.002, 0.01), rng.uniform(0.01, 0.08)]))
            tip_z = world.top_z(f"{target_block} block") + gap
        elif held is not None and others and branch < 0.65:
            below = others[int(rng.integers(len(others)))]
            xy = world.object_position(f"{below} block")[:2] + rng.uniform(-0.01, 0.01, size=2)
            clearance = float(rng.choice([rng.uniform(0.006, 0.015), rng.uniform(0.015, 0.12)]))
            tip_z = world.top_z(f"{below} block") + clearance + 2 * BLOCK_HALF_M
        else:
            xy = np.array([rng.uniform(*LAYOUT_X_M), rng.uniform(*LAYOUT_Y_M)])
            highest = max([world.top_z(f"{c} block") for c in others] + [0.0])
            tip_z = highest + 2 * BLOCK_HALF_M * (held is not None) + float(rng.uniform(0.04, 0.25))
        target = Pose(np.array([xy[0], xy[1], tip_z]), TOOL_DOWN_ROTATION)
        result = world.ik.solve(target, HOME_Q)
        world.set_arm_joint_positions(result.q)
        if held is not None:
            tip = world.tool_pose().position
            yaw = float(rng.uniform(-0.3, 0.3))
            world.set_object_pose(
                f"{held} block", np.array([tip[0], tip[1], tip[2] - BLOCK_HALF_M]), _yaw_quaternion(yaw)
            )
            world.attach_to_suction(f"{held} block")

    # ---------------------------------------------------------------- labels
    def _supports(self, present: list[str]) -> np.ndarray:
        from doremi_bt.facts import Fact
        from robots.oracle import evaluate

        world = self.world
        row = np.zeros(len(COLORS), dtype=np.int64)
        for i, color in enumerate(COLORS):
            name = f"{color} block"
            if color not in present:
                label = "absent"
            elif world.held_object() == name:
                label = "held"
            elif evaluate(world, Fact("on", (name, "table"))):
                label = "table"
            elif evaluate(world, Fact("in", (name, "fixture"))):
                label = "fixture"
            else:
                label = "other"
                for below in present:
                    if below != color and evaluate(world, Fact("on", (name, f"{below} block"))):
                        label = below
            row[i] = SUPPORT_CLASSES.index(label)
        return row

    def _questions(self, index: int, present: list[str], scene: dict[str, Any]) -> list[Question]:
        from doremi_bt.facts import parse_fact
        from robots.oracle import evaluate

        rng, world = self.rng, self.world
        held = world.held_object()
        candidates: list[tuple[str, str, str | None, bool]] = []  # kind, a, b, hard
        for a in present:
            candidates.append(("holding", a, None, held is not None or scene.get(a) == "hover"))
            candidates.append(("in_fixture", a, None, False))
            candidates.append(("on_table", a, None, scene.get(a) in ("hover", "toppled")))
            for b in present:
                if a == b or not self._pair_in_split(a, b):
                    continue
                near = np.linalg.norm(
                    world.object_position(f"{a} block")[:2] - world.object_position(f"{b} block")[:2]
                )
                candidates.append(("on", a, b, bool(near < 0.09)))
        yes: list[Question] = []
        no: list[Question] = []
        for kind, a, b_name, hard in candidates:
            text = _sentence(kind, a, b_name, capital=bool(rng.random() < 0.5))
            fact = parse_fact(text)
            assert fact is not None, text
            label = evaluate(world, fact)
            (yes if label else no).append(Question(index, text, label, kind, hard and not label))
        half = self.config.questions_per_scene // 2
        picked_yes = _pick(yes, half, rng, prefer_hard=False)
        no_count = max(len(picked_yes), 1)  # balanced per scene
        picked_no = _pick(no, no_count, rng, prefer_hard=True)
        return picked_yes + picked_no

    def _pair_in_split(self, top: str, bottom: str) -> bool:
        if self.config.split == "train":
            return (top, bottom) not in HELDOUT_ON_PAIRS
        return True

    def generate(self) -> SceneSet:
        size = self.config.image_size_px
        images = np.zeros((self.config.scenes, size, size, 3), dtype=np.uint8)
        masks = np.zeros((self.config.scenes, size, size), dtype=np.int8)
        supports = np.zeros((self.config.scenes, len(COLORS)), dtype=np.int64)
        questions: list[Question] = []
        for index in range(self.config.scenes):
            present, scene = self._place_scene()
            images[index] = self.world.render_rgb()
            masks[index] = self.world.render_object_mask()  # object_names(): COLORS, then the fixture
            supports[index] = self._supports(present)
            questions += self._questions(index, present, scene)
        return SceneSet(images, masks, supports, questions, self.config)


def _pick(pool: list[Question], count: int, rng: np.random.Generator, prefer_hard: bool) -> list[Question]:
    if not pool:
        return []
    hard = [q for q in pool if q.hard] if prefer_hard else []
    easy = [q for q in pool if not q.hard] if prefer_hard else list(pool)
    order_hard = [hard[i] for i in rng.permutation(len(hard))]
    order_easy = [easy[i] for i in rng.permutation(len(easy))]
    # hard negatives first, but keep some easy ones so the easy cases stay learned
    n_hard = min(len(order_hard), max(count - 1, 1)) if prefer_hard else 0
    chosen = order_hard[:n_hard] + order_easy[: count - n_hard]
    if len(chosen) < count:
        chosen += order_hard[n_hard : n_hard + count - len(chosen)]
    return chosen


def _same_column(world: Any, a: str, b: str) -> bool:
    pa = world.object_position(f"{a} block")[:2]
    pb = world.object_position(f"{b} block")[:2]
    return bool(np.linalg.norm(pa - pb) < 0.03)


def _yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def _random_quaternion(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return np.asarray(q / np.linalg.norm(q))


def generate_scenes(config: DatasetConfig) -> SceneSet:
    """Render ``config.scenes`` scenes and their questions (deterministic in ``config.seed``)."""
    generator = SceneGenerator(config)
    try:
        return generator.generate()
    finally:
        generator.close()
