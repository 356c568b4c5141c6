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


def test_a_set_without_object_masks_trains_the_tower_with_the_questions(
    humanoid_set: Path, tmp_path: Path
) -> None:
    from doremi_bt.vlm.detector import Blip2Detector
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    lines: list[str] = []
    out = train(tiny_config(TrainConfig(str(humanoid_set), str(tmp_path / "model"))), echo=lines.append)
    log = "\n".join(lines)
    assert "stage 1 skipped: no object masks" in log and "vision step" not in log
    assert "query head skipped" in log and "language (tower trained) step 3/3" in log
    assert "joint step 2/2" in log and "box" in log.split("vocabulary:")[1].splitlines()[0]
    assert json.loads((out / "training.json").read_text())["stage"] == "done"
    assert not (out / "colour_words.safetensors").exists()  # no colour-word network for these sets

    detector = Blip2Detector(out)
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
