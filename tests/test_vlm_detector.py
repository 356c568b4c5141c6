"""The BLIP-2 detector on tiny models saved to a temporary folder: loading, batching, yes/no scoring,
bad folders, and a few training steps through the real pipeline."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

torch = pytest.importorskip("torch")

from doremi_bt.detector import Verdict, to_verdicts  # noqa: E402
from doremi_bt.errors import ConfigError, DetectorError  # noqa: E402
from doremi_bt.plan import Constraint  # noqa: E402
from doremi_bt.vlm.dataset import HELDOUT_ON_PAIRS, DatasetConfig, SceneSet, generate_scenes  # noqa: E402
from doremi_bt.vlm.detector import (  # noqa: E402
    BUNDLED_WEIGHTS,
    Blip2Detector,
    DetectorOptions,
    make_blip2_detector,
    score_questions,
)
from doremi_bt.vlm.evaluate import Confusion, summarise  # noqa: E402
from doremi_bt.vlm.model import SmallBlip2Spec, build_small_blip2, save_small_blip2  # noqa: E402
from doremi_bt.vlm.pixels import needs_processor, shifted_views  # noqa: E402
from doremi_bt.vlm.prompt import answer_token_ids, encode_questions, question_for  # noqa: E402

TINY = SmallBlip2Spec(
    image_size_px=32,
    patch_size_px=16,
    vision_hidden=32,
    vision_layers=1,
    qformer_hidden=32,
    qformer_layers=1,
    num_query_tokens=4,
    text_hidden=32,
    text_layers=1,
    heads=2,
)
CONSTRAINTS = (
    Constraint("The robot is holding red block"),
    Constraint("the red block is on the brown block"),
    Constraint("the green block is in the fixture"),
)


@pytest.fixture(scope="module")
def tiny_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model, tokenizer, processor = build_small_blip2(TINY, seed=3)
    return save_small_blip2(model, tokenizer, processor, tmp_path_factory.mktemp("tiny-blip2"))


def _image(seed: int, size: int = 32) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(size, size, 3), dtype=np.uint8)


def test_question_is_the_papers_form() -> None:
    assert question_for("The robot is holding red block") == (
        "Question: Is the robot is holding red block satisfied? Answer:"
    )


def test_every_row_holds_exactly_the_query_tokens_and_is_left_padded(tiny_folder: Path) -> None:
    detector = Blip2Detector(tiny_folder)
    texts = [question_for(c.text) for c in CONSTRAINTS]
    ids, mask = encode_questions(detector.tokenizer, texts, 4, detector.image_token_id, detector.pad_token_id)
    for row, row_mask in zip(ids, mask, strict=True):
        assert row.count(detector.image_token_id) == 4
        first = row_mask.index(1)
        assert row[first : first + 4] == [detector.image_token_id] * 4
        assert row_mask[-1] == 1  # the next-token logits sit in the last position of every row
    assert len({len(row) for row in ids}) == 1


def test_loads_from_folder_and_scores_all_constraints_in_one_pass(tiny_folder: Path) -> None:
    detector = Blip2Detector(tiny_folder)
    calls = {"vision": 0, "language": 0}
    detector.model.vision_model.register_forward_hook(
        lambda *_: calls.__setitem__("vision", calls["vision"] + 1)
    )
    detector.model.language_model.register_forward_hook(
        lambda *_: calls.__setitem__("language", calls["language"] + 1)
    )
    answers = detector.detect(_image(0), CONSTRAINTS)
    assert calls == {"vision": 1, "language": 1}
    assert len(answers) == 3 and all(0.0 < p < 1.0 for p in answers)
    assert len(to_verdicts(answers, CONSTRAINTS)) == 3


def test_batched_answers_equal_one_at_a_time_and_the_plain_forward(tiny_folder: Path) -> None:
    detector = Blip2Detector(tiny_folder)
    image = _image(1)
    batched = detector.detect(image, CONSTRAINTS)
    single = [detector.detect(image, [c])[0] for c in CONSTRAINTS]
    np.testing.assert_allclose(batched, single, atol=1e-5)
    # The library's own forward with pixel_values, one question at a time, gives the same Yes/No odds.
    yes, no = answer_token_ids(detector.tokenizer)
    for constraint, expected in zip(CONSTRAINTS, batched, strict=True):
        ids, mask = encode_questions(
            detector.tokenizer, [question_for(constraint.text)], 4, detector.image_token_id, 0
        )
        with torch.no_grad():
            logits = detector.model(
                pixel_values=detector.pixel_values([image]),
                input_ids=torch.tensor(ids),
                attention_mask=torch.tensor(mask),
            ).logits[0, -1]
        log_odds = torch.logsumexp(logits[yes], 0) - torch.logsumexp(logits[no], 0)
        assert float(torch.sigmoid(log_odds)) == pytest.approx(expected, abs=1e-5)


def test_frames_at_the_processors_size_skip_it_with_the_same_values(tiny_folder: Path) -> None:
    detector = Blip2Detector(tiny_folder)
    processor = detector.image_processor
    at_size, other_size = _image(4), _image(4, size=48)
    assert not needs_processor([at_size], processor)
    assert needs_processor([other_size], processor) and needs_processor(
        [at_size.astype(np.float32)], processor
    )
    for frame in (at_size, other_size):
        expected = processor(images=[frame], return_tensors="pt")["pixel_values"]
        torch.testing.assert_close(detector.pixel_values([frame]), expected)
        assert detector.pixel_values([frame]).shape == (1, 3, 32, 32)


def test_two_views_move_the_frame_both_ways_along_the_diagonal() -> None:
    frame = torch.zeros((1, 3, 16, 16))
    frame[0, :, 8, 5] = 1.0
    frame[0, :, 15, :] = 0.5  # the bottom row: repeated where the frame moves up
    assert shifted_views(frame, 1) is frame
    views = shifted_views(frame, 2)
    assert views.shape == (2, 3, 16, 16)
    assert [tuple(torch.argwhere(view[0] == 1.0)[0].tolist()) for view in views] == [(10, 7), (6, 3)]
    assert torch.all(views[1, :, 13:, :] == 0.5) and torch.all(views[0, :, 15, :] == 0.0)
    with pytest.raises(ValueError, match="accepted: 1 or 2"):
        shifted_views(frame, 3)


def test_two_views_average_the_image_features_before_one_language_pass(tiny_folder: Path) -> None:
    one, two = (Blip2Detector(tiny_folder, DetectorOptions(views=n)) for n in (1, 2))
    image = _image(6)
    questions = [question_for(c.text) for c in CONSTRAINTS]
    ids, mask = encode_questions(one.tokenizer, questions, 4, one.image_token_id, one.pad_token_id)
    moved = shifted_views(one.pixel_values([image]), 2)
    with torch.no_grad():
        both = one.model.get_image_features(pixel_values=moved, return_dict=True)
        features = type(both)(
            pooler_output=both.pooler_output.mean(0, keepdim=True), vision_outputs=None, qformer_outputs=None
        )
        log_odds = score_questions(
            one.model,
            features,
            torch.zeros(3, dtype=torch.long),
            torch.tensor(ids),
            torch.tensor(mask),
            one.yes_ids,
            one.no_ids,
        )
    np.testing.assert_allclose(two.probabilities(image, questions), torch.sigmoid(log_odds), atol=1e-6)
    assert not np.allclose(two.probabilities(image, questions), one.probabilities(image, questions))
    assert DetectorOptions.parse("views=2").views == 2
    with pytest.raises(ConfigError, match="views=3; accepted: 1 or 2"):
        DetectorOptions(views=3)


def test_probability_follows_the_yes_and_no_logits(tiny_folder: Path) -> None:
    detector = Blip2Detector(tiny_folder)
    yes, no = answer_token_ids(detector.tokenizer)
    head = detector.model.language_model.lm_head

    def push(column: int):
        def hook(_module, _inputs, output):
            output = output.clone()
            output[..., column] += 20.0
            return output

        return head.register_forward_hook(hook)

    handle = push(yes[0])
    assert min(detector.detect(_image(2), CONSTRAINTS)) > 0.99
    handle.remove()
    handle = push(no[0])
    assert max(detector.detect(_image(2), CONSTRAINTS)) < 0.01
    handle.remove()


def test_threshold_turns_probabilities_into_verdicts(tiny_folder: Path) -> None:
    detector = make_blip2_detector(f"{tiny_folder},threshold=0.01,dtype=float32")
    verdicts = detector.detect(_image(3), CONSTRAINTS)
    assert all(isinstance(v, Verdict) and v.satisfied and v.probability is not None for v in verdicts)
    strict = make_blip2_detector(f"{tiny_folder},threshold=0.99")
    assert not any(v.satisfied for v in strict.detect(_image(3), CONSTRAINTS))


def test_a_camera_of_another_size_than_the_model_reads_is_refused(tiny_folder: Path) -> None:
    from types import SimpleNamespace as World  # what the check reads of a simulated world

    reads = TINY.image_size_px
    seen = make_blip2_detector(str(tiny_folder), world=World(config=World(camera_size_px=reads)))
    assert seen.detect(_image(3), CONSTRAINTS)
    with pytest.raises(
        ConfigError, match=rf"reads {reads}-px frames but the camera renders 128 px.*px {reads}"
    ):
        make_blip2_detector(str(tiny_folder), world=World(config=World(camera_size_px=128)))
    assert make_blip2_detector(str(tiny_folder), world=World()) is not None  # no camera size: unchecked


def test_bad_options_name_what_is_accepted() -> None:
    with pytest.raises(ConfigError, match="accepted"):
        DetectorOptions.parse("colour=red")
    with pytest.raises(ConfigError, match="float16"):
        DetectorOptions(dtype="int8")
    with pytest.raises(DetectorError, match="needs a checkpoint folder"):
        make_blip2_detector("")


def test_missing_model_folder_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DetectorError, match=r"does not exist.*BLIP-2"):
        Blip2Detector(tmp_path / "no-such-model")
    with pytest.raises(DetectorError, match="lacks"):
        Blip2Detector(tmp_path)


def test_corrupted_config_is_a_clear_error(tiny_folder: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    broken.mkdir()
    for item in tiny_folder.iterdir():
        (broken / item.name).write_bytes(item.read_bytes())
    (broken / "config.json").write_text('{"model_type": "blip-2", "vision_config": ', encoding="utf-8")
    with pytest.raises(DetectorError, match="not valid JSON"):
        Blip2Detector(broken)
    (broken / "config.json").write_text(json.dumps({"model_type": "bert"}), encoding="utf-8")
    with pytest.raises(DetectorError, match="model_type 'bert'"):
        Blip2Detector(broken)
    config = json.loads((tiny_folder / "config.json").read_text(encoding="utf-8"))
    config["vision_config"]["hidden_size"] = 48  # the weights no longer fit the config
    (broken / "config.json").write_text(json.dumps(config), encoding="utf-8")
    with pytest.raises(DetectorError, match="cannot load"):
        Blip2Detector(broken)


def test_confusion_counts_positive_as_the_constraint_holding() -> None:
    counts = Confusion.from_predictions([True, True, False, False, True], [True, False, True, False, True])
    assert (counts.tp, counts.fn, counts.fp, counts.tn) == (2, 1, 1, 1)
    assert counts.accuracy == pytest.approx(0.6)


@pytest.fixture(scope="module")
def tiny_scenes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("scenes")
    train = generate_scenes(DatasetConfig(scenes=12, image_size_px=32, seed=0, split="train"))
    heldout = generate_scenes(DatasetConfig(scenes=6, image_size_px=32, seed=0, split="heldout"))
    return train.save(folder / "train.npz"), heldout.save(folder / "heldout.npz")


def test_scene_sets_are_balanced_labelled_and_keep_heldout_pairs_out_of_training(
    tiny_scenes: tuple[Path, Path],
) -> None:
    train = SceneSet.load(tiny_scenes[0])
    assert train.images.shape == (12, 32, 32, 3) and train.images.std() > 10
    labels = [q.label for q in train.questions]
    assert abs(sum(labels) - (len(labels) - sum(labels))) <= 12  # at most one unmatched per scene
    assert any(q.hard for q in train.questions)
    for question in train.questions:
        for top, bottom in HELDOUT_ON_PAIRS:
            assert f"the {top} block is on the {bottom} block" not in question.text.lower()
    again = generate_scenes(DatasetConfig(scenes=12, image_size_px=32, seed=0, split="train"))
    np.testing.assert_array_equal(again.images, train.images)
    assert [q.text for q in again.questions] == [q.text for q in train.questions]


def test_episode_frames_are_loop_images_labelled_by_the_oracle(tmp_path: Path) -> None:
    from doremi_bt.facts import parse_fact

    config = DatasetConfig(scenes=2, episode_frames=12, image_size_px=32, seed=3, split="train")
    frames = generate_scenes(config)
    assert list(frames.sources) == ["scene"] * 2 + ["episode"] * 12
    assert frames.images.shape == (14, 32, 32, 3) and frames.images[2:].std() > 10
    scenes_with_questions = {q.scene for q in frames.questions}
    assert scenes_with_questions == set(range(14))
    # every question parses into a fact the oracle judges; both answers occur among the frames
    episode_questions = [q for q in frames.questions if q.scene >= 2]
    assert all(parse_fact(q.text) is not None for q in episode_questions)
    assert {q.label for q in episode_questions} == {True, False}
    assert {q.kind for q in episode_questions} >= {"holding", "on_table"}
    loaded = SceneSet.load(frames.save(tmp_path / "frames.npz"))
    assert loaded.source_of(5) == "episode" and loaded.source_of(0) == "scene"
    again = generate_scenes(config)
    np.testing.assert_array_equal(again.images, frames.images)
    assert [q.label for q in again.questions] == [q.label for q in frames.questions]


def test_dataset_config_rejects_an_empty_set() -> None:
    with pytest.raises(ConfigError, match="both are 0"):
        DatasetConfig(scenes=0, episode_frames=0)
    with pytest.raises(ConfigError, match="episode_frames"):
        DatasetConfig(episode_frames=-1)


def test_shift_augmentation_moves_each_image_with_its_mask() -> None:
    from doremi_bt.vlm.vision_stage import shifted

    rng = np.random.default_rng(0)
    masks = rng.integers(-1, 6, size=(16, 24, 24)).astype(np.int8)
    images = np.repeat((masks.astype(np.int16) + 1)[..., None] * 30, 3, axis=-1).astype(np.uint8)
    moved_images, moved_masks = shifted(images, masks, 2, np.random.default_rng(1))
    inside = moved_masks >= 0
    assert inside.any()
    np.testing.assert_array_equal(moved_images[..., 0][inside], (moved_masks[inside].astype(int) + 1) * 30)
    for original, moved in zip(masks, moved_masks, strict=True):
        offsets = [
            (dy, dx)
            for dy in range(-2, 3)
            for dx in range(-2, 3)
            if np.array_equal(moved[2:-2, 2:-2], original[2 + dy : 22 + dy, 2 + dx : 22 + dx])
        ]
        assert offsets, "a shifted mask is not the original moved by at most 2 px"
    assert not np.array_equal(moved_masks, masks)
    same_images, same_masks = shifted(images, masks, 0, np.random.default_rng(1))
    assert same_images is images and same_masks is masks


def test_several_scene_sets_train_as_one(tiny_scenes: tuple[Path, Path], tmp_path: Path) -> None:
    train, heldout = (SceneSet.load(path) for path in tiny_scenes)
    both = SceneSet.load_many(f"{tiny_scenes[0]}, {tiny_scenes[1]}")
    assert len(both.images) == len(train.images) + len(heldout.images) == len(both.supports)
    np.testing.assert_array_equal(both.images[len(train.images) :], heldout.images)
    moved = both.questions[len(train.questions) :]
    assert [(q.scene - len(train.images), q.text, q.label) for q in moved] == [
        (q.scene, q.text, q.label) for q in heldout.questions
    ]
    small = generate_scenes(DatasetConfig(scenes=1, image_size_px=16)).save(tmp_path / "small.npz")
    with pytest.raises(ConfigError, match="different image sizes"):
        SceneSet.load_many(f"{tiny_scenes[0]},{small}")
    with pytest.raises(ConfigError, match="comma-separated"):
        SceneSet.load_many(" , ")


def test_scene_set_load_rejects_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="detector dataset"):
        SceneSet.load(tmp_path / "none.npz")


def test_a_few_training_steps_write_a_loadable_detector(
    tiny_scenes: tuple[Path, Path], tmp_path: Path
) -> None:
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    config = tiny_config(
        TrainConfig(
            train_set=str(tiny_scenes[0]), heldout_set=str(tiny_scenes[1]), out_dir=str(tmp_path / "m")
        )
    )
    before, _, _ = build_small_blip2(TINY, seed=config.seed)
    folder = train(config, spec=TINY, echo=None)
    log = (folder / "train.log").read_text(encoding="utf-8")
    assert "vision step 3/3" in log and "language step 3/3" in log and "joint step 2/2" in log
    detector = Blip2Detector(folder)
    changed = [
        name
        for name, value in detector.model.state_dict().items()
        if not torch.equal(value, before.state_dict()[name])
    ]
    assert any(n.startswith("vision_model") for n in changed) and any(
        n.startswith("qformer") for n in changed
    )
    summary = json.loads((folder / "training.json").read_text(encoding="utf-8"))
    counts = summary["heldout"]["overall"]
    assert counts["tp"] + counts["fn"] + counts["fp"] + counts["tn"] == len(
        SceneSet.load(tiny_scenes[1]).questions
    )
    heldout = SceneSet.load(tiny_scenes[1])
    scene = heldout.images[0]
    assert len(detector.detect(scene, CONSTRAINTS)) == 3
    assert summarise(heldout, [1.0] * len(heldout.questions)).overall.fn == 0


@pytest.mark.skipif(not (BUNDLED_WEIGHTS / "config.json").is_file(), reason="no bundled weights")
def test_bundled_detector_reads_a_real_camera_frame() -> None:
    from doremi_bt.vlm.bundled import make_bundled_detector
    from doremi_bt.vlm.detector import BUNDLED_RELEASE, BUNDLED_VIEWS, default_views
    from robots.arm_world import ArmWorld, ArmWorldConfig

    detector = make_bundled_detector("")
    assert detector.inner.options.views == BUNDLED_VIEWS == default_views(None) == 2
    assert default_views(BUNDLED_WEIGHTS) == BUNDLED_VIEWS and default_views("/elsewhere") == 1
    assert detector.inner.options.release == BUNDLED_RELEASE  # hedged Nos (tests/test_hedged.py)
    assert make_bundled_detector("threshold=0.1").inner.options.release == 0.1
    assert make_bundled_detector("release=0.5").inner.options.release == 0.5  # off: every No counts
    with ArmWorld(ArmWorldConfig(block_colors=("brown", "red", "green"))) as world:
        world.reset(np.random.default_rng(0))
        verdicts = detector.detect(
            world.observe(), (*CONSTRAINTS[:2], Constraint("The red block is on the table"))
        )
    # after reset every block rests on the table and nothing is held
    assert [v.satisfied for v in verdicts] == [False, False, True]


def test_confirm_is_read_by_the_conditions_and_no_verdict_is_held_back() -> None:
    from doremi_bt.vlm.detector import ThresholdedDetector

    class Scripted:
        options = DetectorOptions(confirm=2)

        def __init__(self) -> None:
            self.answers = iter([0.9, 0.1, 0.1, 0.9])

        def detect(self, observation: object, constraints: object) -> list[float]:
            return [next(self.answers)]

    detector = ThresholdedDetector(Scripted())  # type: ignore[arg-type]
    assert detector.confirmations == 2  # what the conditions read (tests/test_condition.py)
    # every frame's answer is reported as it is: a No right after a Yes is a No
    seen = [detector.detect(None, CONSTRAINTS[:1])[0].satisfied for _ in range(4)]
    assert seen == [True, False, False, True]
    assert DetectorOptions.parse("confirm=3,threads=1") == DetectorOptions(confirm=3, threads=1)


def test_a_tasks_urgent_constraints_need_one_no_and_the_rest_keep_confirm() -> None:
    """An obstacle the robot runs into cannot wait 3 agreeing frames (0.4 s: measured, 4 of 10
    obstacle courses collided or fell at confirm=3 against 0 at 1): the loop's conditions read
    one No for the task's urgent sentences and ``confirm`` for the others, with the bundled
    detector and with a checkpoint folder alike (the episode applies it, not the detector)."""
    from doremi_bt.runner import RunSpec, build_episode, make_task
    from doremi_bt.vlm.bundled import HUMANOID_WEIGHTS
    from trees.humanoid_planner import NO_OBSTACLE, NOT_ON_SIDE, STANDING

    assert make_task("obstacle-avoidance", {}).urgent_constraints == (NO_OBSTACLE,)
    for spec in ("vlm", f"blip2:{HUMANOID_WEIGHTS},confirm=3"):
        episode, _ = build_episode(
            RunSpec(task="obstacle-avoidance", strategy="doremi", seed=0, detector=spec)
        )
        try:
            assert episode.confirmations("detector", Constraint(NO_OBSTACLE)) == 1
            assert episode.confirmations("detector", Constraint(NO_OBSTACLE.lower() + ".")) == 1
            for other in (*NOT_ON_SIDE, STANDING):
                assert episode.confirmations("detector", Constraint(other)) == 3
        finally:
            episode.world.close()
    box, _ = build_episode(RunSpec(task="move-box", strategy="doremi", seed=0, detector="vlm:confirm=2"))
    try:
        assert box.confirmations("detector", Constraint("The robot is holding the box")) == 2
    finally:
        box.world.close()


def test_words_the_bundled_detector_never_learned_are_refused_not_guessed() -> None:
    from doremi_bt.runner import make_task
    from doremi_bt.vlm.bundled import make_bundled_detector, vocabulary

    # A colour is accepted exactly when the bundled weights have its word, and refused, named, if not.
    words = vocabulary(BUNDLED_WEIGHTS)
    for colour in ("purple", "cyan", "orange"):
        task = make_task("stack", {"order": f"{colour},red,green"})
        if colour in words:
            make_bundled_detector("", task=task)
        else:
            with pytest.raises(ConfigError, match=rf"vocabulary has no {colour!r}.*knows: .*brown"):
                make_bundled_detector("", task=task)
    # A humanoid task gets the humanoid's weights; a word neither folder has is refused, named.
    from doremi_bt.vlm.bundled import HUMANOID_WEIGHTS

    humanoid = make_bundled_detector("finetuned=0", task=make_task("move-box", {}))
    assert "box" in vocabulary(HUMANOID_WEIGHTS) and "box" not in words
    assert humanoid.detect(np.zeros((128, 128, 3), np.uint8), [Constraint("The robot is holding the box")])
    with pytest.raises(ConfigError, match="no fine-tuned adapter for the task 'prepare-food'"):
        make_bundled_detector("finetuned=1", task=make_task("prepare-food", {}))
    adapters = HUMANOID_WEIGHTS / "adapters"
    for task_name in ("obstacle-avoidance", "move-box"):  # finetuned=1 works exactly where one is bundled
        if (adapters / task_name).is_dir():
            make_bundled_detector("finetuned=1", task=make_task(task_name, {}))
        else:
            with pytest.raises(ConfigError, match=f"no fine-tuned adapter for the task '{task_name}'"):
                make_bundled_detector("finetuned=1", task=make_task(task_name, {}))
    known = make_bundled_detector("", task=make_task("stack", {"order": "yellow,blue,red"}))
    # A question built on the fly is refused at the call, never answered about an unknown word.
    with pytest.raises(DetectorError, match=r"no 'magenta'"):
        known.detect(np.zeros((128, 128, 3), np.uint8), [Constraint("the magenta block is on the red block")])


def test_the_arm_world_offers_colours_the_detector_never_saw() -> None:
    from doremi_bt.vlm.dataset import COLORS
    from robots.arm_world import BLOCK_COLORS, ArmWorld, ArmWorldConfig
    from robots.oracle import ArmOracle

    unseen = [c for c in BLOCK_COLORS if c not in COLORS]
    assert len(BLOCK_COLORS) >= 8 and len(unseen) >= 2
    with ArmWorld(ArmWorldConfig(block_colors=tuple(unseen[:3]))) as world:
        world.reset(np.random.default_rng(0))
        on_table = [Constraint(f"The {c} block is on the table") for c in unseen[:3]]
        assert ArmOracle().detect(world.observe(), on_table) == [True, True, True]
