"""Benchmark reports: success rate (mean ± std over seeds) and execution time per setting and
strategy, as a markdown table laid out like the paper's with its numbers beside ours, and plots.

Std is the population std over seeds (numpy's default). Execution time is the mean over a seed's
successful episodes, then mean ± std over seeds, shown where the mean success rate is at least
``TIME_SHOWN_FROM_SUCCESS`` (the paper leaves those cells blank below its high-success settings).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.bench import Setting
from doremi_bt.strategy_spec import strategy_name

TIME_SHOWN_FROM_SUCCESS = 80.0  # [%]


@dataclass(frozen=True)
class Panel:
    """One plot panel: settings along an x axis (a disturbance value)."""

    title: str
    x_label: str
    points: Sequence[tuple[Setting, float]]


@dataclass(frozen=True)
class Grid:
    """A benchmark: its settings and strategies, and the paper's table to compare with."""

    name: str
    title: str
    settings: Sequence[Setting]
    strategies: Sequence[str]
    timed_strategies: Sequence[str]
    paper: Mapping[tuple[str, str], Mapping[str, str]]
    paper_task: Mapping[str, str]
    paper_column: Mapping[str, str]
    strategy_titles: Mapping[str, str]
    panels: Sequence[Panel] = field(default_factory=list)
    # Where the paper reports a strategy's times under another column (Table 2: DoReMi-FT).
    paper_time_column: Mapping[str, str] = field(default_factory=dict)
    seeds: int = 4
    episodes: int = 12

    def paper_value(self, setting: Setting, strategy: str, suffix: str) -> float | None:
        row = self.paper.get((self.paper_task.get(setting.task, setting.task), setting.disturbance))
        timed = suffix.startswith("time")
        column = (self.paper_time_column.get(strategy) if timed else None) or self.paper_column.get(strategy)
        if row is None or column is None:
            return None
        text = row.get(f"{column}_{suffix}", "")
        return float(text) if text not in ("", None) else None


@dataclass(frozen=True)
class Summary:
    success_mean: float  # [%]
    success_std: float
    time_mean: float | None  # [s]
    time_std: float | None
    seeds: int
    episodes: int
    crashed: int
    aborts: int = 0
    false_aborts: int = 0  # aborts on a violation the world did not bear out
    latencies_s: tuple[float, ...] = ()  # [s] per true abort, from the world change to the abort


def for_strategies(grid: Grid, labels: Sequence[str]) -> Grid:
    """``grid`` with exactly the columns ``labels`` (names or specs, ``doremi:confirmations=2``), in
    that order: a spec is timed when its strategy is and titled "<its strategy's title> <options>";
    only a plain name gets the paper's numbers (a spec's options are not the paper's)."""
    timed = {*grid.timed_strategies}
    titles = dict(grid.strategy_titles)
    for label in labels:
        name = strategy_name(label)
        if label != name:
            titles.setdefault(label, f"{grid.strategy_titles.get(name, name)} {label.partition(':')[2]}")
            if name in grid.timed_strategies:
                timed.add(label)
    return replace(
        grid,
        strategies=tuple(labels),
        timed_strategies=tuple(label for label in labels if label in timed),
        strategy_titles=titles,
    )


def _with_ran(grid: Grid, stats: Mapping[tuple[str, str, str], Any]) -> Grid:
    """``grid`` with the strategies that ran outside its own (specs, other names) after its own."""
    extra = sorted({key[2] for key in stats} - set(grid.strategies))
    return for_strategies(grid, [*grid.strategies, *extra]) if extra else grid


def _truthy(value: Any) -> bool:
    return str(value).strip().lower() in ("true", "1", "yes")


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str, str], Summary]:
    """Per (task, disturbance, strategy): success and time over seeds."""
    by_seed: dict[tuple[str, str, str], dict[str, list[Mapping[str, Any]]]] = defaultdict(
        lambda: defaultdict(list)
    )
    for row in rows:
        by_seed[(row["task"], row["disturbance"], row["strategy"])][str(row["seed"])].append(row)
    result = {}
    for key, seeds in by_seed.items():
        rates, times = [], []
        episodes = crashed = aborts = false_aborts = 0
        latencies: list[float] = []
        for seed_rows in seeds.values():
            aborts += sum(_count(r.get("aborts")) for r in seed_rows)
            false_aborts += sum(_count(r.get("false_aborts")) for r in seed_rows)
            latencies += [float(x) for r in seed_rows for x in _json_list(r.get("reaction_latencies_s"))]
            wins = [r for r in seed_rows if _truthy(r["success"])]
            rates.append(100.0 * len(wins) / len(seed_rows))
            if wins:
                times.append(float(np.mean([float(r["exec_time_s"]) for r in wins])))
            episodes += len(seed_rows)
            crashed += sum(1 for r in seed_rows if r.get("error"))
        result[key] = Summary(
            float(np.mean(rates)),
            float(np.std(rates)),
            float(np.mean(times)) if times else None,
            float(np.std(times)) if times else None,
            len(seeds),
            episodes,
            crashed,
            aborts,
            false_aborts,
            tuple(latencies),
        )
    return result


def _count(value: Any) -> int:
    try:
        return int(float(value))
    except (TypeError, ValueError):  # a crashed row, or one written before the column existed
        return 0


def _json_list(value: Any) -> list[Any]:
    if isinstance(value, list):
        return value
    try:
        parsed = json.loads(value) if value else []
    except (TypeError, ValueError):
        return []
    return parsed if isinstance(parsed, list) else []


def abort_table(grid: Grid, rows: Sequence[Mapping[str, Any]]) -> str:
    """Per setting and strategy that aborts: aborts (false ones: the constraint held in the world)
    and the median reaction latency, from the world change that made the constraint false."""
    stats = summarise(rows)
    grid = _with_ran(grid, stats)
    strategies = [s for s in grid.strategies if any(k[2] == s and v.aborts for k, v in stats.items())]
    if not strategies:
        return ""
    head = ["task", "disturbance"]
    for strategy in strategies:
        title = grid.strategy_titles.get(strategy, strategy)
        head += [f"aborts (false) {title}", f"latency {title} [s]"]
    lines = [
        "Aborts per setting (false aborts: the violated constraint held in the world) and the median",
        "reaction latency over true aborts, from the change that made the constraint false.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for setting in grid.settings:
        cells = [setting.task, setting.disturbance]
        for strategy in strategies:
            summary = stats.get((setting.task, setting.disturbance, strategy))
            if summary is None:
                cells += ["–", "–"]
                continue
            cells.append(f"{summary.aborts} ({summary.false_aborts})")
            cells.append(f"{np.median(summary.latencies_s):.2f}" if summary.latencies_s else "–")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _cell(mean: float | None, std: float | None, digits: int) -> str:
    if mean is None or std is None or math.isnan(mean):
        return ""
    return f"{mean:.{digits}f}±{std:.{digits}f}"


def markdown_table(grid: Grid, rows: Sequence[Mapping[str, Any]]) -> str:
    """The table, each cell "ours (paper)"."""
    stats = summarise(rows)
    grid = _with_ran(grid, stats)
    strategies = [s for s in grid.strategies if any(k[2] == s for k in stats)]
    timed = [s for s in grid.timed_strategies if s in strategies]
    head = ["task", "disturbance"]
    head += [f"SR {grid.strategy_titles.get(s, s)}" for s in strategies]
    head += [f"time {grid.strategy_titles.get(s, s)} [s]" for s in timed]
    lines = [
        f"## {grid.title}",
        "",
        "Each cell: ours (paper). Success rate in %, mean ± std over seeds; execution time in s over",
        f"successful episodes, shown where the success rate is ≥ {TIME_SHOWN_FROM_SUCCESS:g}%.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for setting in grid.settings:
        cells = [setting.task, setting.disturbance]
        present = False
        for strategy in strategies:
            summary = stats.get((setting.task, setting.disturbance, strategy))
            present |= summary is not None
            ours = _cell(summary.success_mean, summary.success_std, 0) if summary else "–"
            paper = _cell(
                grid.paper_value(setting, strategy, "sr"), grid.paper_value(setting, strategy, "sd"), 0
            )
            cells.append(f"{ours} ({paper or '–'})")
        for strategy in timed:
            summary = stats.get((setting.task, setting.disturbance, strategy))
            shown = summary is not None and summary.success_mean >= TIME_SHOWN_FROM_SUCCESS
            ours = _cell(summary.time_mean, summary.time_std, 1) if shown and summary else ""
            paper = _cell(
                grid.paper_value(setting, strategy, "time"), grid.paper_value(setting, strategy, "time_sd"), 1
            )
            cells.append(f"{ours or '–'} ({paper or '–'})")
        if present:
            lines.append("| " + " | ".join(cells) + " |")
    counts = sorted({(s.seeds, s.episodes // max(s.seeds, 1), s.crashed) for s in stats.values()})
    lines += [
        "",
        f"Seeds × episodes per seed (crashed): {', '.join(f'{a} × {b} ({c})' for a, b, c in counts)}.",
    ]
    return "\n".join(lines) + "\n"


def strategy_colours(grid: Grid) -> dict[str, str]:
    """One fixed colour per strategy of the grid, the same in every plot."""
    return {strategy: f"C{index % 10}" for index, strategy in enumerate(grid.strategies)}


def write_plots(grid: Grid, rows: Sequence[Mapping[str, Any]], out_dir: str | Path) -> list[Path]:
    """success.png (success vs disturbance per strategy, ours solid and the paper's dashed) and
    time.png (execution time of the timed strategies); none for a grid without panels. Only the
    strategies and panels (tasks) that have rows are drawn, each strategy in its colour of
    ``strategy_colours`` in both plots, its legend entry giving n, the episodes per point."""
    if not grid.panels:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    stats = summarise(rows)
    grid = _with_ran(grid, stats)
    colours = strategy_colours(grid)
    ran = {key[2] for key in stats}
    panels = [
        p for p in grid.panels if any((s.task, s.disturbance) == k[:2] for s, _ in p.points for k in stats)
    ]
    out = Path(out_dir)
    written = []
    for name, strategies, metric in (
        ("success", [s for s in grid.strategies if s in ran], "sr"),
        ("time", [s for s in grid.timed_strategies if s in ran], "time"),
    ):
        if not strategies or not panels:
            continue
        figure, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), squeeze=False)
        for axis, panel in zip(axes[0], panels, strict=True):
            for strategy in strategies:
                xs, ys, errs, paper_xs, paper_ys, ns = [], [], [], [], [], []
                for setting, x in panel.points:
                    summary = stats.get((setting.task, setting.disturbance, strategy))
                    if summary is None:
                        continue  # a setting that did not run: no paper point either
                    value = summary.success_mean if metric == "sr" else summary.time_mean
                    spread = summary.success_std if metric == "sr" else summary.time_std
                    ns.append(summary.episodes)
                    if value is not None:
                        xs.append(x)
                        ys.append(value)
                        errs.append(spread or 0.0)
                    paper = grid.paper_value(setting, strategy, metric)
                    if paper is not None:
                        paper_xs.append(x)
                        paper_ys.append(paper)
                if not ns:
                    continue
                n = f"n={min(ns)}" if min(ns) == max(ns) else f"n={min(ns)}–{max(ns)}"
                label = f"{grid.strategy_titles.get(strategy, strategy)} ({n})"
                colour = colours[strategy]
                if xs:
                    axis.errorbar(xs, ys, yerr=errs, color=colour, marker="o", capsize=3, label=label)
                else:
                    axis.plot([], [], color=colour, marker="o", label=f"{label}: no value")
                if paper_xs:
                    axis.plot(paper_xs, paper_ys, color=colour, linestyle="--", alpha=0.5)
            axis.set_title(panel.title, fontsize=9)
            axis.set_xlabel(panel.x_label)
            axis.set_ylabel("success rate [%]" if metric == "sr" else "execution time [s]")
            if metric == "sr":
                axis.set_ylim(-5, 105)
            axis.grid(alpha=0.3)
            handles, _ = axis.get_legend_handles_labels()
            styles = [
                Line2D([], [], color="black", marker="o", label="ours"),
                Line2D([], [], color="black", linestyle="--", alpha=0.5, label="paper"),
            ]
            axis.legend(handles=[*handles, *styles], fontsize=7)
        figure.suptitle(f"{grid.title} — ours (solid), paper (dashed); n: episodes per point", fontsize=10)
        figure.tight_layout()
        path = out / f"{name}.png"
        figure.savefig(path, dpi=110)
        plt.close(figure)
        written.append(path)
    return written


def _flag_value(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ",".join(str(v) for v in value)
    return str(value).lower() if isinstance(value, bool) else str(value)


def reproduce_command(row: Mapping[str, Any], task_flags: Mapping[str, str] | None = None) -> str:
    """A ``doremi-bt run …`` command that runs ``row``'s episode again: its task, disturbance
    options, strategy, detector, planner and ``episode_seed`` (the seed of the job's RunSpec).
    ``task_flags`` maps the CLI's task flags (``drop_prob``) to task options (``drop_prob_per_s``);
    an option without a flag is passed as ``--task-option KEY=VALUE``."""
    import shlex

    from doremi_bt import defaults

    config = json.loads(row.get("config") or "{}")
    words = ["doremi-bt", "run", str(row["task"]), "--strategy", strategy_name(str(row["strategy"]))]
    words += ["--seed", str(row["episode_seed"])]
    words += [
        "--detector",
        str(row.get("detector") or "oracle"),
        "--planner",
        str(row.get("planner") or "rule"),
    ]
    if row.get("planner_model"):
        words += ["--model", str(row["planner_model"])]
    flag_of = {option: flag for flag, option in (task_flags or {}).items()}
    for option, value in sorted(config.get("task_options", {}).items()):
        if option in flag_of:
            words += ["--" + flag_of[option].replace("_", "-"), _flag_value(value)]
        else:
            words += ["--task-option", f"{option}={_flag_value(value)}"]
    for option, value in sorted(config.get("strategy_options", {}).items()):
        words += ["--strategy-option", f"{option}={_flag_value(value)}"]
    if config.get("detector_period_s", defaults.DETECTOR_PERIOD_S) != defaults.DETECTOR_PERIOD_S:
        words += ["--period", str(config["detector_period_s"])]
    if config.get("max_replans", defaults.MAX_REPLANS) != defaults.MAX_REPLANS:
        words += ["--max-replans", str(config["max_replans"])]
    if config.get("time_limit_s") is not None:
        words += ["--time-limit", str(config["time_limit_s"])]
    return " ".join(shlex.quote(word) for word in words)


def failure_commands(
    rows: Sequence[Mapping[str, Any]], task_flags: Mapping[str, str] | None = None
) -> list[str]:
    """One line per failed row: its cell (task, disturbance, strategy, seed, episode), why it
    failed, and the command that reproduces it."""
    lines = []
    for row in rows:
        if _truthy(row.get("success")):
            continue
        why = row.get("error") or row.get("failure_reason") or "failed"
        cell = f"{row['task']} {row['disturbance']} {row['strategy']}"
        cell += f" seed {row['seed']} episode {row['episode']}"
        lines.append(f"{cell} ({why}): {reproduce_command(row, task_flags)}")
    return lines
