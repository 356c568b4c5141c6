"""Train the small BLIP-2 from scratch on rendered scenes, in BLIP-2's own stages.

1. **Vision tower**: the ViT learns the scene's ground truth directly — for every colour, what the
   block rests on (table, fixture, another block), or that it is held or absent — through a
   linear head on its pooled output (the head is dropped afterwards).
2. **Q-Former and language model**: the vision tower is frozen (its features are computed once),
   and the query tokens, Q-Former, projection and OPT learn the yes/no questions, scored exactly as
   the detector scores them (Yes-minus-No log-odds of the next token).
3. **Joint**: everything is tuned together at a low rate, several questions sharing each image's
   vision pass.

A set without block masks (the humanoid's: every mask pixel -1, every support "absent") has no
block slots: its stage 1 teaches the tower the answers to the set's question sentences and its
own object targets instead (``doremi_bt.vlm.sentence_stage``), and the query head of stages 2 and 3
is taught each asked sentence's answer (see :func:`has_block_masks`). Its question words that the arm
vocabulary lacks ("box", "apple", ...) join the tokenizer (``model.vocabulary``); an arm set adds
none, so its vocabulary and token ids are the arm model's.

Every random draw comes from generators seeded by ``TrainConfig.seed``; checkpoints are written
as the run goes, and a log line every ``log_every`` steps. Each checkpoint also writes a resume
point: a run cut off goes on from there when run again with the same arguments, to the same bits
(``doremi_bt.vlm.resume_point``). This module runs the stages in order
and writes the model folder; the settings are ``doremi_bt.vlm.train_config``, stage 1 is
``doremi_bt.vlm.vision_stage``, stages 2 and 3 are ``doremi_bt.vlm.question_stages``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.vlm import colour_words
from doremi_bt.vlm.dataset import SceneSet
from doremi_bt.vlm.image_features import INSTRUCTBLIP
from doremi_bt.vlm.model import (
    SmallBlip2Spec,
    build_small_blip2,
    folder_model_type,
    question_words,
    save_small_blip2,
    vocabulary,
)
from doremi_bt.vlm.patch_resize import fit_patch_size
from doremi_bt.vlm.prompt import answer_token_ids
from doremi_bt.vlm.question_stages import QuestionBank, train_joint, train_language
from doremi_bt.vlm.resume_point import ResumePoint
from doremi_bt.vlm.sentence_stage import train_vision_on_sentences
from doremi_bt.vlm.tower_questions import with_tower_questions
from doremi_bt.vlm.train_config import TrainConfig
from doremi_bt.vlm.vision_stage import train_vision


class _Log:
    def __init__(self, path: Path, echo: Callable[[str], None] | None) -> None:
        self.path = path
        self.echo = echo
        self.start = time.perf_counter()
        path.parent.mkdir(parents=True, exist_ok=True)

    def __call__(self, message: str) -> None:
        line = f"[{time.perf_counter() - self.start:7.1f} s] {message}"
        with self.path.open("a", encoding="utf-8") as handle:
            handle.write(line + "\n")
        if self.echo is not None:
            self.echo(line)


def _load_weights(model: Any, folder: str, prefix: str) -> str:
    """Load the weights under ``prefix`` ("" for all) from a model folder written by train; a
    tower of another patch size is resized to this one. Returns what the log should add."""
    from safetensors.torch import load_file

    path = Path(folder) / "model.safetensors"
    if not path.is_file():
        raise ConfigError(f"{folder!r} has no model.safetensors; accepted: a model folder from train")
    weights = load_file(str(path))
    part = {k[len(prefix) :]: v for k, v in weights.items() if k.startswith(prefix)}
    target = model.vision_model if prefix else model
    resized = fit_patch_size(part, target.state_dict(), "" if prefix else "vision_model.")
    try:
        result = target.load_state_dict(part, strict=False)
    except RuntimeError as error:  # a tensor of another shape: other query tokens, image size, widths
        detail = str(error).strip().splitlines()[-1].strip()
        raise ConfigError(
            f"{folder!r} does not fit this model ({detail}); accepted: a folder trained with the same "
            "--query-tokens (the patch and image sizes may differ: the tower is resized)"
        ) from None
    missing = [k for k in result.missing_keys if not k.endswith("lm_head.weight")]  # tied to the embeddings
    if missing or result.unexpected_keys:
        raise ConfigError(
            f"{folder!r} does not fit this model: missing {missing[:5]}, "
            f"unexpected {result.unexpected_keys[:5]}"
        )
    if not prefix:
        model.tie_weights()
    return (
        f"; its tower resized to {model.config.vision_config.patch_size}-px patches on "
        f"{model.config.vision_config.image_size}-px images"
        if resized
        else ""
    )


def _check_same_vocabulary(tokenizer: Any, folder: str) -> None:
    """A resumed model's words must be this set's: the embedding rows are loaded by token id."""
    from transformers import AutoTokenizer

    try:
        saved = AutoTokenizer.from_pretrained(folder, local_files_only=True).get_vocab()
    except (OSError, ValueError):
        raise ConfigError(
            f"{folder!r} has no readable tokenizer; accepted: a model folder from train"
        ) from None
    if saved != tokenizer.get_vocab():
        new = sorted(set(tokenizer.get_vocab()) - set(saved))
        raise ConfigError(
            f"{folder!r} was trained with another vocabulary (this set adds {new[:8]}); "
            "accepted: a model trained on sets with the same question words"
        )


def _check_same_form(folder: str, question_conditioned: bool) -> None:
    """A resumed model must be of the form this run builds (BLIP-2, or InstructBLIP with
    ``--question-conditioned``): their Q-Formers hold different weights."""
    try:
        model_type = folder_model_type(folder)
    except (OSError, ValueError):
        raise ConfigError(
            f"{folder!r} has no readable config.json; accepted: a model folder from train"
        ) from None
    instruct = model_type == INSTRUCTBLIP
    if instruct != question_conditioned:
        form = "an InstructBLIP (question-conditioned)" if instruct else f"a {model_type}"
        wanted = "with" if instruct else "without"
        raise ConfigError(
            f"{folder!r} is {form} model; accepted: resuming it {wanted} --question-conditioned "
            "(the form it was trained in)"
        )


def has_block_masks(scenes: SceneSet) -> bool:
    """Whether any image has a block pixel: the arm's stage-1 and query-head targets exist."""
    return bool((scenes.masks >= 0).any())


def train(
    config: TrainConfig, spec: SmallBlip2Spec | None = None, echo: Callable[[str], None] | None = print
) -> Path:
    """Run all stages and write the model folder ``config.out_dir``; returns it."""
    import torch

    from doremi_bt.vlm.evaluate import evaluate_model
    from doremi_bt.vlm.salient_patches import every_patch

    torch.set_num_threads(config.threads)
    out = Path(config.out_dir)
    scenes = SceneSet.load_many(config.train_set)
    asked_before = len(scenes.questions)
    if config.tower_questions:
        if not has_block_masks(scenes):
            raise ConfigError("--tower-questions is for arm sets (block towers); accepted with this set: 0")
        scenes = with_tower_questions(scenes, config.seed, config.tower_questions)
    heldout = SceneSet.load(config.heldout_set) if config.heldout_set else None
    spec = spec or SmallBlip2Spec.for_image_size(scenes.config.image_size_px)
    if config.query_tokens is not None:
        spec = replace(spec, num_query_tokens=config.query_tokens)
    if config.patch_px is not None:
        spec = replace(spec, patch_size_px=config.patch_px)  # its check: the patch divides the image
    if config.kept_patches is not None:
        spec = replace(spec, kept_patches=config.kept_patches)
    if spec.image_size_px != scenes.images.shape[1]:
        raise ConfigError(
            f"the scene set's images are {scenes.images.shape[1]} px but the model takes "
            f"{spec.image_size_px} px; render the set at the model's size"
        )
    masked = has_block_masks(scenes)
    if masked and (config.object_targets or config.sentence_query_head):
        raise ConfigError(
            "--object-targets and --sentence-query-head are for sets without block masks (the "
            "humanoid's); accepted with an arm set: neither (it has its own block targets and "
            "per-slot query tokens)"
        )
    log = _Log(out / "train.log", echo)  # after the checks: a refused run writes nothing
    if config.tower_questions:
        asked_more = len(scenes.questions) - asked_before
        log(f"tower questions: {asked_more} added ({config.tower_questions} per pair of a 3+ block tower)")
    # Words of the questions the arm vocabulary lacks; an arm set has none (the same ids as ever).
    # "orange" is a colour word and a food: it stays one token, the colour's.
    words = question_words(q.text for q in scenes.questions)
    model, tokenizer, processor = build_small_blip2(
        spec, config.seed, extra_words=words, question_conditioned=config.question_conditioned
    )
    added = vocabulary(words)[len(vocabulary()) :]
    if added:  # never for an arm set
        log(f"vocabulary: {len(added)} words of the questions added ({', '.join(added)})")
    if masked:
        colour_words.install(model, tokenizer, config.seed)
    else:
        # No block slots: no question matches a colour word against a colour drawn on the image,
        # and "orange" names a food. The colour network would tie that word's row to an RGB
        # through a net with nothing else to learn (and bake arbitrary rows for the other colour
        # words), so the set gets plain embedding rows: "orange"'s colour-derived start is only
        # its initial row, learned like "apple".
        log("no block masks in the set: plain word embeddings (no colour-word network)")
    log(
        f"model: {sum(p.numel() for p in model.parameters()):,} parameters; "
        f"{len(scenes.images)} scenes, {len(scenes.questions)} questions"
    )
    bank = QuestionBank(scenes, tokenizer, model.config)
    yes_no = answer_token_ids(tokenizer)

    def save() -> None:
        with colour_words.plain_embeddings(model):
            save_small_blip2(model, tokenizer, processor, out)
        colour_words.save_state(model, out)

    def checkpoint(stage: str) -> None:
        save()
        summary = {"stage": stage, "train": asdict(config), "spec": asdict(spec)}
        if heldout is not None:
            result = evaluate_model(model, tokenizer, processor, heldout)
            summary["heldout"] = result.to_dict()
            log(f"checkpoint at {stage}: held-out {result.summary()}")
        (out / "training.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")

    if config.resume_from:
        _check_same_form(config.resume_from, config.question_conditioned)
        _check_same_vocabulary(tokenizer, config.resume_from)
        with colour_words.plain_embeddings(model):
            note = _load_weights(model, config.resume_from, "")
        if not colour_words.load_state(model, config.resume_from) and masked:
            raise ConfigError(
                f"{config.resume_from!r} has no {colour_words.STATE_FILE}; "
                "accepted: a model folder from train"
            )
        log(f"all weights from {config.resume_from} (stage 1 skipped){note}")
    elif config.vision_from:
        note = _load_weights(model, config.vision_from, "vision_model.")
        log(f"vision tower from {config.vision_from} (stage 1 skipped){note}")
    resume = ResumePoint(out, config)
    resumed = resume.load(log)
    if resumed:
        model.load_state_dict(resume.model_state())
    # Stage 1 unless the weights come from elsewhere or a resume point is past it (the sentence
    # stage writes none: a point of such a run is always past it).
    if not (config.resume_from or config.vision_from) and (
        not resumed or resume.start("vision", config.vision_steps).done < config.vision_steps
    ):
        with every_patch(model):  # stage 1's targets are per patch, for every patch of the grid
            if masked:
                train_vision(model, processor, scenes, config, log, resume)
            else:
                train_vision_on_sentences(model, processor, scenes, config, log)
        save()  # a tower to resume from (--vision-from)
        log(f"vision tower saved to {out}")

    sentence_head = not masked and config.sentence_query_head
    if not masked:
        taught = "each asked sentence's answer" if sentence_head else "nothing (no block slots)"
        log(f"no block masks in the set: the query head is taught {taught}")
    query_head = train_language(
        model, processor, bank, scenes, config, log, yes_no, checkpoint, masked, sentence_head, resume
    )
    if config.joint_steps:
        train_joint(
            model,
            processor,
            bank,
            scenes,
            config.joint_steps,
            config.joint_lr,
            config.batch_images // 2,
            np.random.default_rng([config.seed, 3]),
            log,
            yes_no,
            log_every=config.log_every,
            checkpoint=checkpoint,
            checkpoint_every=config.checkpoint_every,
            query_head=query_head,
            shift_px=config.shift_px,
            resume=resume,
        )
    checkpoint("done")
    resume.finish()
    log(f"wrote {out}")
    return out
