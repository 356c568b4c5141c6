"""The humanoid world's scene sets: deterministic, balanced, labelled by the simulator, split apart."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

pytest.importorskip("torch")

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import DatasetConfig, SceneSet, generate_scenes
from robots import humanoid_predicates as predicates
from robots.humanoid_object_masks import MASK_OBJECTS, ROLES
from robots.humanoid_scene_questions import CAMERA_OF_KIND, KINDS
from robots.humanoid_scenes import RandomHumanoidScenes, generate_humanoid_scenes
from robots.humanoid_views import place_of_sentence
from trees.humanoid_planner import NO_OBSTACLE, NOT_ON_SIDE, STANDING

SIZE = 48


@pytest.fixture(scope="module")
def small_set() -> SceneSet:
    return generate_humanoid_scenes(DatasetConfig(scenes=9, image_size_px=SIZE, seed=3))


def test_same_config_gives_the_same_images_and_questions(small_set: SceneSet) -> None:
    again = generate_humanoid_scenes(DatasetConfig(scenes=9, image_size_px=SIZE, seed=3))
    assert np.array_equal(small_set.images, again.images)
    assert small_set.questions == again.questions


def test_shapes_and_arm_only_targets(small_set: SceneSet) -> None:
    assert small_set.images.shape == (9, SIZE, SIZE, 3) and small_set.images.dtype == np.uint8
    assert (small_set.masks == -1).all() and (small_set.supports == 0).all()
    assert small_set.object_masks is not None and small_set.object_masks.shape == (9, SIZE, SIZE)
    assert small_set.object_roles is not None and small_set.object_roles.shape == (9, len(MASK_OBJECTS))
    assert list(small_set.sources) == ["scene"] * 9
    assert {q.kind for q in small_set.questions} <= set(KINDS)
    # every image asks about one camera's kinds only (it is rendered from that camera), and a
    # place view about the one place it is aimed at
    for scene in range(9):
        cameras = {CAMERA_OF_KIND[q.kind] for q in small_set.questions if q.scene == scene}
        assert len(cameras) == 1
        places = {place_of_sentence(q.text) for q in small_set.questions if q.scene == scene}
        assert len(places) == 1 and (None in places) == (cameras != {"place"})


def test_each_image_is_balanced(small_set: SceneSet) -> None:
    for scene in range(9):
        labels = [q.label for q in small_set.questions if q.scene == scene]
        assert labels, f"scene {scene} has no question"
        yes, no = sum(labels), len(labels) - sum(labels)
        assert yes == no or (min(yes, no) == 0 and len(labels) == 1)


def test_questions_use_the_planners_sentences(small_set: SceneSet) -> None:
    course = {NO_OBSTACLE, *NOT_ON_SIDE}
    course_sides = {s.replace(" not", "") for s in NOT_ON_SIDE}
    for q in small_set.questions:
        if q.kind.startswith("obstacle-avoidance"):
            assert q.text in course or q.text.replace(" not", "") in course_sides
        elif q.kind == "move-box:on_table":
            assert q.text in ("The box is on the gray table", "The box is on the sofa")
        elif q.kind.endswith(":holding"):
            assert q.text.startswith("The robot is holding the ")


@pytest.mark.parametrize("task", ["move-box", "prepare-food", "obstacle-avoidance"])
def test_the_sets_ask_every_sentence_a_scene_description_states(task: str) -> None:
    """Inner Monologue describes the scene with ``describable_constraints``: a detector trained on
    the sets must know each of those sentences, in any layout of the task."""
    from doremi_bt.runner import make_task
    from robots.humanoid_scene_questions import kind_of, set_sentences

    for seed in (0, 7):
        world = make_task(task, {}).make_world(np.random.default_rng(seed))
        try:
            world.reset(np.random.default_rng(seed))
            objects = [o for o in world.object_names()]
            asked = {text for _, text in set_sentences(task, objects)} | {STANDING}
            for constraint in world.describable_constraints():
                assert constraint.text in asked, (task, constraint.text)
                assert kind_of(task, constraint.text) is not None
        finally:
            world.close()


def test_named_receptacles_look_their_own() -> None:
    from robots.humanoid_config import PLACE_LOOKS
    from robots.humanoid_scene_questions import RECEPTACLES

    named = [place for places in RECEPTACLES.values() for place in places]
    assert set(named) <= set(PLACE_LOOKS)
    assert len({PLACE_LOOKS[place] for place in named}) == len(named)


def test_labels_agree_with_the_simulator_state() -> None:
    """Labels checked against the predicates, on the poses as each image was rendered."""
    config = DatasetConfig(scenes=12, image_size_px=SIZE, seed=5)
    scenes = RandomHumanoidScenes(config)
    try:
        for index in range(config.scenes):
            frame = scenes.render(index)
            world = scenes.world
            for q in frame.questions:
                if q.text == NO_OBSTACLE:
                    assert q.label == predicates.path_clear(world)
                elif q.text in NOT_ON_SIDE:
                    side = q.text.rsplit(" ", 1)[1]
                    assert q.label == (predicates.obstacle_side(world) != side)
                elif q.text.startswith("The obstacle is on the "):
                    side = q.text.rsplit(" ", 1)[1]
                    assert q.label == (predicates.obstacle_side(world) == side)
                elif q.text.startswith("The robot is holding the "):
                    assert q.label == (world.held_object() == q.text.rsplit(" ", 1)[1])
                elif q.text == STANDING:
                    assert q.label == predicates.standing(world)
                else:
                    obj, table = q.text.removeprefix("The ").split(" is on the ")
                    assert q.label == predicates.on(world, obj, table)
    finally:
        scenes.close()


def test_loads_are_also_carried_out_on_the_floor_far_from_every_table() -> None:
    """ "Holding" must be read from the load, not from a table behind it: some layouts that hold
    something stand the robot between places, and others face a table."""
    from robots.humanoid_scenes import LAYOUT_PLACES

    config = DatasetConfig(scenes=90, image_size_px=SIZE, seed=2)
    scenes = RandomHumanoidScenes(config)
    nearest_table_m = []
    try:
        for index in range(config.scenes):
            scenes.render(index)
            if scenes.world.held_object() is not None:
                xy = scenes.world.torso_position()[:2]
                nearest_table_m.append(
                    min(float(np.linalg.norm(xy - np.array(at))) for _, at in LAYOUT_PLACES)
                )
    finally:
        scenes.close()
    assert any(d > 5.0 for d in nearest_table_m) and any(d < 2.5 for d in nearest_table_m), nearest_table_m


def test_hard_negatives_and_both_answers_appear() -> None:
    scene_set = generate_humanoid_scenes(DatasetConfig(scenes=30, image_size_px=SIZE, seed=1))
    counts = Counter((q.kind.split(":")[1], q.label) for q in scene_set.questions)
    for what in ("obstacle", "holding", "on_table"):
        assert counts[(what, True)] and counts[(what, False)], counts
    assert sum(q.hard and not q.label for q in scene_set.questions) >= 5


def test_splits_are_disjoint() -> None:
    train = generate_humanoid_scenes(DatasetConfig(scenes=3, image_size_px=SIZE, seed=0, split="train"))
    heldout = generate_humanoid_scenes(DatasetConfig(scenes=3, image_size_px=SIZE, seed=0, split="heldout"))
    for image in heldout.images:
        assert not any(np.array_equal(image, other) for other in train.images)


def test_object_targets_agree_with_the_answers_and_survive_saving(tmp_path) -> None:
    scene_set = generate_humanoid_scenes(DatasetConfig(scenes=36, image_size_px=64, seed=4))
    assert scene_set.object_masks is not None and scene_set.object_roles is not None
    checked = 0
    for q in scene_set.questions:
        mask, roles = scene_set.object_masks[q.scene], scene_set.object_roles[q.scene]
        if q.kind.endswith(":holding") and q.label:
            name = q.text.removeprefix("The robot is holding the ")
            assert roles[MASK_OBJECTS.index(name)] == ROLES.index("held")
            assert (mask == MASK_OBJECTS.index(name)).sum() > 20  # the hands view shows the load
            checked += 1
        elif q.kind.endswith(":on_table"):
            name, place = q.text.removeprefix("The ").split(" is on the ")
            assert (roles[MASK_OBJECTS.index(name)] == ROLES.index(place)) == q.label
            checked += 1
    assert checked >= 10
    for mask, roles in zip(scene_set.object_masks, scene_set.object_roles, strict=True):
        shown = set(np.unique(mask[mask >= 0]).tolist())
        assert shown == set(np.flatnonzero(roles >= 0).tolist())  # a role for each shown object only
    assert (
        scene_set.object_masks[[q.scene for q in scene_set.questions if "obstacle" in q.text]] == -1
    ).all()
    again = SceneSet.load(scene_set.save(tmp_path / "set.npz"))
    assert np.array_equal(again.object_masks, scene_set.object_masks)  # type: ignore[arg-type]
    assert np.array_equal(again.object_roles, scene_set.object_roles)  # type: ignore[arg-type]
    part = again.take([3, 1], [])
    assert np.array_equal(part.object_masks, scene_set.object_masks[[3, 1]])  # type: ignore[arg-type]
    both = SceneSet.concatenate([again, part])
    assert both.object_roles is not None and len(both.object_roles) == 38


def test_episode_frames_come_from_running_episodes() -> None:
    scene_set = generate_humanoid_scenes(
        DatasetConfig(scenes=0, episode_frames=4, image_size_px=SIZE, seed=2)
    )
    assert list(scene_set.sources) == ["episode"] * 4
    assert len({q.scene for q in scene_set.questions}) == 4
    assert all(q.kind in KINDS for q in scene_set.questions)


def test_bad_palette_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="palette"):
        generate_humanoid_scenes(DatasetConfig(scenes=1, palette="mixed"))


def test_reachable_through_generate_scenes() -> None:
    """Through the installed ``doremi_bt.scene_sets`` entry point (pyproject.toml)."""
    from doremi_bt.registry import SCENE_SETS

    assert SCENE_SETS.get("humanoid") is generate_humanoid_scenes
    scene_set = generate_scenes(DatasetConfig(scenes=2, image_size_px=SIZE, seed=4), world="humanoid")
    assert len(scene_set.images) == 2


def test_the_dataset_command_renders_a_humanoid_set(tmp_path, capsys) -> None:
    from doremi_bt.cli import main

    out = tmp_path / "humanoid.npz"
    argv = ["detector", "dataset", "--world", "humanoid", "--scenes", "3", "--episode-frames", "0"]
    assert main([*argv, "--image-size-px", "32", "--out", str(out)]) == 0  # palette named by default
    assert SceneSet.load(out).images.shape == (3, 32, 32, 3)
    assert main(["detector", "dataset", "--world", "moon", "--out", str(tmp_path / "x.npz")]) == 2
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "unknown scene-set generator 'moon'" in error and "humanoid" in error
    assert not (tmp_path / "x.npz").exists()
