"""LoRA fine-tuning of a trained detector on a small new scene set, with ``peft``.

As the paper did, a small set (128 image-question pairs by default) adapts the detector to new
scenes; low-rank adapters go on the attention projections of the Q-Former and the language model
(the vision tower stays as trained). The adapters are saved, and also merged into a full
checkpoint folder that ``Blip2Detector`` loads like any other.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import SceneSet
from doremi_bt.vlm.evaluate import Evaluation, evaluate_model

PAIR_DRAWS = ("balanced", "as-set")
LORA_TARGETS = r".*(qformer\..*\.(query|value)|language_model\..*\.(q_proj|v_proj))$"


@dataclass(frozen=True)
class FinetuneConfig:
    model_dir: str
    adapt_set: str
    eval_set: str
    out_dir: str
    pairs: int = 128  # image-question pairs taken from the adapt set
    steps: int = 150
    rank: int = 8
    alpha: int = 16
    lr: float = 2e-3
    batch_images: int = 8
    seed: int = 0
    threads: int = 1
    task: str | None = None  # adapt and judge on this task's questions only (kinds "task:...")
    draw: str = "balanced"  # the pairs' answers: half yes, half no, or "as-set" (the set's own ratio)

    def __post_init__(self) -> None:
        if self.draw not in PAIR_DRAWS:
            raise ConfigError(f"draw={self.draw!r}; accepted: {', '.join(PAIR_DRAWS)}")
        if self.pairs < 2:
            raise ConfigError(f"pairs={self.pairs!r}; accepted: an integer >= 2")
        if self.rank < 1 or self.steps < 1:
            raise ConfigError(f"rank={self.rank!r}, steps={self.steps!r}; accepted: integers >= 1")


@dataclass(frozen=True)
class FinetuneResult:
    before: Evaluation
    after: Evaluation
    out_dir: Path
    trainable_parameters: int


def of_task(question_kind: str, task: str | None) -> bool:
    """Whether a question belongs to ``task`` (kinds are "task:what"; None: every question)."""
    return task is None or question_kind.startswith(f"{task}:")


def subset(
    scenes: SceneSet,
    pairs: int | None,
    rng: np.random.Generator,
    task: str | None = None,
    draw: str = "balanced",
) -> SceneSet:
    """``pairs`` questions of ``task`` (None: all of them) and only the scenes they ask about.
    ``draw="balanced"`` takes half yes, half no where possible; ``"as-set"`` a uniform draw, so the
    answers keep the set's ratio (a balanced draw teaches a 50/50 prior, which a task whose
    constraints mostly hold, as the obstacle course's, then pays for in false Nos)."""
    mine = [i for i, q in enumerate(scenes.questions) if of_task(q.kind, task)]
    if not mine:
        kinds = sorted({q.kind.split(":")[0] for q in scenes.questions})
        raise ConfigError(f"the scene set has no questions of task {task!r}; its tasks: {kinds}")
    if pairs is None:
        return _keep(scenes, mine)
    if draw == "as-set":
        return _keep(scenes, rng.permutation(mine)[:pairs].tolist())
    yes = [i for i in mine if scenes.questions[i].label]
    no = [i for i in mine if not scenes.questions[i].label]
    take = rng.permutation(yes)[: pairs // 2].tolist() + rng.permutation(no)[: pairs - pairs // 2].tolist()
    return _keep(scenes, take)


def _keep(scenes: SceneSet, rows: list[int]) -> SceneSet:
    chosen = sorted(rows)
    scene_ids = sorted({scenes.questions[i].scene for i in chosen})
    remap = {s: k for k, s in enumerate(scene_ids)}
    questions = [replace(scenes.questions[i], scene=remap[scenes.questions[i].scene]) for i in chosen]
    return scenes.take(scene_ids, questions)


def _seed_lora(model: Any, generator: Any) -> None:
    """peft draws lora_A from torch's global generator; redraw it from ours (lora_B stays zero)."""
    import math

    import torch

    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if "lora_A" in name:
                bound = 1.0 / math.sqrt(parameter.shape[1])
                parameter.copy_((torch.rand(parameter.shape, generator=generator) * 2 - 1) * bound)


def finetune(config: FinetuneConfig, echo: Any = print) -> FinetuneResult:
    import torch
    from peft import LoraConfig, get_peft_model

    from doremi_bt.vlm.detector import check_model_folder
    from doremi_bt.vlm.model import load_checkpoint
    from doremi_bt.vlm.prompt import answer_token_ids
    from doremi_bt.vlm.question_stages import QuestionBank, train_joint

    torch.set_num_threads(config.threads)
    folder = check_model_folder(config.model_dir)
    model, tokenizer, processor, qformer_tokenizer = load_checkpoint(folder)
    rng = np.random.default_rng([config.seed, 7])
    adapt = subset(SceneSet.load_many(config.adapt_set), config.pairs, rng, config.task, config.draw)
    evaluation_set = subset(SceneSet.load(config.eval_set), None, rng, config.task)
    before = evaluate_model(model, tokenizer, processor, evaluation_set, qformer_tokenizer=qformer_tokenizer)
    echo(f"before: {before.summary()}")

    lora = LoraConfig(
        r=config.rank, lora_alpha=config.alpha, lora_dropout=0.0, target_modules=LORA_TARGETS, bias="none"
    )
    peft_model = get_peft_model(model, lora)
    _seed_lora(peft_model, torch.Generator().manual_seed(config.seed))
    trainable = sum(p.numel() for p in peft_model.parameters() if p.requires_grad)
    echo(f"LoRA rank {config.rank}: {trainable:,} trainable parameters, {len(adapt.questions)} pairs")
    bank = QuestionBank(adapt, tokenizer, model.config, qformer_tokenizer)
    train_joint(
        peft_model,
        processor,
        bank,
        adapt,
        config.steps,
        config.lr,
        config.batch_images,
        rng,
        echo,
        answer_token_ids(tokenizer),
        label="lora",
        log_every=max(1, config.steps // 5),
    )
    out = Path(config.out_dir)
    peft_model.save_pretrained(str(out / "adapter"))
    merged: Any = peft_model.merge_and_unload()  # type: ignore[operator]
    merged.save_pretrained(out, safe_serialization=True)
    tokenizer.save_pretrained(out)
    processor.save_pretrained(out)
    if qformer_tokenizer is not None:
        qformer_tokenizer.save_pretrained(out / "qformer_tokenizer")
    after = evaluate_model(merged, tokenizer, processor, evaluation_set, qformer_tokenizer=qformer_tokenizer)
    echo(f"after:  {after.summary()}")
    summary = {"config": asdict(config), "before": before.to_dict(), "after": after.to_dict()}
    (out / "finetune.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return FinetuneResult(before, after, out, trainable)
