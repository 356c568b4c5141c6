"""Where a humanoid detector loses a question kind: probes on its vision tower's tokens and on its
Q-Former's query tokens, beside the model's own answers.

A per-sentence head (linear, or a small MLP) pooled over the tokens by a soft maximum is trained
on one kind's questions of a train set and scored on an eval set. A kind the tower's probe reads
well and the query tokens' probe does not is lost between the tower and the language model.

    .venv/bin/python benchmarks/bench_humanoid_probe.py --model out/hum8/model \\
        --train-set out/hum8/train.npz --eval-set out/hum8/eval.npz --kind prepare-food:on_table
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import torch
from transformers import AutoImageProcessor, Blip2ForConditionalGeneration

from doremi_bt.errors import DoremiError
from doremi_bt.vlm.dataset import SceneSet
from doremi_bt.vlm.image_features import image_features
from doremi_bt.vlm.pixels import pixels_from_uint8

PROBE_STEPS = 1500


def features(model, processor, scenes: SceneSet, kind: str, limit: int, query_tokens: bool):
    """(tokens (N, T, H), the kind's questions, scene -> row) of up to ``limit`` images asked ``kind``."""
    asked = sorted({q.scene for q in scenes.questions if q.kind == kind})[:limit]
    if not asked:
        raise DoremiError(f"no {kind!r} questions in the set; accepted: one of its question kinds")
    row = {scene: i for i, scene in enumerate(asked)}
    chunks = []
    with torch.no_grad():
        for start in range(0, len(asked), 256):
            pixels = pixels_from_uint8(scenes.images[asked[start : start + 256]], processor)
            tokens = model.vision_model(pixel_values=pixels).last_hidden_state
            chunks.append(image_features(model, tokens, None)[0].pooler_output if query_tokens else tokens)
    questions = [q for q in scenes.questions if q.kind == kind and q.scene in row]
    return torch.cat(chunks), questions, row


def probe_accuracy(train, evaluation, hidden: int | None) -> float:
    """Held-out accuracy of a pooled per-sentence head trained on ``train`` (linear if no ``hidden``)."""
    sentences = sorted({q.text for q in train[1] + evaluation[1]})
    column = {text: k for k, text in enumerate(sentences)}

    def targets(tokens, questions, row):
        wanted = torch.full((len(tokens), len(sentences)), -1.0)
        for q in questions:
            wanted[row[q.scene], column[q.text]] = float(q.label)
        return wanted

    width = train[0].shape[-1]
    torch.manual_seed(0)
    if hidden is None:
        head = torch.nn.Linear(width, len(sentences))
    else:
        head = torch.nn.Sequential(
            torch.nn.Linear(width, hidden), torch.nn.GELU(), torch.nn.Linear(hidden, len(sentences))
        )
    optimizer = torch.optim.AdamW(head.parameters(), 3e-3, weight_decay=1e-4)
    tokens, wanted = train[0], targets(*train)
    generator = torch.Generator().manual_seed(0)
    for _ in range(PROBE_STEPS):
        batch = torch.randint(0, len(tokens), (128,), generator=generator)
        logits = torch.logsumexp(head(tokens[batch]), 1) - math.log(tokens.shape[1])
        asked = wanted[batch] >= 0
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits[asked], wanted[batch][asked])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        logits = torch.logsumexp(head(evaluation[0]), 1) - math.log(evaluation[0].shape[1])
        wanted = targets(*evaluation)
        asked = wanted >= 0
        return float(((logits[asked] > 0).float() == wanted[asked]).float().mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--train-set", required=True)
    parser.add_argument("--eval-set", required=True)
    parser.add_argument("--kind", default="prepare-food:on_table")
    parser.add_argument("--train-images", type=int, default=6000)
    args = parser.parse_args()
    if not Path(args.model, "config.json").is_file():
        parser.error(f"--model {args.model!r} is not a model folder; accepted: a folder of 'detector train'")
    torch.set_num_threads(2)
    try:
        model = Blip2ForConditionalGeneration.from_pretrained(args.model, local_files_only=True).eval()
        processor = AutoImageProcessor.from_pretrained(args.model, local_files_only=True)
        train_set, eval_set = SceneSet.load_many(args.train_set), SceneSet.load_many(args.eval_set)
        for name, query in (("tower tokens", False), ("query tokens", True)):
            train = features(model, processor, train_set, args.kind, args.train_images, query)
            evaluation = features(model, processor, eval_set, args.kind, len(eval_set.images), query)
            linear, mlp = probe_accuracy(train, evaluation, None), probe_accuracy(train, evaluation, 256)
            print(
                f"{args.kind}, {name}: linear probe {linear:.3f}, MLP probe {mlp:.3f} "
                f"({len(evaluation[1])} held-out questions, {len(train[1])} train)"
            )
    except (DoremiError, OSError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
