"""The arm world's scene sets for the VLM detector: random layouts and frames from running episodes.

Random layouts (:class:`RandomScenes`) place 2 to 5 blocks: towers, blocks beside or hovering
over others, toppled blocks, a block held by the suction cup, the cup just above a block.
Episode frames (:class:`EpisodeFrames`) are what the detector sees in the loop: DoReMi runs the
arm tasks with drops, place noise and knocks (sometimes with a confused oracle, so aborted and
replanned states appear too), and every detector query's image is kept with some probability,
with the questions the step asked. Every label comes from the simulator (``robots.oracle``).

    doremi-bt detector dataset --scenes 12000 --episode-frames 16000 --out out/vlm/train.npz
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from doremi_bt.detector import RecordingDetector
from doremi_bt.errors import ConfigError
from doremi_bt.facts import Fact, parse_fact
from doremi_bt.vlm.dataset import (
    COLORS,
    HELDOUT_ON_PAIRS,
    OFF_CAMERA_M,
    SPLIT_SEED_OFFSET,
    SUPPORT_CLASSES,
    DatasetConfig,
    Question,
    SceneSet,
)
from robots.arm_scene_looks import Look, apply_look, draw_look, place_camera
from robots.arm_world import (
    BLOCK_HALF_M,
    FIXTURE_NAME,
    HOME_Q,
    LAYOUT_X_M,
    LAYOUT_Y_M,
    TOOL_DOWN_ROTATION,
    ArmWorld,
    ArmWorldConfig,
)
from robots.ik import Pose
from robots.oracle import evaluate

# What the recorded episodes vary (the Table 1 settings, plus knocks and a confused oracle).
EPISODE_DROP_PROBS = (0.0, 0.1, 0.2, 0.3)
EPISODE_PLACE_NOISE_CM = (0.0, 1.0, 2.0, 3.0)
EPISODE_KEEP_PROB = 0.35  # share of an episode's detector queries kept: frames from more episodes
CONFUSED_ORACLE = "oracle:tpr=0.9,fpr=0.1"


def pair_in_split(split: str, top: str, bottom: str) -> bool:
    """Held-out colour pairs are never asked about (nor taught as supports) in the train split."""
    return split != "train" or (top, bottom) not in HELDOUT_ON_PAIRS


def colour_of(name: str) -> str | None:
    colour = name.removesuffix(" block")
    return colour if colour in COLORS and colour != name else None


def support_row(world: ArmWorld, split: str) -> np.ndarray:
    """For each of ``COLORS``: what its block rests on, or that it is held or absent."""
    present = {colour_of(n): n for n in world.block_names() if world.object_position(n)[0] < 2.0}
    row = np.zeros(len(COLORS), dtype=np.int64)
    for i, color in enumerate(COLORS):
        name = present.get(color)
        if name is None:
            label = "absent"
        elif world.held_object() == name:
            label = "held"
        elif evaluate(world, Fact("on", (name, "table"))):
            label = "table"
        elif FIXTURE_NAME in world.object_names() and evaluate(world, Fact("in", (name, FIXTURE_NAME))):
            label = "fixture"
        else:
            label = "other"
            for below_colour, below in present.items():
                if below != name and evaluate(world, Fact("on", (name, below))):
                    assert below_colour is not None
                    label = below_colour if pair_in_split(split, color, below_colour) else "other"
        row[i] = SUPPORT_CLASSES.index(label)
    return row


def mask_row(world: ArmWorld) -> np.ndarray:
    """The object mask with pixels as indices into ``COLORS`` (``len(COLORS)``: fixture, -1: none)."""
    raw = world.render_object_mask()
    mask = np.full(raw.shape, -1, dtype=np.int8)
    for index, name in enumerate(world.object_names()):
        colour = colour_of(name)
        mask[raw == index] = COLORS.index(colour) if colour is not None else len(COLORS)
    return mask


def label_questions(
    world: ArmWorld,
    index: int,
    present: Sequence[str],
    split: str,
    rng: np.random.Generator,
    per_scene: int,
    hard_hints: dict[str, str] | None = None,
    asked: Sequence[str] = (),
) -> list[Question]:
    """Balanced yes/no questions about the scene: the ``asked`` sentences first (an episode's own
    constraints), then hard negatives before easy ones."""
    hints = hard_hints or {}
    held = world.held_object()
    candidates: list[tuple[str, Fact, bool]] = []  # question kind, fact, hard
    for a in present:
        block = f"{a} block"
        candidates.append(("holding", Fact("holding", (block,)), held is not None or hints.get(a) == "hover"))
        if FIXTURE_NAME in world.object_names():
            candidates.append(("in_fixture", Fact("in", (block, FIXTURE_NAME)), False))
        candidates.append(("on_table", Fact("on", (block, "table")), hints.get(a) in ("hover", "toppled")))
        for b in present:
            if a == b or not pair_in_split(split, a, b):
                continue
            near = np.linalg.norm(world.object_position(block)[:2] - world.object_position(f"{b} block")[:2])
            candidates.append(("on", Fact("on", (block, f"{b} block")), bool(near < 0.09)))
    yes: list[Question] = []
    no: list[Question] = []
    first: list[Question] = []
    for text in asked:
        question = _asked_question(world, index, text, split)
        if question is not None:
            first.append(question)
    seen = {q.text.lower() for q in first}
    for kind, fact, hard in candidates:
        text = fact.sentence()
        if rng.random() < 0.5:  # the planner writes both "The ..." and "the ..."
            text = text[0].upper() + text[1:]
        if text.lower() in seen:
            continue
        label = evaluate(world, fact)
        (yes if label else no).append(Question(index, text, label, kind, hard and not label))
    half = per_scene // 2
    first_yes = sum(q.label for q in first)
    picked_yes = _pick(yes, max(half - first_yes, 0), rng, prefer_hard=False)
    total_yes = first_yes + len(picked_yes)
    no_count = max(total_yes - (len(first) - first_yes), 1)  # balanced per scene
    picked_no = _pick(no, no_count, rng, prefer_hard=True)
    return first + picked_yes + picked_no


def _asked_question(world: ArmWorld, index: int, text: str, split: str) -> Question | None:
    fact = parse_fact(text)
    if fact is None or fact.negated or fact.predicate not in ("holding", "on", "in"):
        return None
    if fact.predicate == "holding":
        kind = "holding"
    elif fact.args[1] == "table":
        kind = "on_table"
    elif fact.args[1] == FIXTURE_NAME:
        kind = "in_fixture"
    else:
        kind = "on"
        top, bottom = colour_of(fact.args[0]), colour_of(fact.args[1])
        if top is None or bottom is None or not pair_in_split(split, top, bottom):
            return None
    return Question(index, text.rstrip("."), evaluate(world, fact), kind, False)


class RandomScenes:
    """Random layouts in one arm world holding all five blocks (absent ones off camera)."""

    def __init__(self, config: DatasetConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng([config.seed, SPLIT_SEED_OFFSET[config.split], config.shard])
        self.world = ArmWorld(ArmWorldConfig(block_colors=COLORS, camera_size_px=config.image_size_px))
        streams = [config.seed, SPLIT_SEED_OFFSET[config.split], 1, config.shard]
        self.world.reset(np.random.default_rng(streams))

    def close(self) -> None:
        self.world.close()

    # ---------------------------------------------------------------- scene layout
    def _place_scene(self) -> tuple[list[str], dict[str, Any]]:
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

    def render(self, index: int, split: str, rng: np.random.Generator, per_scene: int) -> Frame:
        look = draw_look(self.config.palette, rng)
        jittered = place_camera(self.world, self.config.camera_jitter, rng)
        present, scene = self._place_scene()
        world = self.world
        apply_look(world, look)
        questions = label_questions(world, index, present, split, rng, per_scene, hard_hints=scene)
        return Frame(world, split, [replace(q, text=look.rename(q.text)) for q in questions], look, jittered)


class Frame:
    """One labelled image: the camera's picture, its mask, supports, questions and look."""

    def __init__(self, world: ArmWorld, split: str, questions: list[Question], look: Look, jittered: bool):
        self.image = world.render_rgb()
        self.mask = mask_row(world)
        self.supports = support_row(world, split)
        self.questions = questions
        self.look = look
        self.jittered = jittered


class EpisodeFrames:
    """Runs DoReMi episodes of the arm tasks and keeps frames of its detector queries.

    The episodes' own generators stay untouched (the recorder draws from this object's
    generator), so each recorded episode is the episode ``doremi-bt run`` gives for its seed."""

    def __init__(self, config: DatasetConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng([config.seed, SPLIT_SEED_OFFSET[config.split], 2, config.shard])
        self.episodes = 0

    def _colours(self, count: int) -> list[str]:
        for _ in range(100):
            colours = [str(c) for c in self.rng.permutation(COLORS)[:count]]
            if all(pair_in_split(self.config.split, t, b) for b, t in itertools.pairwise(colours)):
                return colours
        raise ConfigError("no stacking order avoids the held-out colour pairs")  # pragma: no cover

    def _spec(self) -> Any:
        from doremi_bt.runner import RunSpec

        rng, size = self.rng, self.config.image_size_px
        options: dict[str, Any] = {
            "camera_size_px": size,
            "drop_prob_per_s": float(rng.choice(EPISODE_DROP_PROBS)),
        }
        if rng.random() < 0.75:
            task = "stack"
            # Half the orders are 4-block towers: crowded scenes are where holding is misread.
            if rng.random() >= 0.25:  # else the default brown, red, green tower
                options["order"] = ",".join(self._colours(int(rng.choice([2, 3, 4, 4]))))
            options["place_noise_cm"] = float(rng.choice(EPISODE_PLACE_NOISE_CM))
        else:
            task = "pick-place"
            options["color"] = str(rng.choice(COLORS))
        if rng.random() < 0.25:
            options["knock_at_s"] = float(rng.uniform(1.0, 8.0))
            options["knock_kind"] = str(rng.choice(["push", "topple"]))
        detector = CONFUSED_ORACLE if rng.random() < 0.3 else "oracle"
        seed = int(rng.integers(0, 2**31 - 1))
        return RunSpec(task=task, strategy="doremi", seed=seed, detector=detector, task_options=options)

    def collect(self, count: int, first_index: int) -> list[Frame]:
        from doremi_bt.runner import build_episode

        frames: list[Frame] = []
        split, per_scene = self.config.split, self.config.questions_per_scene
        look, jittered = draw_look("named", self.rng), False

        def keep(observation: Any, asked: list[str]) -> None:
            if len(frames) >= count or self.rng.random() >= EPISODE_KEEP_PROB:
                return
            world = observation.world
            present = [c for c in (colour_of(n) for n in world.block_names()) if c is not None]
            index = first_index + len(frames)
            questions = label_questions(world, index, present, split, self.rng, per_scene, asked=asked)
            renamed = [replace(q, text=look.rename(q.text)) for q in questions]
            frames.append(Frame(world, split, renamed, look, jittered))

        while len(frames) < count:
            episode, _ = build_episode(self._spec())
            look = draw_look(self.config.palette, self.rng)
            jittered = place_camera(episode.world, self.config.camera_jitter, self.rng)
            apply_look(episode.world, look)
            try:
                episode.detector = RecordingDetector(episode.detector, keep)
                episode.build()
                episode.run()
            finally:
                episode.world.close()
            self.episodes += 1
        return frames


def generate_arm_scenes(config: DatasetConfig) -> SceneSet:
    """``config.scenes`` random layouts, then ``config.episode_frames`` loop frames (deterministic)."""
    frames: list[Frame] = []
    if config.scenes:
        scenes = RandomScenes(config)
        try:
            frames = [
                scenes.render(index, config.split, scenes.rng, config.questions_per_scene)
                for index in range(config.scenes)
            ]
        finally:
            scenes.close()
    if config.episode_frames:
        frames += EpisodeFrames(config).collect(config.episode_frames, config.scenes)
    sources = np.array(["scene"] * config.scenes + ["episode"] * config.episode_frames)
    return SceneSet(
        np.stack([f.image for f in frames]),
        np.stack([f.mask for f in frames]),
        np.stack([f.supports for f in frames]),
        [q for f in frames for q in f.questions],
        config,
        sources,
        np.stack([f.look.rgb for f in frames]).astype(np.float32),
        np.array([f.jittered for f in frames], dtype=bool),
        np.array([f.look.palette for f in frames]),
    )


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
