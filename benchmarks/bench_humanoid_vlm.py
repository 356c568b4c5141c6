"""Table 2 from learned detectors: DoReMi with the humanoid detector before fine-tuning, DoReMi-FT
with it after (the task's LoRA adapter merged), and IM with the after detector, beside the
paper's DoReMi, DoReMi-FT and IM columns.

Two sweeps of the ``humanoid`` grid, each resumable in its own folder; the script prints them:

    doremi-bt bench humanoid --detector vlm:finetuned=0 --strategies doremi --out OUT/before
    doremi-bt bench humanoid --detector vlm --strategies inner-monologue,doremi --out OUT/after

The after sweep's DoReMi is the DoReMi-FT column. ``--before``/``--after`` take other detector
specs (e.g. ``blip2:DIR`` for a model not bundled). The table goes to stdout and OUT/table.md.

Run: .venv/bin/python benchmarks/bench_humanoid_vlm.py --out out/bench-humanoid-vlm \
         [--tasks move-box,obstacle-avoidance] [--seeds 4] [--episodes 12]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from doremi_bt.bench import make_jobs, read_rows, row_key, run_sweep
from doremi_bt.bench_report import Grid, abort_table, markdown_table
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.registry import BENCHMARKS

FINETUNED = "doremi-ft"  # the after sweep's "doremi", relabelled: the paper's DoReMi-FT column
SWEEPS = {"before": ("doremi",), "after": ("inner-monologue", "doremi")}


def learned_grid(tasks: list[str] | None) -> Grid:
    grid = BENCHMARKS.get("humanoid")
    settings = [s for s in grid.settings if tasks is None or s.task in tasks]
    if tasks is not None and sorted({s.task for s in settings}) != sorted(set(tasks)):
        known = sorted({s.task for s in grid.settings})
        raise ConfigError(f"--tasks {','.join(tasks)}; accepted: a subset of {', '.join(known)}")
    return dataclasses.replace(
        grid,
        title="Table 2 from learned detectors (humanoid, simulation)",
        settings=settings,
        strategies=("inner-monologue", "doremi", FINETUNED),
        timed_strategies=("doremi", FINETUNED),
        paper_column={"inner-monologue": "im", "doremi": "doremi", FINETUNED: "doremi_ft"},
        paper_time_column={},  # the paper times only DoReMi-FT
        strategy_titles={"inner-monologue": "IM", "doremi": "DoReMi", FINETUNED: "DoReMi-FT"},
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="output folder; re-running resumes")
    parser.add_argument("--tasks", default=None, help="comma-separated subset of the grid's tasks")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=12, help="episodes per seed")
    parser.add_argument("--before", default="vlm:finetuned=0", help="detector of the DoReMi column")
    parser.add_argument("--after", default="vlm", help="detector of the DoReMi-FT and IM columns")
    parser.add_argument("--workers", type=int, default=None, help="parallel episodes (default: CPU cores)")
    args = parser.parse_args()
    try:
        tasks = [t.strip() for t in args.tasks.split(",") if t.strip()] if args.tasks else None
        grid = learned_grid(tasks)
        out = Path(args.out)
        rows = []
        for sweep, detector in (("before", args.before), ("after", args.after)):
            jobs = make_jobs(grid.settings, SWEEPS[sweep], args.seeds, args.episodes, detector)
            print(
                f"doremi-bt bench humanoid --detector {detector} --strategies {','.join(SWEEPS[sweep])} "
                f"--seeds {args.seeds} --episodes {args.episodes} --out {out / sweep}",
                file=sys.stderr,
            )
            (out / sweep).mkdir(parents=True, exist_ok=True)
            path = run_sweep(jobs, out / sweep, workers=args.workers, progress=False)
            keys = {job.key for job in jobs}
            for row in read_rows(path):
                if row_key(row) in keys:
                    relabel = sweep == "after" and row["strategy"] == "doremi"
                    rows.append({**row, "strategy": FINETUNED} if relabel else row)
        detectors = f"DoReMi: {args.before}; DoReMi-FT and IM: {args.after}.\n\n"
        text = markdown_table(grid, rows) + "\n" + detectors + abort_table(grid, rows)
        (out / "table.md").write_text(text, encoding="utf-8")
        print(text)
    except DoremiError as error:
        print(f"bench_humanoid_vlm: error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
