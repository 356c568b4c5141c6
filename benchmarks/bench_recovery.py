"""Recovery figures for situations nobody tuned for (the ``recovery`` grid), per setting and strategy:
success, time, replans, aborts and false aborts, median reaction latency, phantom put-downs (a place
that found nothing held), the longest run of one step failing the same way, and the failure reasons.

    .venv/bin/python benchmarks/bench_recovery.py --out out/bench-recovery   # runs the grid, then reports
    .venv/bin/python benchmarks/bench_recovery.py --out out/bench-recovery --report-only
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from doremi_bt.bench import read_rows
from doremi_bt.cli import main as doremi_bt
from trees.bench_grids_recovery import RECOVERY

_LABEL = re.compile(r"^\(\d+\)\s*")
_PHANTOM = re.compile(r"^Place .*: failed \((nothing is held|not holding)")
HEAD = (
    "setting",
    "strategy",
    "success",
    "time [s]",
    "replans",
    "aborts (false)",
    "latency [s]",
    "phantom put-downs",
    "longest repeat",
)


def _steps(row: Mapping[str, Any]) -> list[str]:
    return [_LABEL.sub("", s) for s in json.loads(row["steps"] or "[]")]


def longest_repeat(steps: Sequence[str]) -> int:
    """The longest run of one step ending the same way, not a success, in a row."""
    longest = run = 0
    previous = None
    for step in steps:
        failed = not step.endswith(": succeeded")
        run = run + 1 if failed and step == previous else 1
        previous = step
        if failed:
            longest = max(longest, run)
    return longest


def _mean(values: Sequence[float], digits: int) -> str:
    return f"{statistics.mean(values):.{digits}f}" if values else "–"


def _row(setting: str, strategy: str, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    wins = [r for r in rows if r["success"] == "True"]
    latencies = [x for r in rows for x in json.loads(r["reaction_latencies_s"] or "[]")]
    aborts = sum(int(r["aborts"] or 0) for r in rows)
    false_aborts = sum(int(r["false_aborts"] or 0) for r in rows)
    return [
        setting,
        strategy,
        f"{len(wins)}/{len(rows)}",
        _mean([float(r["exec_time_s"]) for r in wins], 1),
        _mean([float(r["replans"] or 0) for r in rows], 1),
        f"{aborts} ({false_aborts})",
        f"{statistics.median(latencies):.2f}" if latencies else "–",
        str(sum(1 for r in rows for s in _steps(r) if _PHANTOM.match(s))),
        str(max(longest_repeat(_steps(r)) for r in rows)),
    ]


def report(rows: Sequence[Mapping[str, Any]]) -> str:
    lines = [f"## {RECOVERY.title}", "", "| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    reasons: Counter[tuple[str, str]] = Counter()
    for setting in RECOVERY.settings:
        for strategy in RECOVERY.strategies:
            key = (setting.task, setting.disturbance, strategy)
            mine = [r for r in rows if (r["task"], r["disturbance"], r["strategy"]) == key]
            if not mine:
                continue
            title = RECOVERY.strategy_titles[strategy]
            lines.append("| " + " | ".join(_row(f"{setting.task} {setting.disturbance}", title, mine)) + " |")
            for r in mine:
                if r["success"] != "True":
                    reasons[(title, re.sub(r"\d+(\.\d+)?", "#", r["failure_reason"] or "?")[:100])] += 1
    lines += ["", "Failure reasons (numbers as #):", ""]
    lines += [f"- {strategy}: {n} × {reason}" for (strategy, reason), n in sorted(reasons.items())]
    every = [
        x for r in rows if r["strategy"] == "doremi" for x in json.loads(r["reaction_latencies_s"] or "[]")
    ]
    if every:
        lines += [
            "",
            f"DoReMi's median reaction latency over every setting: {statistics.median(every):.3f} s "
            f"({len(every)} true aborts).",
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/bench-recovery")
    parser.add_argument("--seeds", type=int, default=RECOVERY.seeds)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--report-only", action="store_true", help="report what episodes.csv holds")
    args = parser.parse_args()
    out = Path(args.out)
    if not args.report_only:
        argv = [
            "bench",
            "recovery",
            "--out",
            str(out),
            "--seeds",
            str(args.seeds),
            "--workers",
            str(args.workers),
        ]
        doremi_bt([*argv, "--episodes", "1", "--no-progress"])
    text = report(read_rows(out / "episodes.csv"))
    (out / "recovery.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
