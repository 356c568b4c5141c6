"""Rendered arm-world scenes labelled from the simulator's ground truth.

The data types of a scene set; the arm world's generator is ``robots.arm_scenes`` (reached
through the ``doremi_bt.scene_sets`` registry, so this package never imports the simulator).
Labels come from the oracle, never from the generator's intent, so they mean what the detector
is judged on in the loop. Every scene carries:

- per-colour *support* classes (what the block rests on, or held/absent) for the vision tower's
  direct head (stage 1 of the training recipe);
- balanced yes/no constraint questions in the planner's words, with hard negatives (reversed
  stacks, hovering, beside, the wrong block held) preferred over easy ones.

Splits differ in their layouts (disjoint seeds) and in colour pairs: ``HELDOUT_ON_PAIRS`` are
never stacked or asked about in the train split. A scene's blocks are five *slots* named by
``COLORS``; the palette says how each image draws them: in their named colours, in random colours
far from every named one (``doremi_bt.vlm.colours``; the questions still name the slots, and
training reads each slot's colour from ``block_rgb``), or, in the held-out split only, in named
colours the training never shows, with the questions naming the colours drawn.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.colours import SEEN_COLOURS, colour_rgb

COLORS: tuple[str, ...] = SEEN_COLOURS  # the slots of a scene set's blocks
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
DEFAULT_IMAGE_SIZE_PX = 128  # the arm world's camera default (robots.arm_world.CAMERA_SIZE_PX)
# named: the slots' own colours; mixed: half the images in random colours (training);
# unseen: named colours including ones the training never shows (held-out split only).
PALETTES: tuple[str, ...] = ("named", "mixed", "unseen")
IMAGE_PALETTES: tuple[str, ...] = ("named", "random", "unseen")  # what one image was drawn with
CAMERA_JITTER_DEG = 3.0  # [deg] a jittered camera's yaw and pitch, each uniform in +-this
CAMERA_JITTER_M = 0.02  # [m] and its position, each axis uniform in +-this


@dataclass(frozen=True)
class DatasetConfig:
    """What to render: how many random scenes and episode frames, at which size, from which seed
    and split. Episode frames are the camera images the detector is asked about while DoReMi runs
    the arm tasks (with drops, place noise and knocks), so training sees the loop's own pictures."""

    scenes: int = 2000
    image_size_px: int = DEFAULT_IMAGE_SIZE_PX
    seed: int = 0
    split: str = "train"
    questions_per_scene: int = 8  # half yes, half no where the scene allows
    episode_frames: int = 0
    palette: str = "named"
    camera_jitter: float = 0.0  # share of images (episodes, for loop frames) seen by a moved camera
    shard: int = 0  # which part of a set rendered in parts (generate_scenes): its own random streams

    def __post_init__(self) -> None:
        if not isinstance(self.scenes, int) or self.scenes < 0:
            raise ConfigError(f"scenes={self.scenes!r}; accepted: an integer >= 0")
        if not isinstance(self.episode_frames, int) or self.episode_frames < 0:
            raise ConfigError(f"episode_frames={self.episode_frames!r}; accepted: an integer >= 0")
        if self.scenes + self.episode_frames < 1:
            raise ConfigError("a scene set needs scenes or episode frames; both are 0")
        if not isinstance(self.image_size_px, int) or not 16 <= self.image_size_px <= 512:
            raise ConfigError(f"image_size_px={self.image_size_px!r}; accepted: integers 16..512")
        if self.split not in SPLITS:
            raise ConfigError(f"split={self.split!r}; accepted: {list(SPLITS)}")
        if not isinstance(self.questions_per_scene, int) or not 2 <= self.questions_per_scene <= 32:
            raise ConfigError(f"questions_per_scene={self.questions_per_scene!r}; accepted: 2..32")
        if self.palette not in PALETTES:
            raise ConfigError(f"palette={self.palette!r}; accepted: {list(PALETTES)}")
        if self.palette == "unseen" and self.split == "train":
            raise ConfigError("palette='unseen' is for the heldout split: training never shows those colours")
        jitter = self.camera_jitter
        if not isinstance(jitter, int | float) or not 0.0 <= jitter <= 1.0:
            raise ConfigError(f"camera_jitter={jitter!r}; accepted: a share 0..1")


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
    """Images (N, H, W, 3) uint8, object masks (N, H, W) int8, support classes (N, len(COLORS)),
    the questions on them, and where each image came from. A mask pixel is the index of the
    block's slot in ``COLORS``, ``len(COLORS)`` for the fixture, or -1. Per image, too: each
    slot's drawn colour (N, len(COLORS), 3), whether the camera was moved, and the palette.
    A humanoid set holds its own object targets instead (``robots.humanoid_object_masks``): per
    pixel the index of the food or box it shows or -1 (N, H, W), and each object's role (N, K);
    None in an arm set."""

    images: np.ndarray
    masks: np.ndarray
    supports: np.ndarray
    questions: list[Question]
    config: DatasetConfig
    sources: np.ndarray  # per image: "scene" (random layout) or "episode" (a loop frame)
    block_rgb: np.ndarray | None = None  # None: every slot in its named colour
    jittered: np.ndarray | None = None  # None: no camera moved
    palettes: np.ndarray | None = None  # per image, one of IMAGE_PALETTES; None: all "named"
    object_masks: np.ndarray | None = None
    object_roles: np.ndarray | None = None

    def __post_init__(self) -> None:
        count = len(self.images)
        if self.block_rgb is None:
            named = np.stack([colour_rgb(c) for c in COLORS])
            self.block_rgb = np.broadcast_to(named, (count, *named.shape)).astype(np.float32)
        if self.jittered is None:
            self.jittered = np.zeros(count, dtype=bool)
        if self.palettes is None:
            self.palettes = np.full(count, "named")

    def source_of(self, scene: int) -> str:
        return str(self.sources[scene])

    def take(self, scene_ids: list[int], questions: list[Question]) -> SceneSet:
        """The images ``scene_ids`` (in that order) with ``questions``, already renumbered to them."""
        rows = np.asarray(scene_ids, dtype=np.int64)
        optional = {
            name: None if getattr(self, name) is None else getattr(self, name)[rows]
            for name in ("object_masks", "object_roles")
        }
        return SceneSet(
            self.images[rows],
            self.masks[rows],
            self.supports[rows],
            questions,
            self.config,
            self.sources[rows],
            np.asarray(self.block_rgb)[rows],
            np.asarray(self.jittered)[rows],
            np.asarray(self.palettes)[rows],
            **optional,
        )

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
            sources=self.sources,
            block_rgb=np.asarray(self.block_rgb),
            jittered=np.asarray(self.jittered),
            palettes=np.asarray(self.palettes),
            config=np.array(json.dumps(asdict(self.config))),
            **{
                name: value
                for name in ("object_masks", "object_roles")
                if (value := getattr(self, name)) is not None
            },
        )
        return out

    @classmethod
    def concatenate(cls, parts: list[SceneSet]) -> SceneSet:
        """One set of the parts' images and questions (scene indices renumbered); sizes must agree."""
        if not parts:
            raise ConfigError("no scene sets to concatenate")
        sizes = {part.images.shape[1:] for part in parts}
        if len(sizes) > 1:
            raise ConfigError(
                f"scene sets of different image sizes {sorted(sizes)} cannot be trained together"
            )
        questions: list[Question] = []
        offset = 0
        for part in parts:
            questions += [replace(q, scene=q.scene + offset) for q in part.questions]
            offset += len(part.images)
        objects = all(part.object_masks is not None for part in parts)  # a humanoid set's targets
        return cls(
            np.concatenate([part.images for part in parts]),
            np.concatenate([part.masks for part in parts]),
            np.concatenate([part.supports for part in parts]),
            questions,
            parts[0].config,
            np.concatenate([part.sources for part in parts]),
            np.concatenate([part.block_rgb for part in parts]),  # type: ignore[misc]
            np.concatenate([part.jittered for part in parts]),  # type: ignore[misc]
            np.concatenate([part.palettes for part in parts]),  # type: ignore[misc]
            np.concatenate([part.object_masks for part in parts]) if objects else None,  # type: ignore[misc]
            np.concatenate([part.object_roles for part in parts]) if objects else None,  # type: ignore[misc]
        )

    @classmethod
    def load_many(cls, paths: str) -> SceneSet:
        """``"a.npz"`` or ``"a.npz,b.npz"``: one set, or several trained on together."""
        names = [name.strip() for name in paths.split(",") if name.strip()]
        if not names:
            raise ConfigError(f"scene sets {paths!r}; accepted: one .npz path or several, comma-separated")
        parts = [cls.load(name) for name in names]
        return parts[0] if len(parts) == 1 else cls.concatenate(parts)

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
            images = data["images"]
            # sets written before loop frames existed hold random layouts only
            sources = data["sources"] if "sources" in data.files else np.full(len(images), "scene")
            # sets written before palettes and camera jitter hold named colours and a fixed camera
            optional = ("block_rgb", "jittered", "palettes", "object_masks", "object_roles")
            extra = {k: data[k] for k in optional if k in data.files}
            return cls(images, data["masks"], data["supports"], questions, config, sources, **extra)
        except (KeyError, ValueError, TypeError, OSError) as error:
            raise ConfigError(
                f"{str(source)!r} is not a scene set written by 'doremi-bt detector dataset': {error}"
            ) from None


SHARD_IMAGES = 2000  # random layouts (and loop frames) per part of a set


def shards(config: DatasetConfig, size: int = SHARD_IMAGES) -> list[DatasetConfig]:
    """The parts a set is rendered in: fixed sizes, so the set is the same however many
    processes render it."""
    parts = max(-(-config.scenes // size), -(-config.episode_frames // size), 1)
    out = []
    for shard in range(parts):
        scenes = min(size, max(config.scenes - shard * size, 0))
        frames = min(size, max(config.episode_frames - shard * size, 0))
        if scenes + frames:
            out.append(replace(config, scenes=scenes, episode_frames=frames, shard=shard))
    return out


def generate_scenes(
    config: DatasetConfig, world: str = "arm", workers: int = 1, shard_images: int = SHARD_IMAGES
) -> SceneSet:
    """Render a scene set with the generator registered for ``world``, in parts of
    ``shard_images`` on ``workers`` processes (deterministic in the seed, whatever ``workers``)."""
    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers={workers!r}; accepted: an integer >= 1")
    parts = shards(config, shard_images)
    if workers == 1 or len(parts) == 1:
        rendered = [_render_part(part, world) for part in parts]
    else:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(min(workers, len(parts))) as pool:
            rendered = pool.starmap(_render_part, [(part, world) for part in parts])
    whole = SceneSet.concatenate(rendered)
    whole.config = config
    return whole


def _render_part(config: DatasetConfig, world: str) -> SceneSet:
    from doremi_bt.registry import SCENE_SETS

    generator = SCENE_SETS.get(world)
    scenes: SceneSet = generator(config)
    return scenes
