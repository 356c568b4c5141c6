"""Scene sets that teach relations rather than colour pairs: random colours far from every named
one, held-out sets in colours training never shows and from a moved camera, colour words whose
embeddings come from their colours, and colour-free stage-1 and query targets."""

from __future__ import annotations

import re

import numpy as np
import pytest

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.colours import (
    MIN_DISTANCE_FROM_NAMED,
    NAMED_COLOURS,
    UNSEEN_COLOURS,
    colour_rgb,
    far_from_named,
    random_training_colours,
)
from doremi_bt.vlm.dataset import COLORS, DatasetConfig, SceneSet, generate_scenes, shards

torch = pytest.importorskip("torch")
WORDS = re.compile(r"\b(" + "|".join(NAMED_COLOURS) + r")\b")


def test_random_training_colours_keep_away_from_every_named_colour() -> None:
    colours = np.concatenate([random_training_colours(5, np.random.default_rng(s)) for s in range(40)])
    named = np.array(list(NAMED_COLOURS.values()))
    distances = np.linalg.norm(colours[:, None] - named[None], axis=-1)
    assert distances.min() >= MIN_DISTANCE_FROM_NAMED
    assert not far_from_named(np.array(NAMED_COLOURS["orange"]) + 0.05)
    assert colours.std(0).min() > 0.15  # spread over the cube, not one corner


def test_a_mixed_set_draws_half_its_images_in_random_colours_and_still_names_the_slots() -> None:
    scenes = generate_scenes(DatasetConfig(scenes=24, image_size_px=32, seed=1, palette="mixed"))
    assert set(scenes.palettes) == {"named", "random"}
    named = np.stack([NAMED_COLOURS[c] for c in COLORS])
    for image, palette in enumerate(scenes.palettes):
        rgb = scenes.block_rgb[image]
        if palette == "named":
            np.testing.assert_allclose(rgb, named, atol=1e-6)
        else:
            assert all(far_from_named(c) for c in rgb)
    words = {w for q in scenes.questions for w in WORDS.findall(q.text.lower())}
    assert words <= set(COLORS)  # the questions name slots; training reads their drawn colours


def test_unseen_palette_names_the_colours_drawn_and_is_refused_for_training(tmp_path: object) -> None:
    scenes = generate_scenes(
        DatasetConfig(
            scenes=12, episode_frames=4, image_size_px=32, seed=2, split="heldout", palette="unseen"
        )
    )
    assert set(scenes.palettes) == {"unseen"}
    unseen_asked = 0
    for question in scenes.questions:
        drawn = scenes.block_rgb[question.scene]
        for word in WORDS.findall(question.text.lower()):
            assert np.isclose(drawn, NAMED_COLOURS[word], atol=1e-6).all(1).any(), question.text
            unseen_asked += word in UNSEEN_COLOURS
    assert unseen_asked > 10
    with pytest.raises(ConfigError, match="heldout split"):
        DatasetConfig(palette="unseen")
    with pytest.raises(ConfigError, match="palette="):
        DatasetConfig(palette="sepia")
    with pytest.raises(ConfigError, match="camera_jitter="):
        DatasetConfig(camera_jitter=1.5)


def test_a_moved_camera_stays_within_three_degrees_and_two_centimetres() -> None:
    from robots.arm_config import CAMERA_EYE_M, CAMERA_TARGET_M
    from robots.arm_scene_looks import place_camera
    from robots.arm_world import ArmWorld, ArmWorldConfig

    nominal = np.subtract(CAMERA_TARGET_M, CAMERA_EYE_M)
    with ArmWorld(ArmWorldConfig(block_colors=("red", "blue"), camera_size_px=32)) as world:
        world.reset(np.random.default_rng(0))
        still = world.render_rgb().copy()
        rng = np.random.default_rng(5)
        for _ in range(20):
            assert place_camera(world, 1.0, rng)
            camera = world._camera
            assert np.abs(np.subtract(camera.eye_m, CAMERA_EYE_M)).max() <= 0.02
            view = np.subtract(camera.target_m, camera.eye_m)
            cosine = view @ nominal / np.linalg.norm(view) / np.linalg.norm(nominal)
            assert np.degrees(np.arccos(min(cosine, 1.0))) <= 3.0 * np.sqrt(2) + 1e-6
        assert not np.array_equal(world.render_rgb(), still)
        assert not place_camera(world, 0.0, rng)
        np.testing.assert_array_equal(world.render_rgb(), still)


def test_a_set_is_the_same_however_many_processes_render_it() -> None:
    config = DatasetConfig(scenes=5, episode_frames=0, image_size_px=16, seed=4, camera_jitter=0.5)
    parts = shards(config, size=2)
    assert [p.scenes for p in parts] == [2, 2, 1] and [p.shard for p in parts] == [0, 1, 2]
    alone = generate_scenes(config, workers=1, shard_images=2)
    together = generate_scenes(config, workers=2, shard_images=2)
    np.testing.assert_array_equal(alone.images, together.images)
    np.testing.assert_array_equal(alone.jittered, together.jittered)
    assert [q.text for q in alone.questions] == [q.text for q in together.questions]
    assert alone.config == config
    with pytest.raises(ConfigError, match="workers="):
        generate_scenes(config, workers=0)


def test_sets_written_before_palettes_load_as_named_colours_from_a_fixed_camera(tmp_path: object) -> None:
    from pathlib import Path

    scenes = generate_scenes(DatasetConfig(scenes=2, image_size_px=16))
    path = scenes.save(Path(str(tmp_path)) / "set.npz")
    with np.load(path) as data:
        old = {k: data[k] for k in data.files if k not in ("block_rgb", "jittered", "palettes")}
    np.savez_compressed(path, **old)
    loaded = SceneSet.load(path)
    assert list(loaded.palettes) == ["named", "named"] and not loaded.jittered.any()
    np.testing.assert_allclose(loaded.block_rgb[1, COLORS.index("red")], NAMED_COLOURS["red"])


def test_colour_free_targets_say_role_and_order_without_naming_colours() -> None:
    from doremi_bt.vlm.dataset import SUPPORT_CLASSES
    from doremi_bt.vlm.question_stages import left_to_right_slots
    from doremi_bt.vlm.vision_stage import ROLES, role_targets

    supports = torch.tensor(
        [[SUPPORT_CLASSES.index(c) for c in ("absent", "held", "table", "fixture", "green")]]
    )
    role, below = role_targets(supports)
    assert role.tolist() == [
        [-100, ROLES.index("held"), ROLES.index("table"), ROLES.index("fixture"), ROLES.index("block")]
    ]
    assert below.tolist() == [[-1, -1, -1, -1, COLORS.index("green")]]
    masks = np.full((1, 8, 8), -1, dtype=np.int8)
    masks[0, 2, 6] = 0  # slot 0 on the right
    masks[0, 4, 1] = 3  # slot 3 on the left
    masks[0, 5, 3] = 5  # the fixture is not a block
    assert left_to_right_slots(masks).tolist() == [[3, 0, -1, -1, -1]]


@pytest.mark.parametrize("question_conditioned", [False, True], ids=["blip2", "instructblip"])
def test_saved_colour_words_answer_as_in_training_and_ground_every_lexicon_colour(
    tmp_path: object, question_conditioned: bool
) -> None:
    from pathlib import Path

    from doremi_bt.plan import Constraint
    from doremi_bt.vlm import colour_words
    from doremi_bt.vlm.detector import Blip2Detector
    from doremi_bt.vlm.model import SmallBlip2Spec, build_small_blip2, save_small_blip2

    spec = SmallBlip2Spec(
        image_size_px=32, patch_size_px=8, vision_hidden=32, qformer_hidden=32, text_hidden=32
    )
    model, tokenizer, processor = build_small_blip2(spec, seed=0, question_conditioned=question_conditioned)
    embedding = colour_words.install(model, tokenizer, seed=0)
    readers = [model.language_model] + ([model.qformer] if question_conditioned else [])
    assert all(isinstance(r.get_input_embeddings(), colour_words.ColourWordEmbedding) for r in readers)
    ids = torch.tensor([tokenizer.convert_tokens_to_ids(["red", "orange", "block"])])
    lexicon = embedding(ids)
    other = torch.tensor([[[0.1, 0.9, 0.9]] * len(COLORS)])
    with colour_words.slot_colours(model, other):
        drawn = embedding(ids)
    assert not torch.allclose(drawn[0, 0], lexicon[0, 0])  # a slot word means the colour drawn
    torch.testing.assert_close(drawn[0, 1:], lexicon[0, 1:])  # other words keep their meaning
    frame = np.random.default_rng(0).integers(0, 255, size=(32, 32, 3), dtype=np.uint8)
    asked = [
        Constraint("the orange block is on the red block"),
        Constraint("the robot is holding cyan block"),
    ]
    folder = Path(str(tmp_path)) / "m"
    with colour_words.plain_embeddings(model):
        save_small_blip2(model, tokenizer, processor, folder)
        saved = Blip2Detector(folder).detect(frame, asked)
    assert isinstance(model.language_model.get_input_embeddings(), colour_words.ColourWordEmbedding)
    loaded = Blip2Detector(folder)
    np.testing.assert_allclose(loaded.detect(frame, asked), saved, atol=1e-6)
    lexicon_ids = torch.tensor([tokenizer.convert_tokens_to_ids(list(NAMED_COLOURS))])
    loaded_readers = [loaded.model.language_model] + ([loaded.model.qformer] if question_conditioned else [])
    for reader, saved_reader in zip(readers, loaded_readers, strict=True):
        # the Q-Former's colour words too: the colours' rows, not rows learned per word
        table = saved_reader.get_input_embeddings().weight
        torch.testing.assert_close(table[lexicon_ids[0]], reader.get_input_embeddings()(lexicon_ids)[0])
    colour_words.save_state(model, folder)
    fresh, _, _ = build_small_blip2(spec, seed=1, question_conditioned=question_conditioned)
    colour_words.install(fresh, tokenizer, seed=1)
    assert colour_words.load_state(fresh, folder)
    restored_readers = [fresh.language_model] + ([fresh.qformer] if question_conditioned else [])
    for reader, restored in zip(readers, restored_readers, strict=True):
        torch.testing.assert_close(
            restored.get_input_embeddings().net.state_dict(), reader.get_input_embeddings().net.state_dict()
        )


def test_eval_rows_for_unseen_colours_and_a_moved_camera() -> None:
    from doremi_bt.vlm.evaluate import summarise

    unseen = generate_scenes(
        DatasetConfig(scenes=6, image_size_px=16, seed=0, split="heldout", palette="unseen")
    )
    moved = generate_scenes(
        DatasetConfig(scenes=6, image_size_px=16, seed=0, split="heldout", camera_jitter=1.0)
    )
    both = SceneSet.concatenate([unseen, moved])
    result = summarise(both, [1.0] * len(both.questions))
    groups = result.by_group
    asked_unseen = sum(any(w in q.text.lower().split() for w in UNSEEN_COLOURS) for q in both.questions)
    assert groups["unseen colours"].total == asked_unseen > 0
    assert groups["camera jitter"].total == len(moved.questions)
    assert groups["palette=unseen"].total == len(unseen.questions)
    assert groups["camera jitter"].fn == 0 and groups["camera jitter"].tp == sum(
        q.label for q in moved.questions
    )


def test_vlm_picks_the_bundled_folder_whose_words_the_task_uses(tmp_path: object) -> None:
    from doremi_bt.runner import make_task
    from doremi_bt.vlm import bundled

    assert (
        bundled.folder_for(make_task("stack", {"order": "purple,red,cyan,orange"})) == bundled.BUNDLED_WEIGHTS
    )
    assert "box" not in bundled.vocabulary(bundled.BUNDLED_WEIGHTS)
    for humanoid_task in ("move-box", "obstacle-avoidance", "prepare-food"):  # by world, not by words
        assert bundled.folder_for(make_task(humanoid_task, {})) == bundled.HUMANOID_WEIGHTS
    assert "purple" in bundled.vocabulary(bundled.HUMANOID_WEIGHTS)  # yet a purple stack is the arm's
    assert bundled.folder_for(make_task("stack", {"order": "purple,red"})) == bundled.BUNDLED_WEIGHTS
    assert bundled._split_finetuned("threshold=0.6,finetuned=0") == (False, "threshold=0.6")
    assert bundled._split_finetuned("") == (None, "")
    with pytest.raises(ConfigError, match="no fine-tuned adapter for the task 'stack'"):
        bundled.make_bundled_detector("finetuned=1", task=make_task("stack", {}))
    with pytest.raises(ConfigError, match="finetuned=0 or finetuned=1"):
        bundled._split_finetuned("finetuned=yes")


def test_the_lower_pairs_of_a_tower_are_a_row_of_their_own_whatever_the_words() -> None:
    from doremi_bt.vlm.dataset import SUPPORT_CLASSES, Question
    from doremi_bt.vlm.evaluate import UNDER_ANOTHER_BLOCK, summarise

    # one image, twice: green on the table, blue on green, yellow on blue (brown and red absent)
    supports = np.array([SUPPORT_CLASSES.index(s) for s in ("absent", "absent", "table", "green", "blue")])
    named_rgb = np.stack([colour_rgb(c) for c in COLORS])
    renamed = {"blue": "orange", "green": "cyan", "yellow": "pink"}  # an "unseen" look of the same slots
    unseen_rgb = np.stack([colour_rgb(renamed.get(c, c)) for c in COLORS])
    asked = {  # question (in slot words) -> whether a block rests on its upper block
        "the blue block is on the green block": True,
        "The blue block is on the yellow block.": True,
        "the yellow block is on the blue block": False,
        "the green block is on the table": False,
    }
    questions = []
    for scene, words in ((0, {}), (1, renamed)):
        for text in asked:
            worded = " ".join(words.get(w, w) for w in text.split(" "))
            questions.append(Question(scene, worded, "blue block is on the green" in text, "on", False))
    scenes = SceneSet(
        np.zeros((2, 16, 16, 3), np.uint8),
        np.full((2, 16, 16), -1, np.int8),
        np.stack([supports, supports]),
        questions,
        DatasetConfig(scenes=2, image_size_px=16, split="heldout"),
        np.array(["scene", "scene"]),
        np.stack([named_rgb, unseen_rgb]).astype(np.float32),
        np.zeros(2, bool),
        np.array(["named", "unseen"]),
    )
    row = summarise(scenes, [1.0] * len(questions)).by_group[UNDER_ANOTHER_BLOCK]
    assert row.total == 2 * sum(asked.values())
    assert (row.tp, row.fp) == (2, 2)  # "blue on green" holds on both images, "blue on yellow" on neither
