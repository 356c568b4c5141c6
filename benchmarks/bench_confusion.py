"""The arm table with the oracle at the paper's VLM confusion rates: IM, DoReMi with confirmations
1 and 2, IM-Oracle, before or after the paper's fine-tuning.

The rates pool the paper's three confusion tables of a phase (``vlm_accuracy.csv``, held in
``doremi_bt.detector.PAPER_CONFUSION``; it has none for the arm). Positive means the constraint
holds: TPR = tp / (tp + fn) is the chance of a Yes when it holds, FPR = fp / (fp + tn) the chance
of a Yes when it does not. Once the rates are known this is one ``doremi-bt bench`` command,
which this script prints (and runs, titling the table with the phase and the pooled counts):

    doremi-bt bench arm --detector oracle:tpr=0.9135,fpr=0.1867 \
        --strategies inner-monologue,doremi,doremi:confirmations=2,im-oracle --out out/bench-confusion-before

    .venv/bin/python benchmarks/bench_confusion.py before_finetune --out out/bench-confusion-before
    .venv/bin/python benchmarks/bench_confusion.py after_finetune --out out/bench-confusion-after --seeds 2
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from doremi_bt.bench import make_jobs, read_rows, row_key, run_sweep
from doremi_bt.bench_report import abort_table, for_strategies, markdown_table
from doremi_bt.detector import PAPER_CONFUSION, ConfusionRates
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.registry import BENCHMARKS

PHASES = sorted({phase for _task, phase in PAPER_CONFUSION})


def pooled_rates(phase: str) -> tuple[tuple[int, int, int, int], ConfusionRates]:
    """The summed (tp, fn, fp, tn) of ``phase`` over the paper's tasks, and their rates."""
    counts = [c for (_task, p), c in PAPER_CONFUSION.items() if p == phase]
    if not counts:
        raise ConfigError(f"unknown phase {phase!r}; accepted: {', '.join(PHASES)}")
    tp, fn, fp, tn = (sum(c[i] for c in counts) for i in range(4))
    return (tp, fn, fp, tn), ConfusionRates.from_counts(tp, fn, fp, tn)


COLUMNS = ("inner-monologue", "doremi", "doremi:confirmations=2", "im-oracle")


def sweep(phase: str, out: Path, seeds: int, episodes: int, workers: int | None) -> str:
    """Run (or resume) the sweep in ``out`` and return the tables, also written to out/table.md."""
    (tp, fn, fp, tn), rates = pooled_rates(phase)
    detector = f"oracle:tpr={rates.tpr:.4f},fpr={rates.fpr:.4f}"
    print(
        f"doremi-bt bench arm --detector {detector} --strategies {','.join(COLUMNS)} "
        f"--seeds {seeds} --episodes {episodes} --out {out}",
        file=sys.stderr,
    )
    grid = for_strategies(BENCHMARKS.get("arm"), COLUMNS)
    jobs = make_jobs(grid.settings, COLUMNS, seeds, episodes, detector)
    path = run_sweep(jobs, out, workers=workers, progress=False)
    keys = {job.key for job in jobs}
    rows = [row for row in read_rows(path) if row_key(row) in keys]
    titled = dataclasses.replace(
        grid, title=f"Arm, oracle at the paper's {phase.replace('_', ' ')} rates ({detector})"
    )
    counts = f"Pooled counts: tp={tp} fn={fn} fp={fp} tn={tn}.\n\n"
    text = markdown_table(titled, rows) + "\n" + counts + abort_table(titled, rows)
    (out / "table.md").write_text(text, encoding="utf-8")
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("phase", help=f"one of: {', '.join(PHASES)}")
    parser.add_argument("--out", required=True, help="output folder; re-running resumes")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=12, help="episodes per seed")
    parser.add_argument("--workers", type=int, default=None, help="parallel episodes (default: CPU cores)")
    args = parser.parse_args()
    try:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        print(sweep(args.phase, out, args.seeds, args.episodes, args.workers))
    except DoremiError as error:
        print(f"bench_confusion: error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
