"""The ``doremi-bt`` command line: run an episode, render a plan, replay a log, list what exists.

Bad input ends with one line on stderr, ``doremi-bt: error: <what was wrong; what is accepted>``,
and exit status 2, never a traceback; what was already recorded is kept. Under ``run --json``
stdout holds only the JSON record (the timeline goes to stderr).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from doremi_bt.animation import check_record_target, write_animation
from doremi_bt.bench import iter_settings, make_jobs, read_rows, row_key, run_sweep
from doremi_bt.bench_report import abort_table, failure_commands, for_strategies, markdown_table, write_plots
from doremi_bt.btcpp import to_btcpp_xml
from doremi_bt.cli_input import (
    OneLineParser,
    check_planner,
    fail,
    folder,
    non_negative_seconds,
    one_line,
    package_version,
    positive_seconds,
    stdout_to_stderr,
    utf8_file,
)
from doremi_bt.defaults import DETECTOR_PERIOD_S, MAX_REPLANS
from doremi_bt.dumps import GRAPHVIZ_HINT, graphviz_available, write_tree_dumps
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.events import read_events
from doremi_bt.frames import DEFAULT_FRAMES
from doremi_bt.plan import parse_plan
from doremi_bt.registry import BENCHMARKS, DETECTORS, PLANNERS, STRATEGIES, TASKS
from doremi_bt.replay import replay_lines
from doremi_bt.runner import RunSpec, make_task, run
from doremi_bt.strategy_spec import parse_value, split_strategy_specs
from doremi_bt.timeline import format_timeline
from doremi_bt.timeline_plot import write_timeline
from doremi_bt.viewer import write_viewer
from doremi_bt.vlm import cli as vlm_cli

MAX_FAILURES_SHOWN = 10  # failed rows printed by 'bench' (failures.txt has all)
EXIT_FAILED_EPISODE = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL_ERROR = 3  # a bug: one line, and the traceback with DOREMI_BT_TRACEBACK=1
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141  # the reader went away (``doremi-bt replay ... | head``), as SIGPIPE gives
# ``--detector-timeout S`` runs the detector as "timed:S:<detector>" (doremi_bt.detector.TimedDetector),
# ``--detector-latency S`` as "lagged:S:<detector>" (doremi_bt.detector.LaggedDetector).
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


def _options(pairs: Sequence[str]) -> dict[str, Any]:
    options = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise DoremiError(f"option {pair!r} must look like KEY=VALUE, e.g. max_attempts=5")
        options[key.strip()] = parse_value(value.strip())
    return options


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="doremi-bt", description=__doc__)
    parser.add_argument("--version", action="version", version=f"doremi-bt {package_version()}")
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
        "--detector-timeout",
        type=float,
        metavar="S",
        help="wall-clock budget per detector call [s]; overrunning it ends the episode (DetectorError)",
    )
    run_cmd.add_argument(
        "--detector-latency",
        type=float,
        metavar="S",
        help="sim time [s] between the frame the detector is asked about and its answer (default 0)",
    )
    run_cmd.add_argument(
        "--dump-dir", default="out", help="where tree dumps, events.jsonl and record.json go"
    )
    run_cmd.add_argument("--no-images", action="store_true", help="skip SVG/PNG dumps")
    run_cmd.add_argument(
        "--frames",
        type=int,
        nargs="?",
        const=DEFAULT_FRAMES,
        default=None,
        metavar="N",
        help=f"keep the detector's camera image at up to N queries (default {DEFAULT_FRAMES}) for 'view'",
    )
    run_cmd.add_argument(
        "--record",
        metavar="FILE.gif|FILE.mp4",
        help="after the run, write the camera frames (implies --frames) as an animation",
    )
    run_cmd.add_argument(
        "--json",
        action="store_true",
        help="print only the episode record, as one JSON object, on stdout (the timeline goes to stderr)",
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
    render.add_argument(
        "--format",
        choices=("dumps", "btcpp"),
        default="dumps",
        help="dumps: text, dot and images; btcpp: BehaviorTree.CPP v4 XML (opens in Groot2)",
    )

    replay = commands.add_parser("replay", help="print the events and the tree's changes from a log")
    replay.add_argument("log", help="an events.jsonl written by 'doremi-bt run'")
    replay.add_argument("--tick", type=int, action="append", help="only these ticks (repeatable)")
    replay.add_argument(
        "--changes", action="store_true", help="only what changed, with the events (the default)"
    )
    replay.add_argument("--full", action="store_true", help="the whole tree at every tick")

    view = commands.add_parser("view", help="write RUN_DIR/view.html: an episode viewer (one file)")
    view.add_argument("run_dir", help="a --dump-dir of 'doremi-bt run' (frames need 'run --frames')")

    bench = commands.add_parser("bench", help="run a benchmark grid: episodes.csv, table.md and plots")
    bench.add_argument("grid", help="a registered benchmark, e.g. arm (see: doremi-bt list)")
    bench.add_argument("--out", help="output folder (default out/bench-GRID); re-running resumes")
    bench.add_argument("--tasks", help="comma-separated subset of the grid's tasks")
    bench.add_argument(
        "--strategies",
        help="comma-separated strategies, each NAME or NAME:KEY=VALUE[,KEY=VALUE] (its own column), "
        "e.g. doremi,doremi:confirmations=2 (default: the grid's)",
    )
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
            task_options[option] = parse_value(task_options[option])
    task_options.update(_options(args.task_option))
    positive_seconds("--time-limit", args.time_limit)
    positive_seconds("--detector-timeout", args.detector_timeout)
    non_negative_seconds("--detector-latency", args.detector_latency)
    check_planner(args.planner, args.model)
    record_to = check_record_target(args.record) if args.record else None
    if args.frames is not None and args.frames < 1:
        raise ConfigError(f"--frames {args.frames}: accepted: an integer >= 1 (leave it out to record none)")
    frames = args.frames if args.frames is not None else (DEFAULT_FRAMES if record_to else 0)
    out = folder(args.dump_dir, "--dump-dir")
    detector = args.detector
    if args.detector_latency:
        detector = f"lagged:{args.detector_latency!r}:{detector}"
    if args.detector_timeout is not None:
        detector = f"timed:{args.detector_timeout!r}:{detector}"
    spec = RunSpec(
        task=args.task,
        strategy=args.strategy,
        seed=args.seed,
        planner=args.planner,
        planner_model=args.model,
        detector=detector,
        task_options=task_options,
        strategy_options=_options(args.strategy_option),
        detector_period_s=args.period,
        max_replans=args.max_replans,
        time_limit_s=args.time_limit,
        dump_dir=args.dump_dir,
        images=not args.no_images,
        gui=args.gui,
        frames=frames,
    )
    if not args.json:
        record = run(spec)
        _report(record, out, args, sys.stdout)
        _after_run(out, record_to, sys.stdout)
        return 0 if record.success else EXIT_FAILED_EPISODE
    with stdout_to_stderr():
        record = run(spec)
        _report(record, out, args, sys.stderr)
        _after_run(out, record_to, sys.stderr)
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


def _after_run(out: Path, record_to: Path | None, stream: TextIO) -> None:
    """timeline.png, and the ``--record`` animation, from what the run wrote in ``out``."""
    print(f"timeline: {write_timeline(out)}", file=stream)
    if record_to is not None:
        print(f"recording: {record_to} ({write_animation(out, record_to)} frames)", file=stream)


def _report(record: Any, out: Path, args: argparse.Namespace, stream: TextIO) -> None:
    """The timeline and the result, for a person."""

    def say(text: str) -> None:
        print(text, file=stream)

    say(f"{record.task} · strategy {record.strategy} · seed {record.seed}")
    for line in format_timeline(read_events(out / "events.jsonl")):
        say(line)
    result = "SUCCESS" if record.success else f"FAILURE ({record.failure_reason})"
    settled = f" (the goal then held {record.settled_s:.2f} s, the robot idle)" if record.settled_s else ""
    say(
        f"result: {result}: the plan ended at {record.exec_time_s:.2f} s of sim time{settled}; "
        f"{record.replans} replan(s), {record.detector_queries} detector queries, "
        f"{len(record.violations)} violation(s), {record.false_aborts} false abort(s)"
    )
    if record.reaction_latencies_s:
        say(
            "reaction latency (the violated constraint became false -> skill aborted): "
            + ", ".join(f"{x:.2f} s" for x in record.reaction_latencies_s)
        )
    if record.unconstrained_steps:
        say(
            f"unmonitored: {len(record.unconstrained_steps)} step(s) planned without constraints, "
            f"which no detector watched: {'; '.join(record.unconstrained_steps)}"
        )
    say(
        f"dumps and event log: {out}/"
        + ("" if graphviz_available() or args.no_images else f"  ({GRAPHVIZ_HINT})")
    )


def _render(args: argparse.Namespace) -> int:
    path = Path(args.planfile)
    if not path.is_file():
        raise DoremiError(f"plan file {args.planfile!r} not found")
    text = utf8_file(path, "plan file")
    task = make_task(args.task, {})
    lines = parse_plan(text, task.skills.actions())
    folder(args.out, "--out")
    steps = [line.step for line in lines if line.step is not None]
    strategy = STRATEGIES.get(args.strategy)(task.skills)
    root = strategy.root(strategy.plan_tree(steps, start_index=lines[0].index or 1))
    if args.format == "btcpp":
        xml_path = Path(args.out) / f"{path.stem}.xml"
        xml_path.parent.mkdir(parents=True, exist_ok=True)
        tree_id = re.sub(r"\W+", "_", strategy.name) or "Plan"  # BT.CPP IDs: no spaces or brackets
        xml_path.write_text(to_btcpp_xml(root, tree_id=tree_id), encoding="utf-8")
        print(f"wrote {xml_path}")
        return 0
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
    utf8_file(path, "event log")
    events = read_events(path)
    wanted = set(args.tick) if args.tick else None
    lines = replay_lines(events, ticks=wanted, changes_only=args.changes, full=args.full)
    if wanted is not None:
        logged = {e.get("tick") for e in events if isinstance(e, dict) and e.get("kind") == "tick"}
        missing = sorted(wanted - logged)
        if missing:
            ticks = [t for t in logged if isinstance(t, int)]
            held = f"ticks {min(ticks)} to {max(ticks)}" if ticks else "no ticks"
            absent = ", ".join(map(str, missing))
            raise DoremiError(f"no tick {absent} in {args.log}; accepted: one of its {held}")
    for line in lines:
        print(line)
    return 0


def _csv_list(text: str | None, flag: str) -> list[str] | None:
    if text is None:
        return None
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        fail(f"{flag} {text!r} names nothing; accepted: comma-separated names, e.g. {flag} stack,pick-place")
    return names


def _bench(args: argparse.Namespace) -> int:
    grid = BENCHMARKS.get(args.grid)
    strategies = list(grid.strategies)
    if args.strategies is not None:  # specs, each its own column in the given order
        strategies = split_strategy_specs(args.strategies)
        grid = for_strategies(grid, strategies)
    check_planner(args.planner, args.model)
    tasks, disturbances = _csv_list(args.tasks, "--tasks"), _csv_list(args.disturbances, "--disturbances")
    settings = list(iter_settings(grid.settings, tasks, disturbances))
    seeds = args.seeds if args.seeds is not None else grid.seeds
    episodes = args.episodes if args.episodes is not None else grid.episodes
    # make_jobs checks every strategy and its options before any episode runs
    jobs = make_jobs(settings, strategies, seeds, episodes, args.detector, args.planner, args.model)
    out = folder(args.out if args.out is not None else f"out/bench-{args.grid}", "--out")
    if (out / "episodes.csv").exists():
        utf8_file(out / "episodes.csv", "recorded sweep")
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
    rows = [r for r in read_rows(path) if row_key(r) in keys]
    aborts = abort_table(grid, rows)
    table = markdown_table(grid, rows) + ("\n" + aborts if aborts else "")
    (out / "table.md").write_text(table, encoding="utf-8")
    plots = write_plots(grid, rows, out)
    print(table)
    print(
        f"{len(jobs)} episodes ({len(rows)} recorded) in {wall_s:.1f} s wall time "
        f"= {len(jobs) / wall_s:.2f} episodes/s"
    )
    failures = failure_commands(rows, TASK_FLAGS)
    (out / "failures.txt").write_text("".join(line + "\n" for line in failures), encoding="utf-8")
    if failures:
        print(f"{len(failures)} failed episode(s); to run one again ({out / 'failures.txt'} lists all):")
        for line in failures[:MAX_FAILURES_SHOWN]:
            print(f"  {line}")
    print(f"wrote {path}, {out / 'table.md'}, {out / 'failures.txt'}, " + ", ".join(str(p) for p in plots))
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


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "run":
        return _run(args)
    if args.command == "render":
        return _render(args)
    if args.command == "replay":
        return _replay(args)
    if args.command == "bench":
        return _bench(args)
    if args.command == "view":
        print(f"viewer: {write_viewer(args.run_dir)} (open it in a browser; #tick=N opens tick N)")
        print(f"timeline: {write_timeline(args.run_dir)}")
        return 0
    if args.command == "detector":
        return vlm_cli.run(args)
    return _list()


def _say_error(text: str) -> None:
    with contextlib.suppress(OSError, ValueError):
        print(f"doremi-bt: error: {one_line(text)}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return _dispatch(args)
    except DoremiError as error:
        _say_error(str(error))
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # The reader stopped reading: end quietly, and keep Python's exit flush off the pipe.
        with contextlib.suppress(OSError, ValueError, AttributeError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except UnicodeDecodeError as error:
        _say_error(f"input is not UTF-8 text (byte {error.start}: {error.reason}); accepted: UTF-8 text")
        return EXIT_BAD_INPUT
    except OSError as error:
        where = f" {error.filename!r}" if error.filename else ""
        _say_error(f"cannot use{where}: {error.strerror or error}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        _say_error("interrupted; what was recorded so far is kept")
        return EXIT_INTERRUPTED
    except Exception as error:  # a bug: still one line, the traceback on request
        if os.environ.get("DOREMI_BT_TRACEBACK"):
            traceback.print_exc()
        _say_error(
            f"internal error {type(error).__name__}: {error} (a bug: please report it; "
            f"DOREMI_BT_TRACEBACK=1 shows where)"
        )
        return EXIT_INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())
