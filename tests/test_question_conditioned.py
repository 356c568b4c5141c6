"""A question-conditioned detector (InstructBLIP's form): the Q-Former reads the question, so
each question on an image gets image tokens of its own, scored alike in training, evaluation
and the detector."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

import torch

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import DatasetConfig, SceneSet
from doremi_bt.vlm.prompt import question_for


@pytest.fixture(scope="module")
def conditioned_model(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config
    from robots.humanoid_scenes import generate_humanoid_scenes

    folder = tmp_path_factory.mktemp("conditioned")
    scenes = generate_humanoid_scenes(
        DatasetConfig(scenes=12, image_size_px=32, seed=0, questions_per_scene=4)
    )
    path = scenes.save(folder / "train.npz")
    config = TrainConfig(
        str(path), str(folder / "model"), question_conditioned=True, sentence_query_head=True
    )
    lines: list[str] = []
    out = train(tiny_config(config), echo=lines.append)
    assert "language step 3/3" in "\n".join(lines) and "joint step 2/2" in "\n".join(lines)
    return path, out


def test_the_detector_loads_it_as_instructblip_with_its_qformer_tokenizer(
    conditioned_model: tuple[Path, Path],
) -> None:
    from doremi_bt.vlm.detector import Blip2Detector

    _, out = conditioned_model
    detector = Blip2Detector(out)
    assert detector.instruct and type(detector.model).__name__ == "InstructBlipForConditionalGeneration"
    assert detector.qformer_tokenizer is not None
    assert detector.qformer_tokenizer.get_vocab() == detector.tokenizer.get_vocab()  # the same words


def test_each_question_gets_its_own_tokens_whatever_it_is_padded_beside(
    conditioned_model: tuple[Path, Path],
) -> None:
    from doremi_bt.vlm.detector import Blip2Detector
    from doremi_bt.vlm.image_features import features_of_pixels, qformer_inputs

    path, out = conditioned_model
    detector = Blip2Detector(out)
    image = SceneSet.load(path).images[0]
    short = question_for("The robot is holding the box")
    long = question_for("The apple is on the dining table")
    pixels = detector.pixel_values([image])
    with torch.inference_mode():
        both, index = features_of_pixels(
            detector.model,
            pixels,
            torch.zeros(2, dtype=torch.long),
            qformer_inputs(detector.qformer_tokenizer, [short, long]),
        )
        alone, _ = features_of_pixels(
            detector.model,
            pixels,
            torch.zeros(1, dtype=torch.long),
            qformer_inputs(detector.qformer_tokenizer, [short]),
        )
    tokens = both.pooler_output
    assert index.tolist() == [0, 1] and tokens.shape[:2] == (2, detector.num_query_tokens)
    assert not torch.allclose(tokens[0], tokens[1])  # the question changes what the tokens keep
    torch.testing.assert_close(tokens[0], alone.pooler_output[0])  # padding beside a longer one does not


def test_the_detector_answers_as_the_evaluation_scores(conditioned_model: tuple[Path, Path]) -> None:
    from doremi_bt.vlm.detector import Blip2Detector, DetectorOptions
    from doremi_bt.vlm.evaluate import model_probabilities

    path, out = conditioned_model
    detector = Blip2Detector(out)
    scenes = SceneSet.load(path)
    expected = model_probabilities(
        detector.model,
        detector.tokenizer,
        detector.image_processor,
        scenes,
        qformer_tokenizer=detector.qformer_tokenizer,
    )
    for scene in range(3):
        rows = [r for r, q in enumerate(scenes.questions) if q.scene == scene]
        said = detector.probabilities(
            scenes.images[scene], [question_for(scenes.questions[r].text) for r in rows]
        )
        assert said == pytest.approx([expected[r] for r in rows], abs=1e-5)
    # Two views: each question is asked of both shifted copies and the tokens averaged, the same
    # through the set's path and the detector's.
    two = model_probabilities(
        detector.model,
        detector.tokenizer,
        detector.image_processor,
        scenes,
        views=2,
        qformer_tokenizer=detector.qformer_tokenizer,
    )
    assert two != pytest.approx(expected, abs=1e-6)
    shifted = Blip2Detector(out, DetectorOptions(views=2))
    rows = [r for r, q in enumerate(scenes.questions) if q.scene == 0]
    said = shifted.probabilities(scenes.images[0], [question_for(scenes.questions[r].text) for r in rows])
    assert said == pytest.approx([two[r] for r in rows], abs=1e-5)


def test_a_lora_fine_tune_keeps_it_question_conditioned(
    conditioned_model: tuple[Path, Path], tmp_path: Path
) -> None:
    from doremi_bt.vlm.detector import Blip2Detector
    from doremi_bt.vlm.finetune import FinetuneConfig, finetune

    path, out = conditioned_model
    config = FinetuneConfig(
        str(out), str(path), str(path), str(tmp_path / "ft"), pairs=8, steps=2, batch_images=2
    )
    result = finetune(config, echo=lambda line: None)
    assert result.trainable_parameters > 0 and result.after.overall.total == result.before.overall.total
    adapted = Blip2Detector(result.out_dir)
    assert adapted.instruct and (result.out_dir / "qformer_tokenizer").is_dir()
    image = SceneSet.load(path).images[0]
    [probability] = adapted.probabilities(image, [question_for("The robot is holding the box")])
    assert 0.0 <= probability <= 1.0


def test_resuming_asks_for_the_form_the_model_was_trained_in(
    conditioned_model: tuple[Path, Path], tmp_path: Path
) -> None:
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    path, out = conditioned_model
    config = tiny_config(TrainConfig(str(path), str(tmp_path / "m"), resume_from=str(out)))
    with pytest.raises(ConfigError, match=r"InstructBLIP .* resuming it with --question-conditioned"):
        train(config, echo=None)


def test_an_arm_set_trains_it_with_colour_words_in_the_qformer_too(tmp_path: Path) -> None:
    from safetensors.torch import load_file, save_file

    from doremi_bt.vlm import colour_words
    from doremi_bt.vlm.dataset import generate_scenes
    from doremi_bt.vlm.detector import Blip2Detector
    from doremi_bt.vlm.train import train
    from doremi_bt.vlm.train_config import TrainConfig, tiny_config

    arm_set = generate_scenes(DatasetConfig(scenes=4, image_size_px=32, seed=0)).save(tmp_path / "arm.npz")
    config = TrainConfig(str(arm_set), str(tmp_path / "m"), question_conditioned=True)
    out = train(tiny_config(config), echo=None)
    saved = load_file(str(out / colour_words.STATE_FILE))
    assert any(k.startswith(colour_words.QFORMER_PREFIX) for k in saved)  # the Q-Former's network
    assert any(not k.startswith(colour_words.QFORMER_PREFIX) for k in saved)  # and the language model's
    detector = Blip2Detector(out)
    assert detector.instruct
    image = SceneSet.load(arm_set).images[0]
    [p] = detector.probabilities(image, [question_for("the orange block is on the red block")])
    assert 0.0 <= p <= 1.0  # a colour no training image shows is a word it grounds
    language_only = {k: v for k, v in saved.items() if not k.startswith(colour_words.QFORMER_PREFIX)}
    save_file(language_only, str(out / colour_words.STATE_FILE))
    resumed = TrainConfig(str(arm_set), str(tmp_path / "r"), question_conditioned=True, resume_from=str(out))
    with pytest.raises(ConfigError, match="no colour network for the Q-Former"):
        train(tiny_config(resumed), echo=None)
