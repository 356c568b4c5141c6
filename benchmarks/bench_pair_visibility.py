"""How often a detector reads a stacked pair "X on Y" as stacked, by how many pixels of X the
camera sees: pairs with a block on X (a tower's lower pairs, the loop's misread) apart from the
others. If recall falls with the pixels, the misread is one of resolution, not of coverage.

    .venv/bin/python benchmarks/bench_pair_visibility.py --scenes out/vlm/eval-named.npz
    .venv/bin/python benchmarks/bench_pair_visibility.py --model out/vlm/blip2-loop --views 2 --scenes ...
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.vlm.dataset import SceneSet
from doremi_bt.vlm.detector import BUNDLED_WEIGHTS
from doremi_bt.vlm.evaluate import (
    EVAL_DTYPES,
    has_block_on,
    model_probabilities,
    prepare_evaluation,
    upper_block_slot,
)

PIXEL_BINS = (0, 20, 30, 40, 60)  # lower edges of the bins of X's visible pixels


def recall_rows(scenes: SceneSet, probabilities: np.ndarray, threshold: float) -> list[str]:
    """Markdown rows: per kind of pair and bin of X's visible pixels, the stacked pairs and recall."""
    counts: dict[tuple[bool, int], list[bool]] = {}
    for row, question in enumerate(scenes.questions):
        slot = upper_block_slot(scenes, question.scene, question.text)
        if not question.label or slot is None:
            continue
        visible = int((scenes.masks[question.scene] == slot).sum())
        edge = max(e for e in PIXEL_BINS if e <= visible)
        covered = has_block_on(scenes, question.scene, slot)
        counts.setdefault((covered, edge), []).append(bool(probabilities[row] >= threshold))
    lines = ["| pair | X's visible pixels | stacked pairs | read as stacked |", "|---|---|---|---|"]
    for (covered, edge), read in sorted(counts.items()):
        upper = PIXEL_BINS[PIXEL_BINS.index(edge) + 1] if edge != PIXEL_BINS[-1] else None
        span = f"{edge}-{upper - 1}" if upper else f">= {edge}"
        kind = "a block on X (lower pair)" if covered else "nothing on X"
        lines.append(f"| {kind} | {span} | {len(read)} | {np.mean(read):.3f} |")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", default=str(BUNDLED_WEIGHTS))
    parser.add_argument("--scenes", required=True, help="an arm scene set, or several comma-separated")
    parser.add_argument("--views", type=int, default=None, help="1 or 2 (default: as detector eval)")
    parser.add_argument("--threshold", type=float, default=0.5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dtype", choices=EVAL_DTYPES, default=None, help="default: as detector eval")
    args = parser.parse_args()
    try:
        setup = prepare_evaluation(args.model, args.views, args.threads, args.threshold, args.dtype)
        scenes = SceneSet.load_many(args.scenes)
        if not any(
            q.label and upper_block_slot(scenes, q.scene, q.text) is not None for q in scenes.questions
        ):
            raise ConfigError(
                f"{args.scenes!r} asks of no stacked block pair ('X on Y', both blocks); accepted: an arm "
                "scene set (doremi-bt detector dataset)"
            )
        model, tokenizer, processor, qformer_tokenizer = setup.load()
    except (ConfigError, DetectorError) as error:
        print(f"bench_pair_visibility: error: {error}", file=sys.stderr)
        return 2
    probabilities = np.array(
        model_probabilities(
            model, tokenizer, processor, scenes, views=setup.views, qformer_tokenizer=qformer_tokenizer
        )
    )
    print(f"{args.model} on {args.scenes} ({setup.views} view(s), {setup.dtype}, threshold {args.threshold})")
    print("\n".join(recall_rows(scenes, probabilities, args.threshold)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
