"""Success, false aborts and reaction latency against the detector's latency (``lagged:S:oracle``),
DoReMi beside Inner Monologue on the disturbed arm settings: what a 1 Hz or a cloud VLM costs.

The detector is the oracle, so that what changes is the answers' delay alone. Each latency is one
``doremi-bt bench arm`` run in its own folder (re-running resumes); the report and the plot read
the rows back.

    .venv/bin/python benchmarks/bench_latency.py --out out/bench-latency            # runs, then reports
    .venv/bin/python benchmarks/bench_latency.py --out out/bench-latency --report-only
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from doremi_bt.bench import read_rows
from doremi_bt.bench_report import summarise
from doremi_bt.cli import main as doremi_bt

LATENCIES_S = (0.0, 0.2, 0.5, 1.0, 2.0)
SETTINGS = ("pick-place p=0.2", "pick-place p=0.3", "stack n=2.0;p=0.1", "stack n=3.0;p=0.1")
STRATEGIES = {"doremi": "DoReMi", "inner-monologue": "IM"}
HEAD = (
    "latency [s]",
    "setting",
    "strategy",
    "success",
    "time [s]",
    "aborts (false)",
    "reaction [s]",
    "queries",
)


def run_dir(out: Path, latency_s: float) -> Path:
    return out / f"latency-{latency_s:g}"


def figures(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """What one cell (a latency, a setting, a strategy) of the sweep measured: the bench table's
    summary (``doremi_bt.bench_report.summarise``: success and time over seeds, aborts, latencies)
    and the mean detector queries an episode."""
    (summary,) = summarise(rows).values()
    return {
        "episodes": summary.episodes,
        "success": summary.success_mean / 100.0,
        "wins": sum(1 for r in rows if r["success"] == "True"),
        "time_s": summary.time_mean,
        "aborts": summary.aborts,
        "false_aborts": summary.false_aborts,
        "reaction_s": statistics.median(summary.latencies_s) if summary.latencies_s else None,
        "queries": statistics.mean(int(r["detector_queries"] or 0) for r in rows),
    }


def sweep(out: Path) -> dict[tuple[float, str, str], dict[str, Any]]:
    cells = {}
    for latency_s in LATENCIES_S:
        rows = read_rows(run_dir(out, latency_s) / "episodes.csv")
        for setting in SETTINGS:
            task, _, disturbance = setting.partition(" ")
            for strategy in STRATEGIES:
                mine = [
                    r
                    for r in rows
                    if (r["task"], r["disturbance"], r["strategy"]) == (task, disturbance, strategy)
                ]
                if mine:
                    cells[(latency_s, setting, strategy)] = figures(mine)
    return cells


def _number(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def report(cells: Mapping[tuple[float, str, str], Mapping[str, Any]]) -> str:
    lines = ["| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    for (latency_s, setting, strategy), cell in cells.items():
        lines.append(
            "| "
            + " | ".join(
                [
                    f"{latency_s:g}",
                    setting,
                    STRATEGIES[strategy],
                    f"{cell['wins']}/{cell['episodes']}",
                    _number(cell["time_s"], 1),
                    f"{cell['aborts']} ({cell['false_aborts']})",
                    _number(cell["reaction_s"], 2),
                    _number(cell["queries"], 1),
                ]
            )
            + " |"
        )
    return "\n".join(lines) + "\n"


def plot(cells: Mapping[tuple[float, str, str], Mapping[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("success", "success rate"),
        ("time_s", "time of successes [s]"),
        ("false_aborts", "false aborts"),
        ("reaction_s", "median reaction [s]"),
    )
    figure, axes = plt.subplots(
        len(panels), len(SETTINGS), figsize=(4 * len(SETTINGS), 3 * len(panels)), squeeze=False
    )
    for column, setting in enumerate(SETTINGS):
        for row, (key, label) in enumerate(panels):
            ax = axes[row][column]
            for strategy, title in STRATEGIES.items():
                points = [
                    (latency_s, cells[(latency_s, setting, strategy)][key])
                    for latency_s in LATENCIES_S
                    if (latency_s, setting, strategy) in cells
                    and cells[(latency_s, setting, strategy)][key] is not None
                ]
                if points:
                    ax.plot(*zip(*points, strict=True), marker="o", label=title)
            ax.set_xlabel("detector latency [s]")
            ax.set_xlim(-0.1, max(LATENCIES_S) + 0.1)
            ax.set_ylabel(label)
            if row == 0:
                ax.set_title(setting)
                ax.set_ylim(0, 1.05)
            ax.grid(alpha=0.3)
    axes[0][0].legend()
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/bench-latency")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--report-only", action="store_true", help="report what the runs' episodes.csv hold")
    args = parser.parse_args()
    out = Path(args.out)
    if not args.report_only:
        tasks = sorted({s.partition(" ")[0] for s in SETTINGS})
        disturbances = sorted({s.partition(" ")[2] for s in SETTINGS})
        for latency_s in LATENCIES_S:
            code = doremi_bt(
                [
                    "bench",
                    "arm",
                    "--out",
                    str(run_dir(out, latency_s)),
                    "--tasks",
                    ",".join(tasks),
                    "--disturbances",
                    ",".join(disturbances),
                    "--strategies",
                    ",".join(STRATEGIES),
                    "--detector",
                    f"lagged:{latency_s:g}:oracle",
                    "--seeds",
                    str(args.seeds),
                    "--episodes",
                    str(args.episodes),
                    "--workers",
                    str(args.workers),
                    "--no-progress",
                ]
            )
            if code not in (0, 1):  # 1: some episodes failed, which the sweep measures
                raise SystemExit(code)
    cells = sweep(out)
    text = report(cells)
    (out / "latency.md").write_text(text, encoding="utf-8")
    plot(cells, out / "latency.png")
    print(text)
    print(f"plot: {out / 'latency.png'}")


if __name__ == "__main__":
    main()
