"""Benchmark grids: the paper's tables as sweeps over our tasks, with the paper's numbers."""

from __future__ import annotations

import csv
from pathlib import Path

from doremi_bt.bench import Setting
from doremi_bt.bench_report import Grid, Panel

DATA = Path(__file__).parent / "data"


def _paper_rows(name: str) -> dict[tuple[str, str], dict[str, str]]:
    with (DATA / name).open(newline="", encoding="utf-8") as handle:
        return {(row["task"], row["disturbance"]): row for row in csv.DictReader(handle)}


# The arm moves at the paper's pace (undisturbed pick-place 2.7 s, stack 7.2 s), so that the 20 s
# limit binds as it did there; "fast" (the tasks' default) is the motions' own speed limits.
TIMING = "paper"


def _stack(noise_cm: float, drop: float) -> Setting:
    return Setting(
        "stack",
        f"n={noise_cm:.1f};p={drop:.1f}",
        {"place_noise_cm": noise_cm, "drop_prob_per_s": drop, "timing": TIMING},
    )


PICK_PLACE = [
    Setting("pick-place", f"p={p:.1f}", {"drop_prob_per_s": p, "place_noise_cm": 0.0, "timing": TIMING})
    for p in (0.0, 0.2, 0.3)
]
STACK_NO_DROP = [_stack(n, 0.0) for n in (0.0, 1.0, 2.0, 3.0)]
STACK_DROP = [_stack(n, 0.1) for n in (0.0, 1.0, 2.0, 3.0)]

# Table 1 of the paper (arm); "retry" is its CLIPort column.
ARM = Grid(
    name="arm",
    title="Table 1: robot arm manipulation",
    settings=[*PICK_PLACE, *STACK_NO_DROP, *STACK_DROP],
    strategies=("saycan", "retry", "inner-monologue", "doremi", "im-oracle"),
    timed_strategies=("inner-monologue", "doremi", "im-oracle"),
    paper=_paper_rows("table1_arm.csv"),
    paper_task={"pick-place": "pick_place", "stack": "stack_in_order"},
    paper_column={
        "saycan": "saycan",
        "retry": "cliport",
        "inner-monologue": "im",
        "doremi": "doremi",
        "im-oracle": "im_oracle",
    },
    strategy_titles={
        "saycan": "SayCan",
        "retry": "CLIPort",
        "inner-monologue": "IM",
        "doremi": "DoReMi",
        "im-oracle": "IM-Oracle",
    },
    panels=[
        Panel(
            "Pick and place, random drop p",
            "drop probability p [1/s]",
            [(s, s.options["drop_prob_per_s"]) for s in PICK_PLACE],
        ),
        Panel(
            "Stack in order, noise n, p = 0",
            "place noise n [cm]",
            [(s, s.options["place_noise_cm"]) for s in STACK_NO_DROP],
        ),
        Panel(
            "Stack in order, noise n, p = 0.1",
            "place noise n [cm]",
            [(s, s.options["place_noise_cm"]) for s in STACK_DROP],
        ),
    ],
    seeds=4,
    episodes=12,
)
