"""Situations nobody tuned for: 4-block stacks in unusual orders toppled at chosen times, scripted
drops, heavy drops in pick-and-place, early and late box drops, dense obstacles. There are no
paper numbers; ``benchmarks/bench_recovery.py`` adds the recovery figures to the table."""

from __future__ import annotations

from doremi_bt.bench import Setting
from doremi_bt.bench_report import Grid

ORDERS = ("green,brown,red,blue", "blue,red,green,brown", "red,blue,brown,green")
TOPPLE_TIMES_S = (3.0, 5.0, 7.0, 9.0)
DROP_TIMES_S = (1.5, 4.0, 6.5)

TOPPLED_STACKS = [
    Setting("stack", f"{order.replace(',', '-')};topple={t:g}", {"order": order, "knock_at_s": t})
    for order in ORDERS
    for t in TOPPLE_TIMES_S
]
DROPPED_STACKS = [Setting("stack", f"drop={t:g}", {"drop_at_s": t}) for t in DROP_TIMES_S]
HEAVY_DROPS = [Setting("pick-place", "p=0.5", {"drop_prob_per_s": 0.5})]
BOX_DROPS = [
    Setting("move-box", f"drop={t:g}", {"drop_at_s": t, "drop_prob_per_s": 0.0}) for t in (8.0, 20.0)
]
DENSE_OBSTACLES = [Setting("obstacle-avoidance", f"d={d:.1f}", {"density": d}) for d in (0.8, 1.0)]

STRATEGIES = ("doremi", "inner-monologue", "retry")
RECOVERY = Grid(
    name="recovery",
    title="Recovery in situations nobody tuned for (oracle detector)",
    settings=[*TOPPLED_STACKS, *DROPPED_STACKS, *HEAVY_DROPS, *BOX_DROPS, *DENSE_OBSTACLES],
    strategies=STRATEGIES,
    timed_strategies=STRATEGIES,
    paper={},
    paper_task={},
    paper_column={},
    strategy_titles={"doremi": "DoReMi", "inner-monologue": "IM", "retry": "CLIPort"},
    seeds=10,
    episodes=1,
)
