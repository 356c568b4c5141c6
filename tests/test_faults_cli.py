"""Bad command lines: each ends with exit status 2 and one line on stderr that says what was wrong
and what is accepted, never a traceback, and keeps what was recorded. Also: ``--json`` stdout
holds only JSON, ``--version``, ``python -m doremi_bt``, replay into a closed pipe, a detector
that hangs, and steps without constraints said so."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from doremi_bt.cli import main
from doremi_bt.registry import DETECTORS

SCRIPT = Path(sys.executable).parent / "doremi-bt"
NOT_UTF8 = b"(1) Pick the red block,\xff\xfe\n"

# (argv, text the one error line must hold); "{tmp}" is a fresh folder, "{file}" a plain file,
# "{bad}" a file that is not UTF-8. Run with --dump-dir {tmp}/o unless the case names one.
BAD_COMMAND_LINES = [
    (["run", "stack", "--task-option", "knock_at_s=abc"], "knock_at_s='abc': accepted"),
    (["run", "stack", "--task-option", "drop_at_s=abc"], "drop_at_s='abc': accepted"),
    (["run", "stack", "--task-option", "drop_prob_per_s=abc"], "drop_prob_per_s='abc' is not a number"),
    (["run", "stack", "--task-option", "place_noise_cm=abc"], "place_noise_cm='abc' is not a number"),
    (["run", "pick-place", "--task-option", "drop_prob_per_s=abc"], "accepted: a probability"),
    (["run", "symbolic-stack", "--task-option", "slip_prob=abc"], "slip_prob must be in [0, 1]"),
    (["run", "symbolic-stack", "--task-option", "drop_prob_per_s=abc"], "drop_prob_per_s must be in [0, 1]"),
    (["run", "symbolic-pick-place", "--task-option", "drop_prob_per_s=x"], "must be in [0, 1]"),
    (["run", "stack", "--task-option", "order=5"], "order=5: accepted: 2 to 4 colours"),
    (["run", "stack", "--task-option", "blocks=true"], "a stack takes 2 to 4 blocks"),
    (["run", "stack", "--task-option", "knock_kind=5"], "knock_kind=5 unknown; accepted"),
    (["run", "stack", "--task-option", "camera_size_px=abc"], "accepted: integers 16..512"),
    (["run", "stack", "--task-option", "ik=5"], "ik=5 unknown; accepted"),
    (["run", "move-box", "--task-option", "drop_at_s=abc"], "drop_at_s='abc': accepted"),
    (["run", "obstacle-avoidance", "--task-option", "course_length_m=abc"], "course_length_m must be in"),
    (["run", "obstacle-avoidance", "--task-option", "obstacle_slots=true"], "obstacle_slots must be"),
    (
        ["run", "symbolic-stack", "--strategy", "periodic", "--strategy-option", "period_s=abc"],
        "period_s='abc'",
    ),
    (["run", "symbolic-stack", "--strategy", "periodic", "--strategy-option", "period_s=inf"], "finite"),
    (["run", "symbolic-stack", "--strategy", "retry", "--strategy-option", "max_attempts=x"], "max_attempts"),
    (["run", "symbolic-stack", "--strategy-option", "confirmations=0"], "confirmations must be"),
    (["run", "symbolic-stack", "--planner", "script:{bad}"], "is not UTF-8 text"),
    (["run", "symbolic-stack", "--dump-dir", "{file}"], "is a file, not a folder"),
    (["run", "symbolic-stack", "--dump-dir", "{file}/sub"], "cannot be written"),
    (["run", "symbolic-stack", "--dump-dir", "/proc/doremi-nope"], "cannot be written"),
    (["run", "symbolic-stack", "--dump-dir", ""], "--dump-dir is empty; accepted"),
    (["run", "symbolic-stack", "--period", "inf"], "detector_period_s must be > 0 s, got inf"),
    (["run", "symbolic-stack", "--period", "nan"], "detector_period_s must be > 0"),
    (["run", "symbolic-stack", "--period", "-1"], "detector_period_s must be > 0"),
    (["run", "symbolic-stack", "--time-limit", "inf"], "--time-limit inf: accepted"),
    (["run", "symbolic-stack", "--detector-timeout", "0"], "--detector-timeout 0.0: accepted"),
    (["run", "symbolic-stack", "--detector", "timed:x:oracle"], "must look like 'timed:SECONDS:DETECTOR'"),
    (["run", "symbolic-stack", "--model", "llama3"], "--model 'llama3' is not used by --planner rule"),
    (["run", "symbolic-stack", "--planner", "rule:fast"], "--planner rule takes no argument"),
    (["run", "symbolic-stack", "--seed", "x"], "invalid int value: 'x'"),
    (["run", "symbolic-stack", "--bogus"], "unrecognized arguments: --bogus"),
    (["run", "symbolic-stack", "--task-option", "x"], "KEY=VALUE"),
    (["render", "{bad}", "--out", "{tmp}/r"], "plan file"),
    (["render", "/no/plan.txt"], "not found"),
    (["replay", "{bad}"], "event log"),
    (["replay", "{file}"], "no tree snapshot"),
    (["replay", "{notlog}"], "record 1 lacks a usable"),
    (["bench", "arm", "--tasks", ",", "--out", "{tmp}/b"], "--tasks ',' names nothing"),
    (["bench", "arm", "--strategies", " , ", "--out", "{tmp}/b"], "--strategies ' , ' names nothing"),
    (["bench", "arm", "--model", "m", "--out", "{tmp}/b"], "is not used by --planner rule"),
    (["bench", "arm", "--out", "{file}"], "is a file, not a folder"),
    (["bench", "arm", "--out", "{badcsv}"], "recorded sweep"),
    (["nonsense"], "invalid choice: 'nonsense'"),
]


@pytest.fixture
def paths(tmp_path):
    (tmp_path / "file").write_text("not a folder\n")
    (tmp_path / "bad").write_bytes(NOT_UTF8)
    (tmp_path / "notlog").write_text('[1, 2]\n{"kind": "tick"}\n')
    (tmp_path / "badcsv").mkdir()
    (tmp_path / "badcsv" / "episodes.csv").write_bytes(b"task,strategy\n\xff\xfe,x\n")
    return {
        "tmp": str(tmp_path),
        "file": str(tmp_path / "file"),
        "bad": str(tmp_path / "bad"),
        "notlog": str(tmp_path / "notlog"),
        "badcsv": str(tmp_path / "badcsv"),
    }


def _argv(argv, paths):
    filled = [part.format(**paths) for part in argv]
    if filled[0] == "run" and "--dump-dir" not in filled:
        filled += ["--dump-dir", f"{paths['tmp']}/o"]
    return filled + (["--no-images"] if filled[0] == "run" else [])


@pytest.mark.parametrize(
    ("argv", "message"), BAD_COMMAND_LINES, ids=[" ".join(a)[:50] for a, _ in BAD_COMMAND_LINES]
)
def test_a_bad_command_line_is_one_error_line_and_exit_2(argv, message, paths, capsys, monkeypatch):
    monkeypatch.chdir(paths["tmp"])  # nothing may be written into the current folder
    before = sorted(p.name for p in Path(paths["tmp"]).iterdir())
    try:
        code = main(_argv(argv, paths))
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("doremi-bt") and "error: " in lines[0]
    assert message in lines[0]
    assert "Traceback" not in captured.err + captured.out
    if argv[0] != "run" or "--dump-dir" in argv:
        assert sorted(p.name for p in Path(paths["tmp"]).iterdir()) == before
    assert (Path(paths["badcsv"]) / "episodes.csv").read_bytes() == b"task,strategy\n\xff\xfe,x\n"


def test_the_table_has_no_traceback_as_installed_commands(paths):
    """The same table through the console script: what a user's shell sees."""
    tracebacks = 0
    for argv, _ in BAD_COMMAND_LINES[:6] + BAD_COMMAND_LINES[20:26]:
        done = subprocess.run([str(SCRIPT), *_argv(argv, paths)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, (argv, done.stderr)
        tracebacks += "Traceback" in done.stderr
        assert done.stderr.strip().splitlines()[-1].startswith("doremi-bt")
    assert tracebacks == 0


def test_json_stdout_is_only_json_even_with_pybullet(tmp_path):
    for task in ("symbolic-stack", "pick-place"):
        argv = ["run", task, "--json", "--no-images", "--dump-dir", str(tmp_path / task), "--time-limit", "1"]
        done = subprocess.run([str(SCRIPT), *argv], capture_output=True, text=True, timeout=300)
        record = json.loads(done.stdout)  # pybullet's build banner must not be on stdout
        assert record["task"] == task and done.returncode in (0, 1)
        assert "result: " in done.stderr


def test_version_and_python_dash_m():
    by_script = subprocess.run([str(SCRIPT), "--version"], capture_output=True, text=True, check=True)
    assert by_script.stdout.startswith("doremi-bt 0.")
    by_module = subprocess.run(
        [sys.executable, "-m", "doremi_bt", "--version"], capture_output=True, text=True, check=True
    )
    assert by_module.stdout == by_script.stdout
    listed = subprocess.run([sys.executable, "-m", "doremi_bt", "list"], capture_output=True, text=True)
    assert listed.returncode == 0 and "tasks: " in listed.stdout


@pytest.fixture(scope="module")
def event_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["run", "symbolic-stack", "--dump-dir", str(out), "--no-images"]) in (0, 1)
    return out / "events.jsonl"


def test_replay_of_a_missing_tick_is_an_error(event_log, capsys):
    capsys.readouterr()
    assert main(["replay", str(event_log), "--tick", "99999"]) == 2
    err = capsys.readouterr().err
    assert "no tick 99999" in err and "accepted: one of its ticks 1 to" in err


def test_replay_into_a_closed_pipe_ends_quietly(event_log):
    reader = subprocess.Popen(
        # --full writes more than a pipe holds (64 KB), so the reader surely leaves before the end
        [str(SCRIPT), "replay", "--full", str(event_log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert reader.stdout is not None and reader.stderr is not None
    reader.stdout.readline()
    reader.stdout.close()  # what `| head -1` does
    err = reader.stderr.read().decode()
    assert reader.wait(timeout=60) == 141
    assert "Traceback" not in err and "BrokenPipeError" not in err


def test_a_hanging_detector_ends_the_episode_within_its_budget(tmp_path, capsys):
    release = threading.Event()

    class Hangs:
        def detect(self, observation, constraints):
            release.wait(30)
            return [True] * len(constraints)

    DETECTORS.register("test-hangs", lambda argument, task, world, rng: Hangs())
    try:
        argv = ["run", "symbolic-stack", "--detector", "test-hangs", "--detector-timeout", "0.3"]
        code = main([*argv, "--dump-dir", str(tmp_path), "--no-images"])
    finally:
        release.set()
    out = capsys.readouterr().out
    assert code == 1
    record = json.loads((tmp_path / "record.json").read_text())
    assert "did not answer within its 0.3 s budget" in record["failure_reason"]
    assert "budget" in out


def test_steps_without_constraints_are_marked_in_the_timeline_and_the_record(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text(
        "(1) Pick the red block,\n(2) Place the red block on the brown block, [Constraint: the red block is on the brown block],\n"
    )
    argv = [
        "run",
        "symbolic-stack",
        "--planner",
        f"script:{plan}",
        "--dump-dir",
        str(tmp_path / "o"),
        "--no-images",
    ]
    main([*argv, "--task-option", "drop_prob_per_s=0", "--task-option", "slip_prob=0"])
    out = capsys.readouterr().out
    assert "start  (1) Pick the red block  [no constraints: not monitored]" in out
    assert "(2) Place the red block on the brown block  [no constraints" not in out
    assert "unmonitored: 1 step(s) planned without constraints" in out
    record = json.loads((tmp_path / "o" / "record.json").read_text())
    assert record["unconstrained_steps"] == ["(1) Pick the red block"]
