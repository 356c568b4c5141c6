"""Tower questions: "on" contrasted with "above" from each image's supports."""

from __future__ import annotations

import numpy as np
import pytest

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import COLORS, SUPPORT_CLASSES, DatasetConfig, Question, SceneSet
from doremi_bt.vlm.tower_questions import tower_pairs, towers_of, with_tower_questions
from doremi_bt.vlm.train_config import TrainConfig


def _supports(**rests_on: str) -> np.ndarray:
    return np.array([SUPPORT_CLASSES.index(rests_on.get(c, "absent")) for c in COLORS])


def _scenes(rows: list[np.ndarray], questions: list[Question], split: str = "train") -> SceneSet:
    count = len(rows)
    return SceneSet(
        np.zeros((count, 16, 16, 3), np.uint8),
        np.full((count, 16, 16), -1, np.int8),
        np.stack(rows),
        questions,
        DatasetConfig(scenes=count, image_size_px=16, split=split),
        np.array(["scene"] * count),
    )


def _asked(scenes: SceneSet, scene: int) -> dict[str, list[bool]]:
    out: dict[str, list[bool]] = {}
    for q in scenes.questions:
        if q.scene == scene:
            out.setdefault(q.text.lower(), []).append(q.label)
    return out


def test_towers_are_read_bottom_first_from_the_supports() -> None:
    # red on the table, green on red, blue on green; yellow held, brown on the table alone
    row = _supports(red="table", green="red", blue="green", yellow="held", brown="table")
    assert [[COLORS[s] for s in t] for t in towers_of(row)] == [["red", "green", "blue"]]
    pairs = {(COLORS[u], COLORS[lo]): direct for u, lo, direct in tower_pairs(towers_of(row)[0])}
    assert pairs == {("green", "red"): True, ("blue", "green"): True, ("blue", "red"): False}


def test_a_three_block_tower_asks_the_block_two_below_as_a_no_beside_the_true_pairs() -> None:
    tower = _supports(red="table", green="red", yellow="green")
    pair = _supports(red="table", green="red")  # two blocks: nothing is above without being on
    asked_before = Question(0, "the green block is on the red block", True, "on", False)
    scenes = with_tower_questions(_scenes([tower, pair], [asked_before]), seed=0)
    assert _asked(scenes, 0) == {
        "the green block is on the red block": [True],  # asked already: not asked again
        "the yellow block is on the green block": [True],
        "the yellow block is on the red block": [False],
    }
    assert _asked(scenes, 1) == {}
    (above,) = [q for q in scenes.questions if not q.label]
    assert above.hard and above.kind == "on"


def test_copies_weigh_every_tower_pair_counting_the_sets_own_question() -> None:
    tower = _supports(red="table", green="red", yellow="green")
    asked_before = Question(0, "The green block is on the red block", True, "on", False)
    scenes = with_tower_questions(_scenes([tower], [asked_before]), seed=0, copies=3)
    assert {text: len(labels) for text, labels in _asked(scenes, 0).items()} == {
        "the green block is on the red block": 3,
        "the yellow block is on the green block": 3,
        "the yellow block is on the red block": 3,
    }
    with pytest.raises(ConfigError, match="accepted: an integer >= 1"):
        with_tower_questions(_scenes([tower], []), seed=0, copies=0)


def test_a_train_set_never_asks_a_held_out_pair_and_a_heldout_set_does() -> None:
    # blue on green is held out (HELDOUT_ON_PAIRS); in a train set its support reads "other"
    held_out_tower = _supports(green="table", blue="green", red="blue")
    train = with_tower_questions(_scenes([held_out_tower], []), seed=0)
    assert "the blue block is on the green block" not in _asked(train, 0)
    heldout = with_tower_questions(_scenes([held_out_tower], [], split="heldout"), seed=0)
    assert _asked(heldout, 0)["the blue block is on the green block"] == [True]
    assert _asked(heldout, 0)["the red block is on the green block"] == [False]


def test_the_same_seed_gives_the_same_questions() -> None:
    rows = [_supports(red="table", green="red", yellow="green", blue="yellow")] * 5
    first = with_tower_questions(_scenes(rows, []), seed=4).questions
    assert first == with_tower_questions(_scenes(rows, []), seed=4).questions
    # four blocks: six pairs, three above without being on, one of those held out (blue on green)
    assert len(first) == 5 * 5 and sum(not q.label for q in first) == 5 * 2
    assert {q.text[0] for q in first} == {"t", "T"}  # both ways the planner writes it


def test_tower_questions_setting_names_what_is_accepted() -> None:
    for bad in (-1, 17, 1.5):
        with pytest.raises(ConfigError, match=r"tower_questions=.*accepted: an integer 0\.\.16"):
            TrainConfig(train_set="x.npz", out_dir="o", tower_questions=bad)  # type: ignore[arg-type]


def test_detector_eval_has_a_row_for_the_block_two_below() -> None:
    from doremi_bt.vlm.evaluate import ABOVE_NOT_ON, summarise

    tower = _supports(red="table", green="red", yellow="green", blue="table")
    questions = [
        Question(0, "the yellow block is on the red block", False, "on", True),  # above, not on
        Question(0, "the yellow block is on the green block", True, "on", False),
        Question(0, "the green block is on the yellow block", False, "on", True),  # reversed
        Question(0, "the blue block is on the red block", False, "on", False),
    ]
    scenes = _scenes([tower], questions, split="heldout")
    row = summarise(scenes, [0.9, 0.9, 0.1, 0.1]).by_group[ABOVE_NOT_ON]
    assert (row.tp, row.fn, row.fp, row.tn) == (0, 0, 1, 0)  # "above" read as "on"


def test_training_refuses_tower_questions_on_a_set_without_blocks_and_writes_nothing(tmp_path) -> None:
    pytest.importorskip("torch")
    from doremi_bt.vlm.train import train

    no_blocks = _scenes(
        [_supports()], [Question(0, "the robot is holding red block", False, "holding", False)]
    )
    path = no_blocks.save(tmp_path / "set.npz")
    out = tmp_path / "model"
    with pytest.raises(ConfigError, match=r"for arm sets .*accepted with this set: 0"):
        train(TrainConfig(train_set=str(path), out_dir=str(out), tower_questions=2), echo=None)
    assert not out.exists()
