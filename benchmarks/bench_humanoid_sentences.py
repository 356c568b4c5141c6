"""A humanoid detector's accuracy per task, split into the sentences DoReMi's planner asks (its
constraints, the paper's detection questions) and those only Inner Monologue's scene description
states (``robots.humanoid_scene_questions.described_sentences``: the box on the sofa, foods on the
stands, the obstacle's side as it is).

    .venv/bin/python benchmarks/bench_humanoid_sentences.py --scenes out/hum5/eval.npz \
        [--model doremi_bt/vlm/weights_humanoid] [--threads 2]
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

from doremi_bt.errors import DoremiError
from doremi_bt.vlm.bundled import HUMANOID_WEIGHTS
from doremi_bt.vlm.evaluate import Confusion


def description_only() -> dict[str, set[str]]:
    """Per task, the sentences only its scene description states, about every object."""
    from robots.humanoid_scene_questions import COURSE, MOVE_BOX, PREPARE_FOOD, described_sentences
    from trees.humanoid_tasks import FOODS

    objects = ("box", *FOODS)
    return {
        task: {text for _, text in described_sentences(task, objects)}
        for task in (COURSE, MOVE_BOX, PREPARE_FOOD)
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenes", required=True, help="a humanoid scene set (.npz)")
    parser.add_argument("--model", default=str(HUMANOID_WEIGHTS))
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    if args.threads < 1:
        parser.error("--threads takes an integer >= 1")
    try:
        import torch

        from doremi_bt.vlm.dataset import SceneSet
        from doremi_bt.vlm.detector import check_model_folder
        from doremi_bt.vlm.evaluate import model_probabilities
        from doremi_bt.vlm.model import load_checkpoint

        scenes = SceneSet.load(args.scenes)
        folder = check_model_folder(args.model)
    except DoremiError as error:
        print(f"{Path(sys.argv[0]).name}: error: {error}", file=sys.stderr)
        return 2
    if not any(":" in q.kind for q in scenes.questions):
        print(f"{Path(sys.argv[0]).name}: error: {args.scenes} holds no humanoid questions", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    model, tokenizer, processor, qformer_tokenizer = load_checkpoint(folder)
    probabilities = model_probabilities(
        model, tokenizer, processor, scenes, qformer_tokenizer=qformer_tokenizer
    )
    described = description_only()
    rows: dict[tuple[str, str], tuple[list[bool], list[bool]]] = defaultdict(lambda: ([], []))
    for question, p in zip(scenes.questions, probabilities, strict=True):
        task = question.kind.partition(":")[0]
        part = "description only" if question.text in described[task] else "planner's constraints"
        labels, predicted = rows[(task, part)]
        labels.append(question.label)
        predicted.append(p >= 0.5)
    for (task, part), (labels, predicted) in sorted(rows.items()):
        print(f"{task:<20} {part:<22} {Confusion.from_predictions(labels, predicted).row()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
