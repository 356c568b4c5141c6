"""Accuracy and the confusion matrix of a detector on a scene set, as in the paper's appendix.

Positive means the constraint holds (the answer is Yes): TP = said Yes when it holds, FN = said
No when it holds, FP = said Yes when it does not, TN = said No when it does not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.detector import PAPER_CONFUSION
from doremi_bt.errors import ConfigError
from doremi_bt.facts import parse_fact
from doremi_bt.vlm.colours import NAMED_COLOURS, UNSEEN_COLOURS, colour_rgb
from doremi_bt.vlm.dataset import COLORS, HELDOUT_ON_PAIRS, SUPPORT_CLASSES, SceneSet
from doremi_bt.vlm.tower_questions import above_not_on

UNDER_ANOTHER_BLOCK = "on, a block on top (a tower's lower pairs)"
ABOVE_NOT_ON = "on, a block between (above, not on)"


@dataclass(frozen=True)
class Confusion:
    """Counts of one detector on one set of questions (positive = the constraint holds)."""

    tp: int = 0
    fn: int = 0
    fp: int = 0
    tn: int = 0

    @classmethod
    def from_predictions(cls, labels: Sequence[bool], predicted: Sequence[bool]) -> Confusion:
        y = np.asarray(labels, dtype=bool)
        p = np.asarray(predicted, dtype=bool)
        return cls(int((y & p).sum()), int((y & ~p).sum()), int((~y & p).sum()), int((~y & ~p).sum()))

    @property
    def total(self) -> int:
        return self.tp + self.fn + self.fp + self.tn

    @property
    def accuracy(self) -> float:
        return (self.tp + self.tn) / self.total if self.total else float("nan")

    def row(self) -> str:
        counts = f"TP {self.tp}  FN {self.fn}  FP {self.fp}  TN {self.tn}"
        return f"{counts}  accuracy {self.accuracy:.4f} (n={self.total})"


@dataclass(frozen=True)
class Evaluation:
    """Overall counts and counts per question kind, image source (random layout or episode frame),
    palette, hard negatives, held-out colour pairs, unseen colours and a moved camera."""

    overall: Confusion
    by_group: dict[str, Confusion] = field(default_factory=dict)

    def summary(self) -> str:
        return self.overall.row()

    def table(self) -> str:
        width = max([len(k) for k in self.by_group] + [7])
        lines = [f"{'all':<{width}}  {self.overall.row()}"]
        lines += [f"{name:<{width}}  {counts.row()}" for name, counts in self.by_group.items()]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        def counts(c: Confusion) -> dict[str, Any]:
            return {"tp": c.tp, "fn": c.fn, "fp": c.fp, "tn": c.tn, "accuracy": c.accuracy}

        return {"overall": counts(self.overall), **{k: counts(v) for k, v in self.by_group.items()}}


def _heldout_pair(text: str) -> bool:
    lowered = text.lower()
    return any(f"the {a} block is on the {b} block" in lowered for a, b in HELDOUT_ON_PAIRS)


def _unseen_colour(text: str) -> bool:
    words = set(text.lower().replace(".", " ").split())
    return any(colour in words for colour in UNSEEN_COLOURS)


def _slot_named(scenes: SceneSet, scene: int, word: str) -> int | None:
    """Which slot a question's colour word means on that image (an "unseen" image renames them)."""
    assert scenes.palettes is not None and scenes.block_rgb is not None
    if str(scenes.palettes[scene]) != "unseen":
        return COLORS.index(word) if word in COLORS else None
    if word not in NAMED_COLOURS:
        return None
    return int(np.linalg.norm(scenes.block_rgb[scene] - colour_rgb(word), axis=1).argmin())


def upper_block_slot(scenes: SceneSet, scene: int, text: str) -> int | None:
    """For a question "X on Y" (Y a block) about that image, X's slot in ``COLORS``; else None."""
    slots = block_pair_slots(scenes, scene, text)
    return slots[0] if slots else None


def block_pair_slots(scenes: SceneSet, scene: int, text: str) -> tuple[int | None, int | None] | None:
    """For a question "X on Y" (Y a block) about that image, X's and Y's slots; else None."""
    fact = parse_fact(text)
    if fact is None or fact.negated or fact.predicate != "on" or not fact.args[1].endswith(" block"):
        return None
    upper, lower = (_slot_named(scenes, scene, arg.removesuffix(" block")) for arg in fact.args)
    return upper, lower


def has_block_on(scenes: SceneSet, scene: int, slot: int) -> bool:
    """Whether a block rests on that slot's block: "slot on Y" is then a lower pair of a tower,
    partly hidden by the block above (what the loop asks while a place lands on the tower). Read
    from the image's supports, which in a train set do not name held-out pairs."""
    return bool((scenes.supports[scene] == SUPPORT_CLASSES.index(COLORS[slot])).any())


def summarise(scenes: SceneSet, probabilities: Sequence[float], threshold: float = 0.5) -> Evaluation:
    labels = [q.label for q in scenes.questions]
    predicted = [p >= threshold for p in probabilities]
    groups: dict[str, list[int]] = {}
    assert scenes.jittered is not None and scenes.palettes is not None
    for i, question in enumerate(scenes.questions):
        task, humanoid, _ = question.kind.partition(":")  # humanoid kinds are "task:what"
        groups.setdefault(f"kind={question.kind}", []).append(i)
        if humanoid:
            groups.setdefault(f"task={task}", []).append(i)
        groups.setdefault(f"source={scenes.source_of(question.scene)}", []).append(i)
        moved = bool(scenes.jittered[question.scene])
        if moved:
            groups.setdefault("camera jitter", []).append(i)
        if question.hard:
            groups.setdefault("hard negatives", []).append(i)
        if humanoid:  # the groups below are the arm's block colours ("orange" is a food)
            continue
        palette = str(scenes.palettes[question.scene])
        groups.setdefault(f"palette={palette}", []).append(i)
        if palette == "named" and not moved:
            groups.setdefault("named colours, fixed camera", []).append(i)
        if _heldout_pair(question.text):
            groups.setdefault("held-out colour pairs", []).append(i)
        if _unseen_colour(question.text):
            groups.setdefault("unseen colours", []).append(i)
        slots = block_pair_slots(scenes, question.scene, question.text)
        upper, lower = slots if slots else (None, None)
        if upper is not None and has_block_on(scenes, question.scene, upper):
            groups.setdefault(UNDER_ANOTHER_BLOCK, []).append(i)
        supports = scenes.supports[question.scene]
        if upper is not None and lower is not None and above_not_on(supports, upper, lower):
            groups.setdefault(ABOVE_NOT_ON, []).append(i)
    by_group = {
        name: Confusion.from_predictions([labels[i] for i in rows], [predicted[i] for i in rows])
        for name, rows in sorted(groups.items())
    }
    return Evaluation(Confusion.from_predictions(labels, predicted), by_group)


# A humanoid task's name here -> its name in the paper's confusion table.
PAPER_TASK_OF = {"obstacle-avoidance": "obstacle", "move-box": "move_box", "prepare-food": "prepare_food"}


def paper_rows(evaluation: Evaluation) -> str:
    """The paper's before/after-finetune confusion rows of each humanoid task the evaluation has
    (its ``task=`` groups), each under our row for that task; "" when it has none."""
    lines = []
    for task, paper_task in PAPER_TASK_OF.items():
        ours = evaluation.by_group.get(f"task={task}")
        if ours is None:
            continue
        lines.append(f"{task:<22}  ours   {ours.row()}")
        for phase in ("before_finetune", "after_finetune"):
            paper = Confusion(*PAPER_CONFUSION[(paper_task, phase)])
            lines.append(f"{'':<22}  paper, {phase.replace('_', ' ')}  {paper.row()}")
    return "\n".join(lines)


def model_probabilities(
    model: Any,
    tokenizer: Any,
    image_processor: Any,
    scenes: SceneSet,
    chunk_images: int = 64,
    views: int = 1,
    qformer_tokenizer: Any = None,
) -> list[float]:
    """P(Yes) for every question of the set, a chunk of images at a time (the detector's scoring
    path; ``views`` as the detector's option of that name; a question-conditioned model's Q-Former
    reads the questions through ``qformer_tokenizer``, by default ``tokenizer``)."""
    import torch

    from doremi_bt.vlm.detector import score_questions
    from doremi_bt.vlm.image_features import features_of_views, is_question_conditioned, qformer_inputs
    from doremi_bt.vlm.pixels import pixels_from_uint8, shifted_views
    from doremi_bt.vlm.prompt import answer_token_ids, encode_questions, question_for

    yes_no = answer_token_ids(tokenizer)
    config = model.config
    conditioned = is_question_conditioned(model)
    by_scene: dict[int, list[int]] = {}
    for row, question in enumerate(scenes.questions):
        by_scene.setdefault(question.scene, []).append(row)
    out = np.zeros(len(scenes.questions))
    model.eval()
    scene_ids = sorted(by_scene)
    with torch.inference_mode():
        for start in range(0, len(scene_ids), chunk_images):
            chosen = scene_ids[start : start + chunk_images]
            rows = [r for s in chosen for r in by_scene[s]]
            index = torch.tensor([i for i, s in enumerate(chosen) for _ in by_scene[s]])
            texts = [question_for(scenes.questions[r].text) for r in rows]
            ids, mask = encode_questions(
                tokenizer, texts, config.num_query_tokens, config.image_token_index, tokenizer.pad_token_id
            )
            pixels = shifted_views(pixels_from_uint8(scenes.images[chosen], image_processor), views)
            asked = qformer_inputs(qformer_tokenizer or tokenizer, texts) if conditioned else None
            features, index = features_of_views(model, pixels, index, asked, views)
            log_odds = score_questions(model, features, index, torch.tensor(ids), torch.tensor(mask), *yes_no)
            out[rows] = torch.sigmoid(log_odds).numpy()
    return out.tolist()


EVAL_DTYPES = ("float32", "qint8")  # what an evaluation loads a checkpoint in


@dataclass(frozen=True)
class EvaluationSetup:
    """A checked checkpoint folder and how to read it: ``views`` and ``dtype`` as the detector's
    options of those names."""

    folder: Path
    views: int
    dtype: str

    def load(self) -> tuple[Any, Any, Any, Any]:
        """``(model, tokenizer, image_processor, qformer_tokenizer)``, in ``dtype``."""
        from doremi_bt.vlm.model import load_checkpoint, quantize_linear_layers

        model, tokenizer, processor, qformer_tokenizer = load_checkpoint(self.folder)
        if self.dtype == "qint8":
            model = quantize_linear_layers(model)
        return model, tokenizer, processor, qformer_tokenizer


def prepare_evaluation(
    folder: str | Path,
    views: int | None,
    threads: int,
    threshold: float = 0.5,
    dtype: str | None = None,
) -> EvaluationSetup:
    """The checks ``detector eval`` (and the benches beside it) make before anything loads: the
    options as the detector checks them, the folder a checkpoint; ``views`` and ``dtype`` None are
    the folder's defaults (the bundled weights as ``--detector vlm`` reads them). Sets torch's
    threads."""
    import torch

    from doremi_bt.vlm.detector import DetectorOptions, check_model_folder, default_dtype, default_views

    views = views if views is not None else default_views(folder)
    dtype = dtype if dtype is not None else default_dtype(folder)
    if dtype not in EVAL_DTYPES:
        raise ConfigError(f"dtype {dtype!r} for an evaluation; accepted: {', '.join(EVAL_DTYPES)}")
    DetectorOptions(views=views, threshold=threshold, threads=threads, dtype=dtype)
    checked = check_model_folder(folder)
    torch.set_num_threads(threads)
    return EvaluationSetup(checked, views, dtype)


def evaluate_model(
    model: Any,
    tokenizer: Any,
    image_processor: Any,
    scenes: SceneSet,
    threshold: float = 0.5,
    views: int = 1,
    qformer_tokenizer: Any = None,
) -> Evaluation:
    probabilities = model_probabilities(
        model, tokenizer, image_processor, scenes, views=views, qformer_tokenizer=qformer_tokenizer
    )
    return summarise(scenes, probabilities, threshold)
