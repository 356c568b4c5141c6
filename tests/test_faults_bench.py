"""Sweep faults: rows are keyed by every option that changes an episode; crashed rows are run
again on resume; bad names fail before the first episode (exit 2, one line); workers die with
a SIGKILLed sweep and the sweep resumes with nothing lost or doubled; no more workers than
episodes; a Ray address that cannot be reached is a clear error within a bound."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from doremi_bt import bench
from doremi_bt.bench import KEY_FIELDS, Setting, make_jobs, read_rows, row_key, run_sweep
from doremi_bt.bench_safety import check_ray_address
from doremi_bt.cli import main
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.registry import PLANNERS

CALM = Setting("symbolic-stack", "calm", {"drop_prob_per_s": 0.0, "slip_prob": 0.0})
SLIPPY = Setting("symbolic-stack", "slippy", {"drop_prob_per_s": 0.0, "slip_prob": 0.5})


def _sweep(out: Path, **options: Any) -> list[dict[str, str]]:
    jobs = make_jobs([CALM, SLIPPY], ["periodic"], seeds=1, episodes=1, **options)
    return read_rows(run_sweep(jobs, out, workers=1, progress=False))


def _ran(rows: list[dict[str, str]], before: list[dict[str, str]]) -> int:
    """How many of ``rows`` were run after ``before`` was read."""
    return sum(1 for r in rows if r not in before)


def _register(monkeypatch: pytest.MonkeyPatch, name: str, factory: Any) -> None:
    PLANNERS.names()  # entry points discovered first: the copy restored afterwards holds them
    monkeypatch.setattr(PLANNERS, "_specs", {**PLANNERS._specs, name: factory})
    monkeypatch.setattr(PLANNERS, "_loaded", dict(PLANNERS._loaded))


# -- 3. the resume key ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "change",
    [
        {"detector": "oracle:tpr=0.5,fpr=0.5"},
        {"planner": "faulty-free"},
        {"planner_model": "another-model"},
        {"detector_period_s": 0.4},
        {"max_replans": 0},
        {"time_limit_s": 3.0},
        {"strategy_options": {"period_s": 1.0}},
    ],
    ids=lambda c: next(iter(c)),
)
def test_a_sweep_under_another_configuration_does_not_reuse_rows(change, tmp_path, monkeypatch):
    _register(monkeypatch, "faulty-free", lambda argument, *, task, model=None, rng=None: task.planner())
    first = _sweep(tmp_path)
    assert len(first) == 2
    again = _sweep(tmp_path)
    assert [r["wall_s"] for r in again] == [r["wall_s"] for r in first]  # same config: nothing re-run
    other = _sweep(tmp_path, **change)
    assert len(other) == 4 and _ran(other, first) == 2  # the new configuration ran its own episodes
    assert len({row_key(r) for r in other}) == 4
    key = dict(zip(KEY_FIELDS, row_key(other[-1]), strict=True))
    field = next(iter(change))
    if field in ("detector", "planner", "planner_model"):
        assert key[field] == change[field]
    else:
        assert f'"{field}":' in key["config"]
    assert len(_sweep(tmp_path, **change)) == 4  # and a third run of it reuses its rows


def test_the_command_line_reports_only_the_rows_of_its_configuration(tmp_path, capsys):
    argv = ["bench", "arm", "--tasks", "pick-place", "--disturbances", "p=0.0", "--strategies", "doremi",
            "--seeds", "1", "--episodes", "1", "--workers", "1", "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    capsys.readouterr()
    assert main([*argv, "--detector", "oracle:tpr=0.5,fpr=0.5"]) == 0
    captured = capsys.readouterr()
    assert "already recorded" not in captured.err  # nothing of the oracle run was taken
    assert "1 episodes (1 recorded)" in captured.out
    with (tmp_path / "episodes.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert sorted(r["detector"] for r in rows) == ["oracle", "oracle:tpr=0.5,fpr=0.5"]


# -- 4. crashed rows and names checked up front ----------------------------------------------
FLAKY = {"broken": True}


def _flaky(argument: str, *, task: Any, model: str | None = None, rng: Any = None) -> Any:
    if FLAKY["broken"]:
        raise RuntimeError("the model server is down")
    return task.planner()


def test_crashed_rows_are_run_again_on_resume(tmp_path, monkeypatch):
    _register(monkeypatch, "flaky", _flaky)
    monkeypatch.setitem(FLAKY, "broken", True)
    rows = _sweep(tmp_path, planner="flaky")
    assert len(rows) == 2 and all("the model server is down" in r["error"] for r in rows)
    FLAKY["broken"] = False
    rows = _sweep(tmp_path, planner="flaky")
    assert len(rows) == 2 and all(r["error"] == "" and r["failure_reason"] != "crashed" for r in rows)
    assert Counter(row_key(r) for r in rows).most_common(1)[0][1] == 1  # no key twice
    FLAKY["broken"] = True  # what finished is not run again
    assert [r["wall_s"] for r in _sweep(tmp_path, planner="flaky")] == [r["wall_s"] for r in rows]


def test_a_row_of_a_dead_worker_is_run_again(tmp_path):
    jobs = make_jobs([CALM], ["doremi"], seeds=1, episodes=2)
    path = run_sweep(jobs, tmp_path, workers=1, progress=False)
    rows = read_rows(path)
    with path.open("w", newline="") as handle:  # as a sweep whose worker died twice writes it
        writer = csv.DictWriter(handle, fieldnames=bench.ROW_FIELDS)
        writer.writeheader()
        writer.writerow(rows[0])
        writer.writerow(bench._error_row(jobs[1], "a worker process died while running this episode"))
    again = read_rows(run_sweep(jobs, tmp_path, workers=1, progress=False))
    assert len(again) == 2 and all(r["error"] == "" for r in again)
    assert again[0]["wall_s"] == rows[0]["wall_s"]


BAD = [
    (["--detector", "nonsense"], "unknown detector 'nonsense'; known: "),
    (["--detector", "oracle:tpr=abc"], "is not a number"),
    (["--detector", "oracle:xyz"], "must look like 'tpr=0.95,fpr=0.05'"),
    (["--planner", "nonsense"], "unknown planner 'nonsense'; known: "),
    (["--planner", "script:/no/such/plan.txt"], "plan script '/no/such/plan.txt' not found"),
    (["--strategies", "doremi,yolo"], "unknown strategy 'yolo'"),
    (["--tasks", "juggling"], "unknown benchmark task 'juggling'"),
    (["--backend", "ray", "--address", "nonsense:1"], "cannot reach the Ray cluster at 'nonsense:1'"),
    (["--backend", "ray", "--address", "head:port"], "must look like HOST:PORT"),
]


@pytest.mark.parametrize(("extra", "message"), BAD, ids=[" ".join(b[0]) for b in BAD])
def test_bad_names_fail_before_the_first_episode(extra, message, tmp_path, capsys):
    argv = ["bench", "arm", "--tasks", "pick-place", "--disturbances", "p=0.0", "--seeds", "1",
            "--episodes", "1", "--workers", "1", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main([*argv, *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out" / "episodes.csv").exists()  # nothing ran, nothing was written


def test_run_sweep_checks_jobs_made_by_hand(tmp_path):
    job = bench.Job(CALM, "doremi", 0, 0, detector="nonsense")
    with pytest.raises(DoremiError, match="unknown detector 'nonsense'"):
        run_sweep([job], tmp_path, workers=1, progress=False)
    with pytest.raises(ConfigError, match="detector period"):
        run_sweep([bench.Job(CALM, "doremi", 0, 0, detector_period_s=float("inf"))], tmp_path, progress=False)
    with pytest.raises(ConfigError, match="strategy 'doremi'"):
        run_sweep([bench.Job(CALM, "doremi", 0, 0, strategy_options={"nope": 1})], tmp_path, progress=False)
    with pytest.raises(ConfigError, match="the sweep is empty: 0 settings"):
        make_jobs([], ["doremi"], seeds=1, episodes=1)
    assert not (tmp_path / "episodes.csv").exists()


# -- 6. no more workers than episodes ---------------------------------------------------------
def test_workers_are_capped_at_the_number_of_episodes(tmp_path, monkeypatch):
    sizes: list[int] = []

    class Recording(bench.ProcessPoolExecutor):
        def __init__(self, max_workers: int, **options: Any) -> None:
            sizes.append(max_workers)
            super().__init__(max_workers, **options)

    monkeypatch.setattr(bench, "ProcessPoolExecutor", Recording)
    jobs = make_jobs([CALM, SLIPPY], ["doremi"], seeds=1, episodes=1)
    assert len(read_rows(run_sweep(jobs, tmp_path / "a", workers=40, progress=False))) == 2
    assert sizes == [2]
    one = make_jobs([CALM], ["doremi"], seeds=1, episodes=1)
    assert len(read_rows(run_sweep(one, tmp_path / "b", workers=40, progress=False))) == 1
    run_sweep(one, tmp_path / "b", workers=40, progress=False)  # nothing left to run
    assert sizes == [2]  # one episode runs in this process; none left starts no pool


# -- 11. Ray addresses --------------------------------------------------------------------------
def _closed_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.mark.parametrize("address", ["nonsense:1", "127.0.0.1:{port}", "ray://127.0.0.1:{port}"])
def test_an_unreachable_ray_address_is_a_clear_error_at_once(address, tmp_path):
    address = address.format(port=_closed_port())
    jobs = make_jobs([CALM], ["doremi"], seeds=1, episodes=1)
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r"cannot reach the Ray cluster at .* within 10 s"):
        run_sweep(jobs, tmp_path, backend="ray", address=address, workers=1, progress=False)
    assert time.perf_counter() - started < 60  # a guard against retrying for minutes, not a speed
    assert read_rows(tmp_path / "episodes.csv") == []  # no crashed rows either


def test_a_silent_address_times_out(monkeypatch):
    from doremi_bt import bench_safety

    def hang(*args: Any, **kwargs: Any) -> Any:  # a name lookup or a connect that never returns
        time.sleep(3)
        raise OSError("answered too late")

    monkeypatch.setattr(bench_safety.socket, "create_connection", hang)
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r"within 0\.3 s \(no answer\)"):
        check_ray_address("head.example:6379", timeout_s=0.3)
    assert time.perf_counter() - started < 3


def test_a_reachable_address_passes_the_check():
    import socket

    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        check_ray_address(f"127.0.0.1:{listener.getsockname()[1]}", timeout_s=2.0)
    check_ray_address("auto")  # Ray's own lookup: left to Ray


# -- 5. orphaned workers, SIGKILL and resume --------------------------------------------------
def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has died


EPISODES = 10  # more than the pool feeds its workers at once: without the fix they would go on


def _bench_command(out: Path) -> list[str]:
    script = Path(sys.executable).with_name("doremi-bt")
    head = [str(script)] if script.is_file() else [sys.executable, "-m", "doremi_bt.cli"]
    return [*head, "bench", "arm", "--tasks", "pick-place", "--disturbances", "p=0.0",
            "--strategies", "doremi", "--seeds", "1", "--episodes", str(EPISODES), "--workers", "2",
            "--out", str(out), "--no-progress"]  # fmt: skip


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_a_killed_sweep_and_the_sweep_resumes(tmp_path):
    out = tmp_path / "out"
    sweep = subprocess.Popen(_bench_command(out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 90
        workers: list[int] = []
        while time.monotonic() < deadline and len(workers) < 2:
            workers = [p for p in _children(sweep.pid) if _alive(p)]
            time.sleep(0.1)
        assert len(workers) == 2, f"no workers seen: {sweep.poll()}"
        time.sleep(1.0)  # the workers are inside their episodes
        os.kill(sweep.pid, signal.SIGKILL)
        sweep.wait(10)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    deadline = time.monotonic() + 5  # under two episodes' time: they must not finish the queue
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    survivors = [p for p in workers if _alive(p)]
    for pid in survivors:  # do not leave them behind if the check fails
        os.kill(pid, signal.SIGKILL)
    assert survivors == []

    before = read_rows(out / "episodes.csv")
    done = subprocess.run(_bench_command(out), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stdout + done.stderr
    rows = read_rows(out / "episodes.csv")
    assert sorted(int(r["episode"]) for r in rows) == list(range(EPISODES))  # none lost, none doubled
    assert all(r["error"] == "" for r in rows)
    assert [r for r in rows if r["wall_s"] in {b["wall_s"] for b in before}] == before  # kept, not re-run
