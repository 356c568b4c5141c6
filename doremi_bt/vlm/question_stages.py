"""Stages 2 and 3 of the training recipe: learning the yes/no questions.

2. **Language** (``train_language``): the vision tower is frozen and its features are cached once
   for the whole set; the query tokens, Q-Former, projection and OPT learn the questions, scored
   exactly as the detector scores them (Yes-minus-No log-odds of the next token).
3. **Joint** (``train_joint``): everything is tuned together at a low rate, several questions
   sharing each image's vision pass; LoRA fine-tuning (``doremi_bt.vlm.finetune``) runs the same
   loop.

An auxiliary head makes query token k describe the k-th block from the left (its colour, what
it rests on, the colour under it), so the image side is organised by object, not by colour name.
Slot words in the questions stand for the colours drawn on their image (``colour_words``). On a
set without block slots (the humanoid's), ``TrainConfig.sentence_query_head`` teaches the query
tokens every asked sentence's answer instead (``SentenceTargets``): without it the 8 tokens kept
too little of what the tower sees (a probe read "the X is on the Y" at 88.6% from the tower's
features, 76.5% from the tokens). A question-conditioned model (InstructBLIP's form,
``doremi_bt.vlm.image_features``) makes tokens per question, and its head is taught only the
asked sentence's answer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from doremi_bt.vlm.colour_words import alignment_loss, slot_colours
from doremi_bt.vlm.dataset import COLORS, SceneSet
from doremi_bt.vlm.image_features import features_of_pixels, image_features, is_question_conditioned
from doremi_bt.vlm.optim import StepLog, adamw, seeded_head, take_step, warmup_cosine
from doremi_bt.vlm.pixels import pixels_from_uint8
from doremi_bt.vlm.prompt import encode_questions, question_for
from doremi_bt.vlm.resume_point import ResumePoint, StageStart
from doremi_bt.vlm.sentence_stage import pooled_logits, sentence_targets
from doremi_bt.vlm.train_config import TrainConfig
from doremi_bt.vlm.vision_stage import ROLES, describe_loss, role_targets, shifted, slot_colour


class QuestionBank:
    """The questions of a scene set, tokenised once: rows of ids, masks, labels and scene indices
    (and, for a question-conditioned model, the Q-Former's ids and masks, from
    ``qformer_tokenizer``, by default ``tokenizer``: a small model's Q-Former reads the same words)."""

    def __init__(
        self, scenes: SceneSet, tokenizer: Any, model_config: Any, qformer_tokenizer: Any = None
    ) -> None:
        import torch

        from doremi_bt.vlm.image_features import qformer_inputs

        texts = [question_for(q.text) for q in scenes.questions]
        ids, mask = encode_questions(
            tokenizer,
            texts,
            model_config.num_query_tokens,
            model_config.image_token_index,
            tokenizer.pad_token_id,
        )
        self.input_ids = torch.tensor(ids)
        self.attention_mask = torch.tensor(mask)
        self.labels = torch.tensor([q.label for q in scenes.questions], dtype=torch.float32)
        self.scene = torch.tensor([q.scene for q in scenes.questions], dtype=torch.long)
        self.scene_rgb = torch.from_numpy(np.asarray(scenes.block_rgb, dtype=np.float32))
        conditioned = is_question_conditioned(model_config)
        self.qformer = qformer_inputs(qformer_tokenizer or tokenizer, texts) if conditioned else None

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    def qformer_rows(self, rows: Any) -> dict[str, Any] | None:
        """The Q-Former's inputs of these question rows; None for a BLIP-2 model."""
        if self.qformer is None:
            return None
        return {name: tensor[rows] for name, tensor in self.qformer.items()}


def cached_vision_features(model: Any, processor: Any, images: np.ndarray, chunk: int = 256) -> Any:
    """The frozen vision tower's outputs for every image, computed once, in float16 (N, T, hidden)."""
    import torch

    with torch.no_grad():
        # Each chunk is halved as it comes: float32 chunks of a 168k-image set need 5.6 GB more.
        chunks = [
            model.vision_model(
                pixel_values=pixels_from_uint8(images[i : i + chunk], processor)
            ).last_hidden_state.half()
            for i in range(0, len(images), chunk)
        ]
        return torch.cat(chunks)


def left_to_right_slots(masks: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Per image, the slots of the blocks it shows ordered by their pixels' mean column (N, slots),
    -1 after the last."""
    out = np.full((len(masks), len(COLORS)), -1, dtype=np.int64)
    columns = np.arange(masks.shape[2], dtype=np.float64)
    for start in range(0, len(masks), chunk):
        part = masks[start : start + chunk]
        centre = np.full((len(part), len(COLORS)), np.inf)
        for slot in range(len(COLORS)):
            per_column = (part == slot).sum(1)  # (n, W)
            count = per_column.sum(1)
            seen = count > 0
            centre[seen, slot] = (per_column[seen] @ columns) / count[seen]
        order = np.argsort(centre, axis=1, kind="stable")
        shown = np.take_along_axis(np.isfinite(centre), order, axis=1)
        out[start : start + chunk] = np.where(shown, order, -1)
    return out


class QueryTargets:
    """What query token k is taught: the k-th block from the left, described without colour names."""

    def __init__(self, scenes: SceneSet, model: Any) -> None:
        import torch

        self.model = model
        self.order = torch.from_numpy(left_to_right_slots(scenes.masks))
        self.role, self.below = role_targets(torch.from_numpy(scenes.supports))
        self.rgb = torch.from_numpy(np.asarray(scenes.block_rgb, dtype=np.float32))

    def loss(self, head: Any, features: Any, images: Any, rows: Any) -> Any:
        import torch

        order = self.order[images]
        role = torch.gather(self.role[images], 1, order.clamp(min=0)).masked_fill(order < 0, -100)
        below = torch.gather(self.below[images], 1, order.clamp(min=0))
        colours = self.rgb[images]
        logits = head(features.qformer_outputs[0][:, : len(COLORS)])
        own = slot_colour(colours, order)
        loss, _ = describe_loss(logits, role, below, own, slot_colour(colours, below))
        tokens = features.pooler_output[:, : len(COLORS)]  # the language model's image inputs
        return loss + alignment_loss(self.model, tokens, own, order >= 0)


class SentenceTargets:
    """What the query tokens are taught on a set without block slots: each asked sentence's
    answer, read by a per-sentence head pooled over the tokens (as stage 1 reads the tower).
    With ``per_question`` (tokens made for one question each) only that question's sentence."""

    def __init__(self, scenes: SceneSet, per_question: bool = False) -> None:
        import torch

        self.sentences, targets = sentence_targets(scenes)
        self.targets = torch.from_numpy(targets.astype(np.float32))
        column = {text: k for k, text in enumerate(self.sentences)}
        self.sentence_of_row = torch.tensor([column[q.text] for q in scenes.questions])
        self.labels = torch.tensor([q.label for q in scenes.questions], dtype=torch.float32)
        self.per_question = per_question

    def loss(self, head: Any, features: Any, images: Any, rows: Any) -> Any:
        import torch

        tokens = features.qformer_outputs[0][:, : features.pooler_output.shape[1]]
        logits = pooled_logits(head, tokens)
        if self.per_question:  # token row i was made for question rows[i]
            asked_logit = logits.gather(1, self.sentence_of_row[rows][:, None])[:, 0]
            return torch.nn.functional.binary_cross_entropy_with_logits(asked_logit, self.labels[rows])
        wanted = self.targets[images]
        asked = wanted >= 0
        return torch.nn.functional.binary_cross_entropy_with_logits(logits[asked], wanted[asked])


@dataclass
class QueryHead:
    """The query tokens' auxiliary head and what it is taught."""

    head: Any
    targets: QueryTargets | SentenceTargets

    def loss(self, features: Any, images: Any, rows: Any) -> Any:
        return self.targets.loss(self.head, features, images, rows)

    def parameters(self) -> list[Any]:
        return list(self.head.parameters())


def query_support_head(
    model: Any, scenes: SceneSet, seed: int, block_slots: bool, sentences: bool
) -> QueryHead | None:
    """The auxiliary head of the query tokens: per block slot (an arm set), per sentence (a set
    without block slots, when asked for), or None (too few query tokens for one per block)."""
    hidden = model.config.qformer_config.hidden_size
    if not block_slots and not sentences:
        return None
    if not block_slots:
        targets = SentenceTargets(scenes, per_question=is_question_conditioned(model))
        return QueryHead(seeded_head(hidden, len(targets.sentences), seed + 2), targets)
    if model.config.num_query_tokens < len(COLORS):
        return None  # too few query tokens for one per block: no auxiliary loss
    return QueryHead(seeded_head(hidden, 3 + len(ROLES) + 3, seed + 2), QueryTargets(scenes, model))


@dataclass
class _QuestionSteps:
    """What every question step of stages 2 and 3 shares: the model, its questions, the optimiser
    over the trainable weights (and the query head's, when there is one)."""

    model: Any
    bank: QuestionBank
    yes_no: Any
    query_head: QueryHead | None
    optimizer: Any
    schedule: Any
    parameters: list[Any]

    @classmethod
    def start(
        cls,
        model: Any,
        bank: QuestionBank,
        yes_no: Any,
        query_head: QueryHead | None,
        lr: float,
        steps: int,
    ) -> _QuestionSteps:
        """Over the weights that require grad now (freeze what must stay fixed first)."""
        parameters = [p for p in model.parameters() if p.requires_grad]
        parameters += query_head.parameters() if query_head is not None else []
        optimizer = adamw(parameters, lr)
        schedule = warmup_cosine(optimizer, steps)
        return cls(model, bank, yes_no, query_head, optimizer, schedule, parameters)

    def parts(self) -> dict[str, Any]:
        """What a resume point keeps of these steps besides the model (None: no query head)."""
        head = self.query_head.head if self.query_head is not None else None
        return {"optimizer": self.optimizer, "schedule": self.schedule, "query_head": head}

    def step(self, features: Any, index: Any, rows: Any, images: Any) -> tuple[float, float]:
        """One optimiser step on a batch of questions (plus the query-support loss when there is a
        head); ``images`` are the set's indices of the feature rows' images (per image for BLIP-2,
        per question row for InstructBLIP). Returns the loss and accuracy."""
        import torch

        from doremi_bt.vlm.detector import score_questions

        bank = self.bank
        with slot_colours(self.model, bank.scene_rgb[bank.scene[rows]]):
            log_odds = score_questions(
                self.model, features, index, bank.input_ids[rows], bank.attention_mask[rows], *self.yes_no
            )
        loss = torch.nn.functional.binary_cross_entropy_with_logits(log_odds, bank.labels[rows])
        if self.query_head is not None:
            loss = loss + self.query_head.loss(features, images, rows)
        take_step(loss, self.optimizer, self.schedule, self.parameters)
        accuracy = ((log_odds.detach() > 0).float() == bank.labels[rows]).float().mean()
        return float(loss.detach()), float(accuracy)


def train_language(
    model: Any,
    processor: Any,
    bank: QuestionBank,
    scenes: SceneSet,
    config: TrainConfig,
    log: Callable[[str], None],
    yes_no: tuple[list[int], list[int]],
    checkpoint: Callable[[str], None],
    block_slots: bool = True,
    sentences: bool = False,
    resume: ResumePoint | None = None,
) -> QueryHead | None:
    """Stage 2 with the vision tower frozen; returns the auxiliary query head (per block slot
    where the set has them, else per sentence if ``sentences``; None with too few query tokens
    or neither) for stage 3. From ``resume``'s point when it is in this stage (or its parts, when
    past it), writing one at every checkpoint."""
    import torch

    start = resume.start("language", config.language_steps) if resume is not None else StageStart()
    for parameter in model.vision_model.parameters():
        parameter.requires_grad_(False)
    if config.language_steps > start.done:  # a run with none left skips the set's vision pass
        cache = cached_vision_features(model, processor, scenes.images)
        log(f"cached vision features {tuple(cache.shape)}")
    query_head = query_support_head(model, scenes, config.seed, block_slots, sentences)
    question_steps = _QuestionSteps.start(
        model, bank, yes_no, query_head, config.language_lr, config.language_steps
    )
    rng = np.random.default_rng([config.seed, 2])
    start.restore(rng, **question_steps.parts())
    progress = StepLog(log, "language", config.language_steps, config.log_every)
    for step in range(start.done, config.language_steps):
        rows = torch.from_numpy(rng.integers(0, len(bank), size=config.batch_questions))
        scenes_in = bank.scene[rows]
        unique, index = torch.unique(scenes_in, return_inverse=True)
        questions = bank.qformer_rows(rows)
        features, index = image_features(model, cache[unique].float(), index, questions)
        feature_images = unique if questions is None else scenes_in
        loss, accuracy = question_steps.step(features, index, rows, feature_images)
        progress.add(step, loss, accuracy)
        if (step + 1) % config.checkpoint_every == 0:
            checkpoint(f"language step {step + 1}")
            if resume is not None:
                resume.save("language", step + 1, model, rng, **question_steps.parts())
    for parameter in model.vision_model.parameters():
        parameter.requires_grad_(True)
    return query_head


def train_joint(
    model: Any,
    processor: Any,
    bank: QuestionBank,
    scenes: SceneSet,
    steps: int,
    lr: float,
    batch_images: int,
    rng: np.random.Generator,
    log: Callable[[str], None],
    yes_no: tuple[list[int], list[int]],
    label: str = "joint",
    log_every: int = 100,
    checkpoint: Callable[[str], None] | None = None,
    checkpoint_every: int = 1000,
    query_head: QueryHead | None = None,
    shift_px: int = 0,
    resume: ResumePoint | None = None,
) -> None:
    """End-to-end steps: ``batch_images`` images, all their questions, one vision pass per image
    (each image shifted by up to ``shift_px`` pixels, as in stage 1); from ``resume``'s point
    when it is in this stage, writing one at every checkpoint."""
    import torch

    by_scene: dict[int, list[int]] = {}
    for row, scene in enumerate(bank.scene.tolist()):
        by_scene.setdefault(scene, []).append(row)
    scene_ids = np.array(sorted(by_scene))
    question_steps = _QuestionSteps.start(model, bank, yes_no, query_head, lr, steps)
    start = resume.start("joint", steps) if resume is not None else StageStart()
    start.restore(rng, **question_steps.parts())
    model.train()
    progress = StepLog(log, label, steps, log_every)
    for step in range(start.done, steps):
        chosen = rng.choice(scene_ids, size=min(batch_images, len(scene_ids)), replace=False)
        rows = torch.tensor([r for s in chosen for r in by_scene[int(s)]])
        index = torch.tensor([i for i, s in enumerate(chosen) for _ in by_scene[int(s)]])
        images, _ = shifted(scenes.images[chosen], scenes.masks[chosen], shift_px, rng)
        pixels = pixels_from_uint8(images, processor)
        questions = bank.qformer_rows(rows)
        features, index = features_of_pixels(model, pixels, index, questions)
        feature_images = torch.from_numpy(chosen) if questions is None else bank.scene[rows]
        loss, accuracy = question_steps.step(features, index, rows, feature_images)
        progress.add(step, loss, accuracy)
        if checkpoint is not None and (step + 1) % checkpoint_every == 0:
            checkpoint(f"{label} step {step + 1}")
            if resume is not None:
                resume.save("joint", step + 1, model, rng, **question_steps.parts())
    model.eval()
