"""Training on sets without object masks (the humanoid's), and the vocabulary a set adds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

from doremi_bt.errors import ConfigError
from doremi_bt.plan import Constraint
from doremi_bt.vlm.dataset import DatasetConfig
from doremi_bt.vlm.model import build_tokenizer, question_words, vocabulary

# The arm model's vocabulary, in id order: checkpoints trained on it must keep reading right.
ARM_VOCABULARY = [
    "<pad>", "<unk>", "<s>", "</s>", "<image>",
    "question", "is", "satisfied", "answer", ":", "?", "yes", "no", "the", "a", "an", "robot",
    "holding", "block", "on", "in", "of", "top", "fixture", "table", "not",
    "brown", "red", "green", "blue", "yellow", "orange", "purple", "pink", "cyan",
]  # fmt: skip
ARM_SENTENCES = (
    "The red block is on top of the blue block",
    "The robot is holding the green block",
    "The cyan block is on the table",
    "The pink block is not in the fixture",
)


def test_the_arm_vocabulary_and_its_ids_are_pinned() -> None:
    assert vocabulary() == ARM_VOCABULARY
    assert build_tokenizer().get_vocab() == {word: i for i, word in enumerate(ARM_VOCABULARY)}
    assert vocabulary(question_words(ARM_SENTENCES)) == ARM_VOCABULARY  # an arm set adds nothing


def test_extra_words_come_after_sorted_lower_cased_and_once() -> None:
    words = question_words(["The robot is holding the Orange.", "The apple is on the dining table", "Box?"])
    assert words >= {"orange", "apple", "dining", "box", "."}
    assert vocabulary(words) == [*ARM_VOCABULARY, ".", "apple", "box", "dining"]  # "orange" stays a colour
    tokenizer = build_tokenizer(words)
    assert tokenizer.convert_tokens_to_ids(["orange", "box"]) == [31, len(ARM_VOCABULARY) + 2]
    assert tokenizer.unk_token_id not in tokenizer("The robot is holding the box")["input_ids"]
    with pytest.raises(ConfigError, match="extra word"):
        vocabulary(["gray table"])


@pytest.fixture(scope="module")
def humanoid_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from robots.humanoid_scenes import generate_humanoid_scenes

    scenes = generate_humanoid_scenes(
        DatasetConfig(scenes=20, image_size_px=32, seed=0, questions_per_scene=4)
    )
    return scenes.save(tmp_path_factory.mktemp("humanoid") / "train.npz")


def test_a_set_without_object_masks_teaches_the_tower_its_question_sentences(
    humanoid_set: Path, tmp_path: Path
) -> None:
    from doremi_bt.vlm.detector import Blip2Detector
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    lines: list[str] = []
    config = TrainConfig(
        str(humanoid_set),
        str(tmp_path / "model"),
        object_targets=True,
        sentence_query_head=True,
        query_tokens=40,  # over 32: the language model gets positions for them
    )
    out = train(tiny_config(config), echo=lines.append)
    log = "\n".join(lines)
    assert "question sentences (no block masks" in log and "(sentence head)" in log
    assert "with object targets: 9 objects" in log  # the humanoid set's per-patch object head
    assert "vision step 3/3" in log and "role accuracy" not in log  # not the arm's per-patch stage
    assert "query head is taught each asked sentence" in log and "cached vision features" in log
    assert "language step 3/3" in log
    assert "joint step 2/2" in log and "box" in log.split("vocabulary:")[1].splitlines()[0]
    assert json.loads((out / "training.json").read_text())["stage"] == "done"
    assert not (out / "colour_words.safetensors").exists()  # no colour-word network for these sets

    detector = Blip2Detector(out)
    assert detector.num_query_tokens == 40  # the option's, saved in the config the detector reads
    assert detector.tokenizer.convert_tokens_to_ids("box") != detector.tokenizer.unk_token_id
    image = np.zeros((32, 32, 3), dtype=np.uint8)
    [probability] = detector.detect(image, [Constraint("The robot is holding the box")])
    assert 0.0 <= probability <= 1.0


def test_resuming_a_model_of_another_vocabulary_is_a_config_error(humanoid_set: Path, tmp_path: Path) -> None:
    from doremi_bt.vlm.model import SmallBlip2Spec, build_small_blip2, save_small_blip2
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    arm_model = save_small_blip2(
        *build_small_blip2(SmallBlip2Spec.for_image_size(32), seed=0), tmp_path / "arm"
    )
    config = tiny_config(TrainConfig(str(humanoid_set), str(tmp_path / "model"), resume_from=str(arm_model)))
    with pytest.raises(ConfigError, match="another vocabulary"):
        train(config, echo=None)


def test_the_humanoid_options_are_refused_where_they_cannot_apply(humanoid_set: Path, tmp_path: Path) -> None:
    from dataclasses import replace

    from doremi_bt.vlm.dataset import SceneSet, generate_scenes
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    arm_set = generate_scenes(DatasetConfig(scenes=2, image_size_px=32, seed=0)).save(tmp_path / "arm.npz")
    for option in ("object_targets", "sentence_query_head"):
        config = tiny_config(TrainConfig(str(arm_set), str(tmp_path / "m"), **{option: True}))
        with pytest.raises(ConfigError, match="sets without block masks"):
            train(config, echo=None)
    older = replace(SceneSet.load(humanoid_set), object_masks=None, object_roles=None)
    path = older.save(tmp_path / "older.npz")  # a set rendered before object targets existed
    with pytest.raises(ConfigError, match="the set has no object targets"):
        train(tiny_config(TrainConfig(str(path), str(tmp_path / "m2"), object_targets=True)), echo=None)


def test_eval_groups_humanoid_questions_by_task_beside_the_papers_rows(humanoid_set: Path) -> None:
    from doremi_bt.vlm.dataset import SceneSet
    from doremi_bt.vlm.evaluate import paper_rows, summarise

    scenes = SceneSet.load(str(humanoid_set))
    truth = [1.0 if q.label else 0.0 for q in scenes.questions]
    flipped = [
        1.0 - p if q.kind.startswith("move-box:") else p for p, q in zip(truth, scenes.questions, strict=True)
    ]
    result = summarise(scenes, flipped)
    tasks = {q.kind.split(":")[0] for q in scenes.questions}
    assert {k for k in result.by_group if k.startswith("task=")} == {f"task={t}" for t in tasks}
    for task in tasks:
        counts = result.by_group[f"task={task}"]
        assert counts.total == sum(q.kind.startswith(f"{task}:") for q in scenes.questions)
        assert counts.accuracy == (0.0 if task == "move-box" else 1.0)
    rows = paper_rows(result)
    if "move-box" in tasks:  # the paper's after-finetune move-box counts: 140 0 2 26
        assert "TP 140  FN 0  FP 2  TN 26" in rows and "after finetune" in rows
    assert rows.count("ours") == len(tasks)


def test_sentence_targets_hold_each_asked_label_and_nothing_else(humanoid_set: Path) -> None:
    from doremi_bt.vlm.dataset import SceneSet
    from doremi_bt.vlm.sentence_stage import sentence_targets

    scenes = SceneSet.load(str(humanoid_set))
    sentences, targets = sentence_targets(scenes)
    assert sentences == sorted(set(sentences)) and targets.shape == (len(scenes.images), len(sentences))
    for question in scenes.questions:
        assert targets[question.scene, sentences.index(question.text)] == int(question.label)
    assert int((targets >= 0).sum()) == len({(q.scene, q.text) for q in scenes.questions})


def test_finetune_pairs_are_balanced_or_keep_the_sets_ratio(humanoid_set: Path) -> None:
    from doremi_bt.vlm.dataset import SceneSet
    from doremi_bt.vlm.finetune import FinetuneConfig, subset

    scenes = SceneSet.load(str(humanoid_set))
    task = "obstacle-avoidance"
    mine = [q for q in scenes.questions if q.kind.startswith(task + ":")]
    share = sum(q.label for q in mine) / len(mine)
    pairs = len(mine) // 2
    balanced = subset(scenes, pairs, np.random.default_rng(0), task)
    as_set = subset(scenes, len(mine), np.random.default_rng(0), task, "as-set")
    assert len(balanced.questions) == pairs
    assert sum(q.label for q in balanced.questions) == min(pairs // 2, sum(q.label for q in mine))
    assert sorted(q.text for q in as_set.questions) == sorted(q.text for q in mine)  # all of them
    assert sum(q.label for q in as_set.questions) / len(as_set.questions) == share
    assert {q.kind.split(":")[0] for q in balanced.questions} == {task}
    with pytest.raises(ConfigError, match="accepted: balanced, as-set"):
        FinetuneConfig("m", "a", "e", "o", draw="even")
