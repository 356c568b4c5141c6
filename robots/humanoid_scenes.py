"""The humanoid world's scene sets for the VLM detector: random layouts and frames from episodes.

Random layouts (:class:`RandomHumanoidScenes`) pose one humanoid world directly (no walking): a
running posture recorded from the policy, the torso anywhere, and per image one task family:

- obstacle-avoidance (head camera): no obstacle, or one or two walls in front, just beside the
  corridor, or just beyond its 4 m reach;
- move-box: the box held (facing a table, or carried out on the floor between places), on the
  gray table or the sofa, just dropped beside the robot, or on the floor beside the table;
- prepare-food: foods on the dining table or a stand, one held (sometimes carried out on the
  floor), some beside the table.

A move-box or prepare-food layout is shown by one of the cameras its sentences need (``hands``,
``place`` aimed at the layout's table or another receptacle, ``chase``; ``VIEW_SHARES``) and asks
that camera's sentences only, as the loop shows each sentence its own camera.

Episode frames (:class:`HumanoidEpisodeFrames`) are the detector queries of DoReMi episodes of the
three tasks (oracle detector, drops and pick failures on), each kept with some probability and
rendered from the camera its questions need. Every label is the humanoid oracle's
(``robots.humanoid_scene_questions``). Each image also carries object-level targets
(``robots.humanoid_object_masks``): which food or box each pixel shows, and where each object is;
the arm's masks are -1 and supports 0.

Question kinds are ``"<task>:<what>"``, e.g. ``"move-box:holding"`` (see ``KINDS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pybullet as p

from doremi_bt.detector import RecordingDetector
from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import COLORS, SPLIT_SEED_OFFSET, DatasetConfig, Question, SceneSet
from robots.humanoid_object_masks import object_mask, object_roles
from robots.humanoid_scene_questions import (
    BOX_DESTINATION,
    COURSE,
    FOOD_DESTINATION,
    MOVE_BOX,
    PREPARE_FOOD,
    RECEPTACLES,
    camera_view,
    draw_jitter,
    hidden_objects,
    kind_of,
    label_questions,
    set_sentences,
)
from robots.humanoid_views import view_of_sentence
from robots.humanoid_world import (
    OBSTACLE_HALF_M,
    TABLE_HALF_M,
    HumanoidWorld,
    HumanoidWorldConfig,
    ObjectSpec,
    PlaceSpec,
)
from trees.humanoid_planner import STANDING
from trees.humanoid_tasks import BOX_HALF_M, FOOD_HALF_M, FOODS, STANDS

FAMILIES: tuple[str, ...] = (COURSE, MOVE_BOX, PREPARE_FOOD)
# Tables 40 m apart: the cameras (30 m far plane, facing a table) never show two at once.
LAYOUT_PLACES: tuple[tuple[str, tuple[float, float]], ...] = (
    ("sofa", (40.0, 0.0)),
    (BOX_DESTINATION, (0.0, 40.0)),
    (FOOD_DESTINATION, (-40.0, 0.0)),
    *(
        (stand, (40.0 * math.cos(a), 40.0 * math.sin(a)))
        for stand, a in zip(STANDS, (-1.6, 0.8, 2.4, 3.9), strict=True)
    ),
)
PARK_M = (300.0, 300.0)  # [m] where unused objects and obstacles wait, far outside every view
COURSE_AREA_M = (0.0, -80.0)  # [m] the open floor of obstacle frames
POSTURE_STEPS = 240  # control periods of running recorded for postures (one kept every 8)
FALLEN_SHARE = 0.15  # of the chase-camera layouts: the robot lies on the ground (standing: No)
EPISODE_KEEP_PROB = 0.25
EPISODE_FRAMES_MAX = 6  # frames kept per episode: a set spans many episodes and all three tasks
CORRIDOR_EDGE_M = 0.5 + OBSTACLE_HALF_M[1]  # [m] wall centre offset where its edge meets the corridor
EPISODE_DROP_PROBS = (0.0, 0.02, 0.05, 0.1)
# Of the move-box and prepare-food layouts: the camera shown ("standing" is near-certain, so few).
VIEW_SHARES: dict[str, float] = {"hands": 0.42, "place": 0.45, "chase": 0.13}
# Of the obstacle-course layouts: the chase camera, asking "The robot is standing" (asked on every
# walk of the course too), the other walls as the layout placed them; and of those, a wall at
# any bearing beside the robot, as after a turn away from one (between the robot and the camera
# at times: a model that had seen walls only ahead read a standing robot as fallen behind one).
COURSE_CHASE_SHARE = 0.13
WALL_BESIDE_SHARE = 0.7
WALL_BESIDE_M = (1.2, 3.0)  # [m] from the torso to the wall's centre: clear of the robot at any angle
OTHER_PLACE_SHARE = 0.2  # of the place views: aimed at a receptacle other than the layout's table


def _yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


@dataclass
class HumanoidFrame:
    image: np.ndarray
    questions: list[Question]
    jittered: bool
    source: str
    object_mask: np.ndarray  # (H, W) int8, robots.humanoid_object_masks
    object_roles: np.ndarray  # (len(MASK_OBJECTS),) int8


def _seen(world: HumanoidWorld, view: Any, camera: str) -> tuple[frozenset[str], np.ndarray, np.ndarray]:
    """(the objects the view hides, its object mask, the shown objects' roles); the head camera
    looks ahead at walls only."""
    if camera == "head":
        mask = np.full((view.size_px, view.size_px), -1, dtype=np.int8)
        return frozenset(), mask, object_roles(world, mask)
    body_ids = world._render_view_body_ids(view)
    mask = object_mask(world, body_ids)
    return hidden_objects(world, body_ids), mask, object_roles(world, mask)


@dataclass
class _Streams:
    """One generator per consumer of randomness, so a change to one leaves the others' draws alone."""

    world: np.random.Generator
    layouts: np.random.Generator
    questions: np.random.Generator
    jitter: np.random.Generator
    extra: list[np.random.Generator] = field(default_factory=list)


def _streams(config: DatasetConfig, part: int) -> _Streams:
    root = np.random.SeedSequence([config.seed, SPLIT_SEED_OFFSET[config.split], part, config.shard])
    world, layouts, questions, jitter = (np.random.default_rng(s) for s in root.spawn(4))
    return _Streams(world, layouts, questions, jitter)


class RandomHumanoidScenes:
    """Random layouts in one humanoid world holding every place, the box and all foods."""

    def __init__(self, config: DatasetConfig) -> None:
        self.config = config
        self.streams = _streams(config, 0)
        places = tuple(PlaceSpec(name, xy) for name, xy in LAYOUT_PLACES)
        objects = (
            ObjectSpec("box", "sofa", BOX_HALF_M, (0.6, 0.4, 0.2, 1.0), 2.0),
            *(ObjectSpec(food, FOOD_DESTINATION, FOOD_HALF_M, rgba, 0.3) for food, rgba in FOODS.items()),
        )
        self.world = HumanoidWorld(HumanoidWorldConfig(places, objects, camera_size_px=config.image_size_px))
        self.world.reset(self.streams.world)
        self.postures = self._record_postures()
        # Two walls, moved per image (the world only spawns them ahead; their records are moved too).
        for _ in range(2):
            self.world._spawn_obstacle()
        self._clear()

    def close(self) -> None:
        self.world.close()

    def _record_postures(self) -> list[tuple[float, float, float, np.ndarray]]:
        """(torso z, roll, pitch, joints) of the running gait: random layouts show real strides."""
        world, postures = self.world, []
        world.orbit((world.torso_position()[0], 3.0), 3.0)
        for step in range(POSTURE_STEPS):
            world.step()
            if step % 8 == 7 and not world.fallen:
                state = world.state()
                roll, pitch, _ = state.torso_rpy_rad
                postures.append((state.torso_position_m[2], roll, pitch, state.joint_positions_rad.copy()))
        if not postures:
            raise ConfigError("the walking policy fell while recording postures; check the policy")
        return postures

    # ------------------------------------------------------------------ posing
    def _pose_robot(self, xy: np.ndarray, yaw: float, rng: np.random.Generator) -> None:
        z, roll, pitch, joints = self.postures[int(rng.integers(len(self.postures)))]
        self.world.set_torso_pose((float(xy[0]), float(xy[1]), z), (roll, pitch, yaw))
        self.world.set_joint_state(joints, np.zeros_like(joints))

    def _set_object(self, name: str, xyz: np.ndarray, yaw: float = 0.0) -> None:
        body = self.world._objects[name].body  # the world has no public setter for object poses
        p.resetBasePositionAndOrientation(
            body, tuple(xyz), _yaw_quaternion(yaw), physicsClientId=self.world._cid
        )
        p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=self.world._cid)

    def _set_obstacle(self, index: int, xy: np.ndarray, yaw: float) -> None:
        obstacle = self.world._obstacles[index]  # keep the oracle's record and the body together
        obstacle.centre_m = np.asarray(xy, dtype=float)
        obstacle.yaw_rad = float(yaw)
        position = (float(xy[0]), float(xy[1]), OBSTACLE_HALF_M[2])
        p.resetBasePositionAndOrientation(
            obstacle.body, position, _yaw_quaternion(yaw), physicsClientId=self.world._cid
        )

    def _clear(self) -> None:
        """Hands empty, every object and wall parked, the robot up."""
        self.world._fallen = False  # the fall latch: only stepping sets it, so posing resets it too
        if self.world.held_object() is not None:
            self.world.place_held("sofa")
        for i, name in enumerate(self.world.object_names()):
            self._set_object(name, np.array([PARK_M[0] + i, PARK_M[1], 0.1]))
        for i in range(len(self.world._obstacles)):
            self._set_obstacle(i, np.array([PARK_M[0] - 10.0 * (i + 1), PARK_M[1]]), 0.0)

    def _hold(self, name: str) -> None:
        """The assistant pick, with the torso already posed: the object follows the chest."""
        self.world.attach(name)

    def _on_table(self, name: str, table: str, rng: np.random.Generator, inset: float = 0.08) -> None:
        centre = self.world.position_of(table)
        half = self.world.object_half_extents(name)
        xy = centre[:2] + rng.uniform(-TABLE_HALF_M + inset, TABLE_HALF_M - inset, 2)
        self._set_object(name, np.array([*xy, centre[2] + half[2] + 0.001]), float(rng.uniform(-0.5, 0.5)))

    def _beside(self, name: str, xy: np.ndarray, rng: np.random.Generator, near: tuple[float, float]) -> None:
        """On the floor ``near`` metres from ``xy`` (a near miss for "on the table" or "holding")."""
        angle = rng.uniform(0, 2 * math.pi)
        spot = xy + rng.uniform(*near) * np.array([math.cos(angle), math.sin(angle)])
        self._set_object(name, np.array([*spot, self.world.object_half_extents(name)[2] + 0.001]), angle)

    def _lie_down(self, rng: np.random.Generator) -> None:
        """The robot fallen where it stood: on its back or front or side, whatever it held let go."""
        if self.world.held_object() is not None:
            self.world.drop_held("fell")
        x, y, _ = self.world.torso_position()
        yaw = self.world.yaw_rad()
        tilt = float(rng.choice([-1.0, 1.0]) * rng.uniform(1.3, 1.6))
        rpy = (tilt, 0.0, yaw) if rng.random() < 0.5 else (0.0, tilt, yaw)
        self.world.set_torso_pose((float(x), float(y), float(rng.uniform(0.15, 0.25))), rpy)
        self.world._fallen = True  # what a fall sets when the world steps (robots.humanoid_world)

    def _wall_beside(self, rng: np.random.Generator) -> None:
        """The second wall at any bearing and angle around the robot (see ``WALL_BESIDE_SHARE``)."""
        bearing = float(rng.uniform(-math.pi, math.pi))
        xy = self.world.torso_position()[:2] + rng.uniform(*WALL_BESIDE_M) * np.array(
            [math.cos(bearing), math.sin(bearing)]
        )
        self._set_obstacle(1, xy, float(rng.uniform(-math.pi, math.pi)))

    def _out_on_the_floor(self, rng: np.random.Generator) -> None:
        """The robot between places, facing anywhere: a walk with (or without) its load, no table in
        front (facing a table only, the detector learnt "holding" from the table behind the load)."""
        angle, radius = rng.uniform(0, 2 * math.pi), rng.uniform(8.0, 30.0)
        self._pose_robot(
            radius * np.array([math.cos(angle), math.sin(angle)]), rng.uniform(-math.pi, math.pi), rng
        )

    def _face_table(self, table: str, rng: np.random.Generator) -> None:
        """The robot 0.8-1.8 m from the table, roughly facing it (so the chase camera shows it)."""
        centre = self.world.position_of(table)[:2]
        bearing = rng.uniform(0, 2 * math.pi)
        xy = centre + rng.uniform(0.8, 1.8) * np.array([math.cos(bearing), math.sin(bearing)])
        self._pose_robot(xy, bearing + math.pi + float(rng.uniform(-0.5, 0.5)), rng)

    # ------------------------------------------------------------------ families
    def _course(self, rng: np.random.Generator) -> tuple[str, list[str]]:
        xy = np.array(COURSE_AREA_M) + rng.uniform(-10, 10, 2)
        yaw = float(rng.uniform(-math.pi, math.pi))
        self._pose_robot(xy, yaw, rng)
        forward = np.array([math.cos(yaw), math.sin(yaw)])
        left = np.array([-forward[1], forward[0]])
        for i in range(int(rng.choice([0, 1, 1, 1, 2]))):
            case = rng.choice(["front", "beside", "beyond", "front"])
            if case == "front":
                ahead, side = rng.uniform(1.0, 3.8), rng.uniform(-1.2, 1.2)
            elif case == "beside":  # the wall's edge 0-0.7 m outside the corridor
                ahead = rng.uniform(0.8, 3.8)
                side = rng.choice([-1, 1]) * (CORRIDOR_EDGE_M + rng.uniform(0.0, 0.7))
            else:  # just past the corridor's 4 m reach
                ahead, side = 4.0 + OBSTACLE_HALF_M[0] + rng.uniform(0.05, 2.0), rng.uniform(-1.0, 1.0)
            centre = xy + ahead * forward + side * left
            self._set_obstacle(i, centre, yaw + float(rng.uniform(-0.3, 0.3)))
        return "", []

    def _move_box(self, rng: np.random.Generator) -> tuple[str, list[str]]:
        table = BOX_DESTINATION if rng.random() < 0.7 else "sofa"
        self._face_table(table, rng)
        case = rng.choice(["held", "carried", "on_table", "on_other", "dropped", "beside_table"])
        centre = self.world.position_of(table)[:2]
        if case in ("carried", "dropped") and rng.random() < 0.7:
            self._out_on_the_floor(rng)
        if case in ("held", "carried"):
            self._hold("box")
        elif case == "on_table":
            self._on_table("box", table, rng)
        elif case == "on_other":  # on the other receptacle, far out of view: a plain No
            self._on_table("box", "sofa" if table == BOX_DESTINATION else BOX_DESTINATION, rng)
        elif case == "dropped":
            self._beside("box", self.world.torso_position()[:2], rng, (0.4, 1.0))
        else:
            self._beside("box", centre, rng, (TABLE_HALF_M + 0.25, TABLE_HALF_M + 0.8))
        return table, ["box"]

    def _prepare_food(self, rng: np.random.Generator) -> tuple[str, list[str]]:
        # The dining table most, the stands often enough that "on the fridge" has its Yes images.
        table = FOOD_DESTINATION if rng.random() < 0.6 else str(rng.choice(STANDS))
        self._face_table(table, rng)
        foods = [str(f) for f in rng.permutation(list(FOODS))[: int(rng.integers(2, 5))]]
        centre = self.world.position_of(table)[:2]
        held = foods[0] if rng.random() < 0.5 else None
        if held is not None and rng.random() < 0.4:
            self._out_on_the_floor(rng)  # carrying it to the table
        if held is not None:
            self._hold(held)
        for food in foods[1:] if held else foods:
            if rng.random() < 0.65:
                self._on_table(food, table, rng)
            else:
                self._beside(food, centre, rng, (TABLE_HALF_M + 0.15, TABLE_HALF_M + 0.7))
        return table, foods

    def render(self, index: int) -> HumanoidFrame:
        streams = self.streams
        self._clear()
        family = FAMILIES[index % len(FAMILIES)]  # an equal share of each task family
        table, objects = {COURSE: self._course, MOVE_BOX: self._move_box, PREPARE_FOOD: self._prepare_food}[
            family
        ](streams.layouts)
        camera, place = self._pick_view(family, table, streams.layouts)
        if family == COURSE and camera == "chase" and streams.layouts.random() < WALL_BESIDE_SHARE:
            self._wall_beside(streams.layouts)
        candidates = [
            (kind, text)
            for kind, text in set_sentences(family, objects)
            if view_of_sentence(self.world, text) == (camera, place)
        ]
        if camera == "chase":  # every walk keeps "The robot is standing" (trees.humanoid_planner)
            if streams.layouts.random() < FALLEN_SHARE:
                self._lie_down(streams.layouts)
            candidates.append((f"{family}:standing", STANDING))
        jitter = draw_jitter(streams.jitter) if streams.jitter.random() < self.config.camera_jitter else None
        view = camera_view(self.world, camera, self.config.image_size_px, jitter, place)
        hidden, mask, roles = _seen(self.world, view, camera)
        questions = label_questions(
            self.world, index, candidates, streams.questions, self.config.questions_per_scene, hidden=hidden
        )
        image = self.world._render_view_rgb(view)
        return HumanoidFrame(image, questions, jitter is not None, "scene", mask, roles)

    def _pick_view(self, family: str, table: str, rng: np.random.Generator) -> tuple[str, str | None]:
        """(camera, place aimed at) that shows this layout (see ``VIEW_SHARES``)."""
        if family == COURSE:
            return ("chase", None) if rng.random() < COURSE_CHASE_SHARE else ("head", None)
        camera = str(rng.choice(list(VIEW_SHARES), p=list(VIEW_SHARES.values())))
        if camera != "place":
            return camera, None
        others = [place for place in RECEPTACLES[family] if place != table]
        return camera, str(rng.choice(others)) if rng.random() < OTHER_PLACE_SHARE else table


class HumanoidEpisodeFrames:
    """Runs DoReMi episodes of the humanoid tasks and keeps frames of their detector queries,
    one image per view the kept query's questions need (a camera, and for the place camera the
    place an "on" sentence names)."""

    def __init__(self, config: DatasetConfig) -> None:
        self.config = config
        self.streams = _streams(config, 1)
        self.episodes = 0

    def _spec(self) -> Any:
        from doremi_bt.runner import RunSpec

        rng = self.streams.world
        task = FAMILIES[self.episodes % len(FAMILIES)]
        options: dict[str, Any] = {"camera_size_px": self.config.image_size_px}
        if task == COURSE:
            options["density"] = float(rng.choice([0.5, 1.0]))
            options["obstacle_slots"] = int(rng.integers(1, 4))
        else:
            options["drop_prob_per_s"] = float(rng.choice(EPISODE_DROP_PROBS))
        if task == PREPARE_FOOD:
            options["layout"] = "paper"
        seed = int(rng.integers(0, 2**31 - 1))
        return RunSpec(task=task, strategy="doremi", seed=seed, detector="oracle", task_options=options)

    def collect(self, count: int, first_index: int) -> list[HumanoidFrame]:
        from doremi_bt.runner import build_episode

        frames: list[HumanoidFrame] = []
        streams, size = self.streams, self.config.image_size_px
        task, episode_start = COURSE, 0

        def keep(observation: Any, asked: list[str]) -> None:
            if len(frames) >= min(count, episode_start + EPISODE_FRAMES_MAX):
                return
            if streams.layouts.random() >= EPISODE_KEEP_PROB:
                return
            world: HumanoidWorld = observation.world
            kinds = [(kind_of(task, text), text.rstrip(".")) for text in asked]
            objects = [o for o in world.object_names() if task == MOVE_BOX or o in FOODS]
            # One image per view the loop shows: each camera, the place camera once per place an
            # asked "on" sentence names (humanoid_views.view_of_sentence).
            asked_views = [(view_of_sentence(world, t), (k, t)) for k, t in kinds if k is not None]
            candidate_views = [(view_of_sentence(world, t), (k, t)) for k, t in set_sentences(task, objects)]
            for view_key in dict.fromkeys(key for key, _ in asked_views):
                camera, place = view_key
                mine = [pair for key, pair in asked_views if key == view_key]
                if len(frames) >= min(count, episode_start + EPISODE_FRAMES_MAX):
                    continue
                candidates = [pair for key, pair in candidate_views if key == view_key]
                index = first_index + len(frames)
                jitter = (
                    draw_jitter(streams.jitter)
                    if streams.jitter.random() < self.config.camera_jitter
                    else None
                )
                view = camera_view(world, camera, size, jitter, place)
                hidden, mask, roles = _seen(world, view, camera)
                per_scene = self.config.questions_per_scene
                questions = label_questions(
                    world, index, candidates, streams.questions, per_scene, mine, hidden
                )
                if not questions:
                    continue
                image = world._render_view_rgb(view)
                frames.append(HumanoidFrame(image, questions, jitter is not None, "episode", mask, roles))

        while len(frames) < count:
            spec = self._spec()
            task, episode_start = spec.task, len(frames)
            episode, _ = build_episode(spec)
            try:
                episode.detector = RecordingDetector(episode.detector, keep)
                episode.build()
                episode.run()
            finally:
                episode.world.close()
            self.episodes += 1
        return frames


def generate_humanoid_scenes(config: DatasetConfig) -> SceneSet:
    """``config.scenes`` random layouts, then ``config.episode_frames`` loop frames (deterministic)."""
    if not isinstance(config, DatasetConfig):
        raise ConfigError(f"config={config!r}; accepted: a doremi_bt.vlm.dataset.DatasetConfig")
    if config.palette != "named":
        raise ConfigError(
            f"palette={config.palette!r}: the humanoid world draws its own colours; accepted: 'named'"
        )
    frames: list[HumanoidFrame] = []
    if config.scenes:
        scenes = RandomHumanoidScenes(config)
        try:
            frames = [scenes.render(index) for index in range(config.scenes)]
        finally:
            scenes.close()
    if config.episode_frames:
        frames += HumanoidEpisodeFrames(config).collect(config.episode_frames, config.scenes)
    count, size = len(frames), config.image_size_px
    return SceneSet(
        np.stack([f.image for f in frames]),
        np.full((count, size, size), -1, dtype=np.int8),
        np.zeros((count, len(COLORS)), dtype=np.int64),
        [q for f in frames for q in f.questions],
        config,
        np.array([f.source for f in frames]),
        jittered=np.array([f.jittered for f in frames], dtype=bool),
        object_masks=np.stack([f.object_mask for f in frames]),
        object_roles=np.stack([f.object_roles for f in frames]),
    )
