"""The ``doremi-bt`` command line: run an episode, render a plan, replay a log, list what exists."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from doremi_bt.bench import KEY_FIELDS, iter_settings, make_jobs, read_rows, run_sweep
from doremi_bt.bench_report import abort_table, markdown_table, write_plots
from doremi_bt.defaults import DETECTOR_PERIOD_S, MAX_REPLANS
from doremi_bt.dumps import GRAPHVIZ_HINT, graphviz_available, write_tree_dumps
from doremi_bt.errors import DoremiError
from doremi_bt.events import read_events
from doremi_bt.plan import parse_plan
from doremi_bt.registry import BENCHMARKS, DETECTORS, PLANNERS, STRATEGIES, TASKS
from doremi_bt.replay import replay_lines
from doremi_bt.runner import RunSpec, make_task, run
from doremi_bt.timeline import format_timeline
from doremi_bt.vlm import cli as vlm_cli

EXIT_FAILED_EPISODE = 1
EXIT_BAD_INPUT = 2
# CLI flag -> task option; only flags the user gives are passed, and the task rejects what it lacks.
# The time flags pass one number as a float, several ("3.0,6.5") as text the task parses and checks.
TASK_FLAGS = {
    "blocks": "blocks",
    "order": "order",
    "drop_prob": "drop_prob_per_s",
    "place_noise_cm": "place_noise_cm",
    "slip_prob": "slip_prob",
    "ik": "ik",
    "camera_size_px": "camera_size_px",
    "knock_at": "knock_at_s",
    "knock_kind": "knock_kind",
    "drop_at": "drop_at_s",
}


def _value(text: str) -> Any:
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def _options(pairs: Sequence[str]) -> dict[str, Any]:
    options = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise DoremiError(f"option {pair!r} must look like KEY=VALUE, e.g. max_attempts=5")
        options[key.strip()] = _value(value.strip())
    return options


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="doremi-bt", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    run_cmd = commands.add_parser("run", help="run one episode and print its timeline")
    run_cmd.add_argument("task", help="a registered task (see: doremi-bt list)")
    run_cmd.add_argument("--strategy", default="doremi")
    run_cmd.add_argument("--seed", type=int, default=0)
    run_cmd.add_argument(
        "--planner", default="rule", help="rule | script:PLAN.txt | a registered planner[:ARG]"
    )
    run_cmd.add_argument(
        "--model", help="model name for planners that serve several, e.g. --planner openai:URL"
    )
    run_cmd.add_argument("--detector", default="oracle", help="oracle | a registered detector[:ARG]")
    run_cmd.add_argument(
        "--dump-dir", default="out", help="where tree dumps, events.jsonl and record.json go"
    )
    run_cmd.add_argument("--no-images", action="store_true", help="skip SVG/PNG dumps")
    run_cmd.add_argument(
        "--json", action="store_true", help="print the episode record as one JSON object last"
    )
    run_cmd.add_argument(
        "--period", type=float, default=DETECTOR_PERIOD_S, help="detector period Δt in sim seconds"
    )
    run_cmd.add_argument("--max-replans", type=int, default=MAX_REPLANS)
    run_cmd.add_argument("--time-limit", type=float, default=None, help="seconds of sim time (task default)")
    run_cmd.add_argument("--gui", action="store_true", help="open the simulator's window")
    run_cmd.add_argument("--blocks", type=int, help="number of blocks (stack tasks)")
    run_cmd.add_argument("--drop-prob", type=float, help="probability per second that a held block drops")
    run_cmd.add_argument("--place-noise-cm", type=float, help="uniform [0, n] cm noise on place positions")
    run_cmd.add_argument("--slip-prob", type=float, help="chance a symbolic place slips")
    run_cmd.add_argument("--order", help="stack order, e.g. 'blue,red,green' (stack)")
    run_cmd.add_argument("--ik", help="IK back-end: pinocchio | mink (arm tasks)")
    run_cmd.add_argument("--camera-size-px", type=int, help="detector camera image size (arm tasks)")
    run_cmd.add_argument(
        "--knock-at", metavar="S[,S...]", help="knock the tallest tower at these seconds, e.g. 3.0,6.5"
    )
    run_cmd.add_argument("--knock-kind", help="push | topple: every knock's kind (arm tasks)")
    run_cmd.add_argument(
        "--drop-at", metavar="S[,S...]", help="drop the held block at these seconds, e.g. 2.0,4.2"
    )
    run_cmd.add_argument("--strategy-option", action="append", default=[], metavar="KEY=VALUE")
    run_cmd.add_argument(
        "--task-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any task option, e.g. density=0.3",
    )

    render = commands.add_parser("render", help="compile a plan file and dump its tree")
    render.add_argument("planfile")
    render.add_argument("--out", default="out/render")
    render.add_argument("--strategy", default="doremi")
    render.add_argument("--task", default="symbolic-stack", help="the task whose skills the plan uses")
    render.add_argument("--no-images", action="store_true")

    replay = commands.add_parser("replay", help="print the tree as it stood at each logged tick")
    replay.add_argument("log", help="an events.jsonl written by 'doremi-bt run'")
    replay.add_argument("--tick", type=int, action="append", help="only these ticks (repeatable)")
    replay.add_argument("--changes", action="store_true", help="only ticks where a status changed")

    bench = commands.add_parser("bench", help="run a benchmark grid: episodes.csv, table.md and plots")
    bench.add_argument("grid", help="a registered benchmark, e.g. arm (see: doremi-bt list)")
    bench.add_argument("--out", help="output folder (default out/bench-GRID); re-running resumes")
    bench.add_argument("--tasks", help="comma-separated subset of the grid's tasks")
    bench.add_argument("--strategies", help="comma-separated strategies (default: the grid's)")
    bench.add_argument("--disturbances", help="comma-separated disturbance labels, e.g. 'p=0.2,n=1.0;p=0.0'")
    bench.add_argument("--seeds", type=int, help="seeds (default: the grid's, 4 for arm)")
    bench.add_argument("--episodes", type=int, help="episodes per seed (default: the grid's, 12 for arm)")
    bench.add_argument("--detector", default="oracle")
    bench.add_argument("--planner", default="rule")
    bench.add_argument("--model", help="model name for planners serving several (--planner openai:URL)")
    bench.add_argument("--workers", type=int, default=None, help="parallel episodes (default: CPU cores)")
    bench.add_argument("--backend", default="process", help="process | ray")
    bench.add_argument("--address", help="Ray cluster address (with --backend ray), e.g. ray://head:10001")
    bench.add_argument("--no-progress", action="store_true")

    commands.add_parser("list", help="list registered tasks, strategies, detectors, planners and benchmarks")
    vlm_cli.add_commands(commands)
    return parser


def _run(args: argparse.Namespace) -> int:
    task_options = {
        option: getattr(args, flag) for flag, option in TASK_FLAGS.items() if getattr(args, flag) is not None
    }
    for option in ("knock_at_s", "drop_at_s"):
        if isinstance(task_options.get(option), str):
            task_options[option] = _value(task_options[option])
    task_options.update(_options(args.task_option))
    spec = RunSpec(
        task=args.task,
        strategy=args.strategy,
        seed=args.seed,
        planner=args.planner,
        planner_model=args.model,
        detector=args.detector,
        task_options=task_options,
        strategy_options=_options(args.strategy_option),
        detector_period_s=args.period,
        max_replans=args.max_replans,
        time_limit_s=args.time_limit,
        dump_dir=args.dump_dir,
        images=not args.no_images,
        gui=args.gui,
    )
    record = run(spec)
    out = Path(args.dump_dir)
    print(f"{record.task} · strategy {record.strategy} · seed {record.seed}")
    for line in format_timeline(read_events(out / "events.jsonl")):
        print(line)
    result = "SUCCESS" if record.success else f"FAILURE ({record.failure_reason})"
    settled = f" (the goal then held {record.settled_s:.2f} s, the robot idle)" if record.settled_s else ""
    print(
        f"result: {result}: the plan ended at {record.exec_time_s:.2f} s of sim time{settled}; "
        f"{record.replans} replan(s), {record.detector_queries} detector queries, "
        f"{len(record.violations)} violation(s), {record.false_aborts} false abort(s)"
    )
    if record.reaction_latencies_s:
        print(
            "reaction latency (the violated constraint became false -> skill aborted): "
            + ", ".join(f"{x:.2f} s" for x in record.reaction_latencies_s)
        )
    print(
        f"dumps and event log: {out}/"
        + ("" if graphviz_available() or args.no_images else f"  ({GRAPHVIZ_HINT})")
    )
    if args.json:
        keys = (
            "task",
            "strategy",
            "seed",
            "success",
            "exec_time_s",
            "replans",
            "detector_queries",
            "violations",
            "failure_reason",
        )
        full = record.to_dict()
        print(json.dumps({**{k: full[k] for k in keys}, **{k: v for k, v in full.items() if k not in keys}}))
    return 0 if record.success else EXIT_FAILED_EPISODE


def _render(args: argparse.Namespace) -> int:
    path = Path(args.planfile)
    if not path.is_file():
        raise DoremiError(f"plan file {args.planfile!r} not found")
    task = make_task(args.task, {})
    lines = parse_plan(path.read_text(encoding="utf-8"), task.skills.actions())
    steps = [line.step for line in lines if line.step is not None]
    strategy = STRATEGIES.get(args.strategy)(task.skills)
    root = strategy.root(strategy.plan_tree(steps, start_index=lines[0].index or 1))
    written = write_tree_dumps(root, args.out, path.stem, images=not args.no_images)
    print((Path(args.out) / f"{path.stem}.txt").read_text(encoding="utf-8"), end="")
    print("wrote " + ", ".join(str(p) for p in written))
    if not graphviz_available() and not args.no_images:
        print(GRAPHVIZ_HINT)
    return 0


def _replay(args: argparse.Namespace) -> int:
    path = Path(args.log)
    if not path.is_file():
        raise DoremiError(
            f"event log {args.log!r} not found; 'doremi-bt run' writes one as DUMP_DIR/events.jsonl"
        )
    for line in replay_lines(
        read_events(path), ticks=set(args.tick) if args.tick else None, changes_only=args.changes
    ):
        print(line)
    return 0


def _csv_list(text: str | None) -> list[str] | None:
    return [part.strip() for part in text.split(",") if part.strip()] if text else None


def _bench(args: argparse.Namespace) -> int:
    grid = BENCHMARKS.get(args.grid)
    strategies = _csv_list(args.strategies) or list(grid.strategies)
    for name in strategies:
        STRATEGIES.get(name)  # an unknown strategy fails before any episode runs
    settings = list(iter_settings(grid.settings, _csv_list(args.tasks), _csv_list(args.disturbances)))
    seeds = args.seeds if args.seeds is not None else grid.seeds
    episodes = args.episodes if args.episodes is not None else grid.episodes
    jobs = make_jobs(settings, strategies, seeds, episodes, args.detector, args.planner, args.model)
    out = Path(args.out or f"out/bench-{args.grid}")
    start = time.perf_counter()
    path = run_sweep(
        jobs,
        out,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress,
    )
    wall_s = time.perf_counter() - start
    keys = {job.key for job in jobs}
    rows = [r for r in read_rows(path) if tuple(r[k] for k in KEY_FIELDS) in keys]
    aborts = abort_table(grid, rows)
    table = markdown_table(grid, rows) + ("\n" + aborts if aborts else "")
    (out / "table.md").write_text(table, encoding="utf-8")
    plots = write_plots(grid, rows, out)
    print(table)
    print(
        f"{len(jobs)} episodes ({len(rows)} recorded) in {wall_s:.1f} s wall time "
        f"= {len(jobs) / wall_s:.2f} episodes/s"
    )
    print(f"wrote {path}, {out / 'table.md'}, " + ", ".join(str(p) for p in plots))
    return 0


def _list() -> int:
    for title, registry in (
        ("tasks", TASKS),
        ("strategies", STRATEGIES),
        ("detectors", DETECTORS),
        ("planners", PLANNERS),
        ("benchmarks", BENCHMARKS),
    ):
        extra = {"detectors": ["oracle"], "planners": ["rule", "script:PLAN.txt"]}.get(title, [])
        print(f"{title}: {', '.join(extra + registry.names())}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "render":
            return _render(args)
        if args.command == "replay":
            return _replay(args)
        if args.command == "bench":
            return _bench(args)
        if args.command == "detector":
            return vlm_cli.run(args)
        return _list()
    except DoremiError as error:
        print(f"doremi-bt: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
