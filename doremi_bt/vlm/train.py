"""Train the small BLIP-2 from scratch on rendered scenes, in BLIP-2's own stages.

1. **Vision tower**: the ViT learns the scene's ground truth directly — for every colour, what the
   block rests on (table, fixture, another block), or that it is held or absent — through a
   linear head on its pooled output (the head is dropped afterwards).
2. **Q-Former and language model**: the vision tower is frozen (its features are computed once),
   and the query tokens, Q-Former, projection and OPT learn the yes/no questions, scored exactly as
   the detector scores them (Yes-minus-No log-odds of the next token).
3. **Joint**: everything is tuned together at a low rate, several questions sharing each image's
   vision pass.

Every random draw comes from generators seeded by ``TrainConfig.seed``; checkpoints are written
as the run goes, and a log line every ``log_every`` steps.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.dataset import COLORS, SUPPORT_CLASSES, SceneSet
from doremi_bt.vlm.model import SmallBlip2Spec, build_small_blip2, save_small_blip2
from doremi_bt.vlm.pixels import pixels_from_uint8
from doremi_bt.vlm.prompt import answer_token_ids, encode_questions, question_for


@dataclass(frozen=True)
class TrainConfig:
    """One training run; the same config and data give the same weights."""

    train_set: str  # one .npz, or several comma-separated
    out_dir: str
    heldout_set: str | None = None
    seed: int = 0
    vision_steps: int = 12000  # stage 1 was still improving at 6000 (92.2% -> 94.2% support accuracy)
    language_steps: int = 5000
    joint_steps: int = 1000
    batch_images: int = 48
    batch_questions: int = 128
    vision_lr: float = 1e-3
    language_lr: float = 1e-3
    joint_lr: float = 1e-4
    threads: int = 1
    log_every: int = 100
    checkpoint_every: int = 1000
    shift_px: int = 2  # stage-1 augmentation: random image shifts up to this many pixels
    vision_from: str | None = None  # a model folder whose vision tower replaces stage 1 (resume)
    resume_from: str | None = None  # a model folder to continue from: all weights, stage 1 skipped

    def __post_init__(self) -> None:
        for name in ("vision_steps", "language_steps", "joint_steps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}={getattr(self, name)!r}; accepted: an integer >= 0")
        if not isinstance(self.shift_px, int) or not 0 <= self.shift_px <= 8:
            raise ConfigError(f"shift_px={self.shift_px!r}; accepted: an integer 0..8")
        for name in ("vision_lr", "language_lr", "joint_lr"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name}={value!r}; accepted: a number > 0")
        for name in ("batch_images", "batch_questions", "threads", "log_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)!r}; accepted: an integer >= 1")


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


def _adamw(parameters: list[Any], lr: float) -> Any:
    import torch

    return torch.optim.AdamW(parameters, lr=lr, weight_decay=0.01)


def _warmup_cosine(optimizer: Any, steps: int) -> Any:
    import torch

    warmup = max(1, steps // 20)

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.5 * (1 + math.cos(np.pi * min(1.0, (step - warmup) / max(1, steps - warmup))))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


class QuestionBank:
    """The questions of a scene set, tokenised once: rows of ids, masks, labels and scene indices."""

    def __init__(self, scenes: SceneSet, tokenizer: Any, model_config: Any) -> None:
        import torch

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

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def image_features_from_vision(model: Any, vision_embeds: Any) -> Any:
    """Q-Former + projection on precomputed vision-tower outputs (BLIP-2's get_image_features, step 2-3)."""
    import torch
    from transformers.models.blip_2.modeling_blip_2 import BaseModelOutputWithVisionQformerOutputs

    query = model.query_tokens.expand(vision_embeds.shape[0], -1, -1)
    mask = torch.ones(vision_embeds.shape[:-1], dtype=torch.long)
    out = model.qformer(query_embeds=query, encoder_hidden_states=vision_embeds, encoder_attention_mask=mask)
    return BaseModelOutputWithVisionQformerOutputs(
        pooler_output=model.language_projection(out[0]), qformer_outputs=out
    )


def shifted(
    images: np.ndarray, masks: np.ndarray, max_px: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Each image and its mask moved by up to ``max_px`` pixels each way (edges repeated, mask -1):
    the labels are relations between blocks, which a small shift does not change."""
    if max_px == 0:
        return images, masks
    size = images.shape[1]
    pad = ((0, 0), (max_px, max_px), (max_px, max_px))
    wide_images = np.pad(images, (*pad, (0, 0)), mode="edge")
    wide_masks = np.pad(masks, pad, constant_values=-1)
    out_images = np.empty_like(images)
    out_masks = np.empty_like(masks)
    for i, (dy, dx) in enumerate(rng.integers(0, 2 * max_px + 1, size=(len(images), 2))):
        out_images[i] = wide_images[i, dy : dy + size, dx : dx + size]
        out_masks[i] = wide_masks[i, dy : dy + size, dx : dx + size]
    return out_images, out_masks


def patch_targets(masks: Any, patch_px: int, colors: int) -> tuple[Any, Any]:
    """Per patch: the objects it shows (B, P, colors + 1) and its dominant block (B, P), -1 if none."""
    import torch

    batch, size, _ = masks.shape
    grid = size // patch_px
    pixels = (
        masks.view(batch, grid, patch_px, grid, patch_px)
        .permute(0, 1, 3, 2, 4)
        .reshape(batch, grid * grid, -1)
    )
    counts = torch.nn.functional.one_hot(pixels.long() + 1, colors + 2).sum(2)[..., 1:]  # drop "nothing"
    presence = (counts > 0).float()
    block_counts = counts[..., :colors]
    dominant = block_counts.argmax(-1)
    dominant[block_counts.amax(-1) == 0] = -1
    return presence, dominant


def _train_vision(model: Any, processor: Any, scenes: SceneSet, config: TrainConfig, log: _Log) -> None:
    """Stage 1: scene-level support classes, plus dense per-patch targets (what each patch shows and
    what its block rests on) so that every patch token gets a direct signal."""
    import torch

    vision = model.vision_model
    hidden = vision.config.hidden_size
    classes = len(SUPPORT_CLASSES)
    scene_head = torch.nn.Linear(2 * hidden, len(COLORS) * classes)
    patch_head = torch.nn.Linear(hidden, len(COLORS) + 1 + classes)
    generator = torch.Generator().manual_seed(config.seed + 1)
    with torch.no_grad():
        for head in (scene_head, patch_head):
            head.weight.copy_(torch.randn(head.weight.shape, generator=generator) * 0.02)
            head.bias.zero_()
    parameters = [*vision.parameters(), *scene_head.parameters(), *patch_head.parameters()]
    optimizer = _adamw(parameters, config.vision_lr)
    schedule = _warmup_cosine(optimizer, config.vision_steps)
    rng = np.random.default_rng([config.seed, 1])
    targets = torch.from_numpy(scenes.supports)
    patch_px = vision.config.patch_size
    vision.train()
    running = []
    for step in range(config.vision_steps):
        batch = rng.integers(0, len(scenes.images), size=config.batch_images)
        images, batch_masks = shifted(scenes.images[batch], scenes.masks[batch], config.shift_px, rng)
        out = vision(pixel_values=pixels_from_uint8(images, processor))
        patches = out.last_hidden_state[:, 1:]
        pooled = torch.cat([out.pooler_output, patches.mean(1)], dim=-1)
        logits = scene_head(pooled).view(-1, len(COLORS), classes)
        scene_loss = torch.nn.functional.cross_entropy(logits.flatten(0, 1), targets[batch].flatten())
        presence, dominant = patch_targets(torch.from_numpy(batch_masks), patch_px, len(COLORS))
        patch_logits = patch_head(patches)
        presence_loss = torch.nn.functional.binary_cross_entropy_with_logits(
            patch_logits[..., : len(COLORS) + 1], presence
        )
        support = torch.gather(targets[batch], 1, dominant.clamp(min=0)).masked_fill(dominant < 0, -100)
        support_loss = torch.nn.functional.cross_entropy(
            patch_logits[..., len(COLORS) + 1 :].flatten(0, 1), support.flatten(), ignore_index=-100
        )
        loss = scene_loss + presence_loss + support_loss
        optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        torch.nn.utils.clip_grad_norm_(parameters, 1.0)
        optimizer.step()
        schedule.step()
        with torch.no_grad():
            scene_acc = (logits.argmax(-1) == targets[batch]).float().mean()
            valid = support >= 0
            patch_acc = (
                (patch_logits[..., len(COLORS) + 1 :].argmax(-1)[valid] == support[valid]).float().mean()
            )
        running.append((float(scene_loss.detach()), float(scene_acc), float(patch_acc)))
        if (step + 1) % config.log_every == 0:
            loss_mean, acc, patch_mean = np.mean(running, axis=0)
            log(
                f"vision step {step + 1}/{config.vision_steps}: scene loss {loss_mean:.4f}, "
                f"support accuracy {acc:.3f} (scene), {patch_mean:.3f} (patch)"
            )
            running = []
    vision.eval()


def _query_support_head(model: Any, seed: int) -> Any:
    import torch

    if model.config.num_query_tokens < len(COLORS):
        return None  # too few query tokens for one per colour: no auxiliary loss
    hidden = model.config.qformer_config.hidden_size
    head = torch.nn.Linear(hidden, len(SUPPORT_CLASSES))
    with torch.no_grad():
        head.weight.copy_(
            torch.randn(head.weight.shape, generator=torch.Generator().manual_seed(seed + 2)) * 0.02
        )
        head.bias.zero_()
    return head


def query_support_loss(head: Any, features: Any, supports: Any) -> Any:
    """Query token k states what block COLORS[k] rests on: an organised image side for the LM to read."""
    import torch

    query_out = features.qformer_outputs[0][:, : len(COLORS)]
    return torch.nn.functional.cross_entropy(head(query_out).flatten(0, 1), supports.flatten())


def _train_language(
    model: Any,
    processor: Any,
    bank: QuestionBank,
    scenes: SceneSet,
    config: TrainConfig,
    log: _Log,
    yes_no: tuple[list[int], list[int]],
    checkpoint: Callable[[str], None],
) -> Any:
    import torch

    from doremi_bt.vlm.detector import score_questions

    for parameter in model.vision_model.parameters():
        parameter.requires_grad_(False)
    with torch.no_grad():  # the frozen tower's features, once for the whole set
        # Each chunk is halved as it comes: float32 chunks of a 168k-image set need 5.6 GB more.
        chunks = [
            model.vision_model(
                pixel_values=pixels_from_uint8(scenes.images[i : i + 256], processor)
            ).last_hidden_state.half()
            for i in range(0, len(scenes.images), 256)
        ]
        cache = torch.cat(chunks)
        del chunks
    log(f"cached vision features {tuple(cache.shape)}")
    query_head = _query_support_head(model, config.seed)
    supports = torch.from_numpy(scenes.supports)
    parameters = [p for p in model.parameters() if p.requires_grad]
    parameters += list(query_head.parameters()) if query_head is not None else []
    optimizer = _adamw(parameters, config.language_lr)
    schedule = _warmup_cosine(optimizer, config.language_steps)
    rng = np.random.default_rng([config.seed, 2])
    running = []
    for step in range(config.language_steps):
        rows = torch.from_numpy(rng.integers(0, len(bank), size=config.batch_questions))
        scenes_in = bank.scene[rows]
        unique, index = torch.unique(scenes_in, return_inverse=True)
        features = image_features_from_vision(model, cache[unique].float())
        log_odds = score_questions(
            model, features, index, bank.input_ids[rows], bank.attention_mask[rows], *yes_no
        )
        loss = torch.nn.functional.binary_cross_entropy_with_logits(log_odds, bank.labels[rows])
        if query_head is not None:
            loss = loss + query_support_loss(query_head, features, supports[unique])
        optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        torch.nn.utils.clip_grad_norm_(parameters, 1.0)
        optimizer.step()
        schedule.step()
        running.append(
            (
                float(loss.detach()),
                float(((log_odds.detach() > 0).float() == bank.labels[rows]).float().mean()),
            )
        )
        if (step + 1) % config.log_every == 0:
            loss_mean, acc = np.mean(running, axis=0)
            log(f"language step {step + 1}/{config.language_steps}: loss {loss_mean:.4f}, accuracy {acc:.3f}")
            running = []
        if (step + 1) % config.checkpoint_every == 0:
            checkpoint(f"language step {step + 1}")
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
    query_head: Any = None,
    shift_px: int = 0,
) -> None:
    """End-to-end steps: ``batch_images`` images, all their questions, one vision pass per image
    (each image shifted by up to ``shift_px`` pixels, as in stage 1)."""
    import torch

    from doremi_bt.vlm.detector import score_questions

    by_scene: dict[int, list[int]] = {}
    for row, scene in enumerate(bank.scene.tolist()):
        by_scene.setdefault(scene, []).append(row)
    scene_ids = np.array(sorted(by_scene))
    parameters = [p for p in model.parameters() if p.requires_grad]
    if query_head is not None:
        parameters += list(query_head.parameters())
    supports = torch.from_numpy(scenes.supports)
    optimizer = _adamw(parameters, lr)
    schedule = _warmup_cosine(optimizer, steps)
    model.train()
    running = []
    for step in range(steps):
        chosen = rng.choice(scene_ids, size=min(batch_images, len(scene_ids)), replace=False)
        rows = torch.tensor([r for s in chosen for r in by_scene[int(s)]])
        index = torch.tensor([i for i, s in enumerate(chosen) for _ in by_scene[int(s)]])
        images, _ = shifted(scenes.images[chosen], scenes.masks[chosen], shift_px, rng)
        pixels = pixels_from_uint8(images, processor)
        features = model.get_image_features(pixel_values=pixels, return_dict=True)
        log_odds = score_questions(
            model, features, index, bank.input_ids[rows], bank.attention_mask[rows], *yes_no
        )
        loss = torch.nn.functional.binary_cross_entropy_with_logits(log_odds, bank.labels[rows])
        if query_head is not None:
            loss = loss + query_support_loss(query_head, features, supports[torch.from_numpy(chosen)])
        optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        torch.nn.utils.clip_grad_norm_(parameters, 1.0)
        optimizer.step()
        schedule.step()
        running.append(
            (
                float(loss.detach()),
                float(((log_odds.detach() > 0).float() == bank.labels[rows]).float().mean()),
            )
        )
        if (step + 1) % log_every == 0:
            loss_mean, acc = np.mean(running, axis=0)
            log(f"{label} step {step + 1}/{steps}: loss {loss_mean:.4f}, accuracy {acc:.3f}")
            running = []
        if checkpoint is not None and (step + 1) % checkpoint_every == 0:
            checkpoint(f"{label} step {step + 1}")
    model.eval()


def _load_weights(model: Any, folder: str, prefix: str) -> None:
    """Load the weights under ``prefix`` ("" for all) from a model folder written by train."""
    from safetensors.torch import load_file

    path = Path(folder) / "model.safetensors"
    if not path.is_file():
        raise ConfigError(f"{folder!r} has no model.safetensors; accepted: a model folder from train")
    weights = load_file(str(path))
    part = {k[len(prefix) :]: v for k, v in weights.items() if k.startswith(prefix)}
    target = model.vision_model if prefix else model
    result = target.load_state_dict(part, strict=False)
    missing = [k for k in result.missing_keys if not k.endswith("lm_head.weight")]  # tied to the embeddings
    if missing or result.unexpected_keys:
        raise ConfigError(
            f"{folder!r} does not fit this model: missing {missing[:5]}, "
            f"unexpected {result.unexpected_keys[:5]}"
        )
    if not prefix:
        model.tie_weights()


def train(
    config: TrainConfig, spec: SmallBlip2Spec | None = None, echo: Callable[[str], None] | None = print
) -> Path:
    """Run all stages and write the model folder ``config.out_dir``; returns it."""
    import torch

    from doremi_bt.vlm.evaluate import evaluate_model

    torch.set_num_threads(config.threads)
    out = Path(config.out_dir)
    log = _Log(out / "train.log", echo)
    scenes = SceneSet.load_many(config.train_set)
    heldout = SceneSet.load(config.heldout_set) if config.heldout_set else None
    spec = spec or SmallBlip2Spec.for_image_size(scenes.config.image_size_px)
    if spec.image_size_px != scenes.images.shape[1]:
        raise ConfigError(
            f"the scene set's images are {scenes.images.shape[1]} px but the model takes "
            f"{spec.image_size_px} px; render the set at the model's size"
        )
    model, tokenizer, processor = build_small_blip2(spec, config.seed)
    log(
        f"model: {sum(p.numel() for p in model.parameters()):,} parameters; "
        f"{len(scenes.images)} scenes, {len(scenes.questions)} questions"
    )
    bank = QuestionBank(scenes, tokenizer, model.config)
    yes_no = answer_token_ids(tokenizer)

    def checkpoint(stage: str) -> None:
        save_small_blip2(model, tokenizer, processor, out)
        summary = {"stage": stage, "train": asdict(config), "spec": asdict(spec)}
        if heldout is not None:
            result = evaluate_model(model, tokenizer, processor, heldout)
            summary["heldout"] = result.to_dict()
            log(f"checkpoint at {stage}: held-out {result.summary()}")
        (out / "training.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")

    if config.resume_from:
        _load_weights(model, config.resume_from, "")
        log(f"all weights from {config.resume_from} (stage 1 skipped)")
    elif config.vision_from:
        _load_weights(model, config.vision_from, "vision_model.")
        log(f"vision tower from {config.vision_from} (stage 1 skipped)")
    else:
        _train_vision(model, processor, scenes, config, log)
        save_small_blip2(model, tokenizer, processor, out)  # a tower to resume from (--vision-from)
        log(f"vision tower saved to {out}")
    query_head = _train_language(model, processor, bank, scenes, config, log, yes_no, checkpoint)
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
        )
    checkpoint("done")
    log(f"wrote {out}")
    return out


def tiny_config(config: TrainConfig) -> TrainConfig:
    """A few steps of every stage (for tests)."""
    return replace(
        config,
        vision_steps=3,
        language_steps=3,
        joint_steps=2,
        batch_images=4,
        batch_questions=8,
        log_every=1,
        checkpoint_every=1000,
    )
