"""Benchmark sweeps: determinism across backends and worker counts, resume, crashes, reports."""

import csv

import pytest

from doremi_bt.bench import Setting, comparable, make_jobs, read_rows, run_sweep
from doremi_bt.bench_report import markdown_table, summarise, write_plots
from doremi_bt.cli import main
from doremi_bt.errors import ConfigError
from doremi_bt.registry import BENCHMARKS

SMOKE = [
    Setting("pick-place", "p=0.2", {"drop_prob_per_s": 0.2, "place_noise_cm": 0.0}),
    Setting("stack", "n=1.0;p=0.1", {"place_noise_cm": 1.0, "drop_prob_per_s": 0.1}),
]


def smoke_jobs():
    return make_jobs(SMOKE, ["saycan", "doremi"], seeds=1, episodes=2)


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return read_rows(run_sweep(smoke_jobs(), out, workers=1, progress=False))


def test_results_do_not_depend_on_the_worker_count(serial_rows, tmp_path):
    parallel = read_rows(run_sweep(smoke_jobs(), tmp_path, workers=2, progress=False))
    assert len(serial_rows) == 8
    assert comparable(parallel) == comparable(serial_rows)


def test_results_do_not_depend_on_the_backend(serial_rows, tmp_path):
    # A local Ray instance (Ray 2.61 dropped local_mode): real workers, as on a cluster.
    rows = read_rows(run_sweep(smoke_jobs(), tmp_path, backend="ray", workers=2, progress=False))
    assert comparable(rows) == comparable(serial_rows)


def test_strategies_meet_the_same_episodes(serial_rows):
    seeds = {(r["task"], r["episode"]): set() for r in serial_rows}
    for row in serial_rows:
        seeds[(row["task"], row["episode"])].add(row["episode_seed"])
    assert all(len(s) == 1 for s in seeds.values())


def test_resume_skips_finished_episodes_and_drops_a_torn_row(tmp_path):
    path = run_sweep(smoke_jobs()[:3], tmp_path, workers=1, progress=False)
    first = read_rows(path)
    with path.open("a") as handle:
        handle.write("stack,n=1.0;p=0.1,doremi,0,1,123,oracle,ru")  # killed mid-write
    run_sweep(smoke_jobs(), tmp_path, workers=1, progress=False)
    rows = read_rows(path)
    assert len(rows) == 8
    assert [r["wall_s"] for r in rows[:3]] == [r["wall_s"] for r in first]  # not re-run
    run_sweep(smoke_jobs(), tmp_path, workers=1, progress=False)
    assert len(read_rows(path)) == 8


def test_a_crashing_episode_is_recorded_and_the_sweep_goes_on(tmp_path):
    broken = Setting("stack", "n=99", {"place_noise_cm": 99.0})  # out of range: the episode raises
    jobs = make_jobs([broken, SMOKE[0]], ["doremi"], seeds=1, episodes=1)
    rows = read_rows(run_sweep(jobs, tmp_path, workers=1, progress=False))
    assert len(rows) == 2
    crashed = next(r for r in rows if r["disturbance"] == "n=99")
    assert "place_noise_cm=99.0 out of range" in crashed["error"] and crashed["success"] == "False"
    assert next(r for r in rows if r["disturbance"] == "p=0.2")["error"] == ""


def test_table_and_plots(serial_rows, tmp_path):
    grid = BENCHMARKS.get("arm")
    table = markdown_table(grid, serial_rows)
    assert "| pick-place | p=0.2 |" in table and "(81±9)" in table  # the paper's SayCan number beside ours
    assert "| stack | n=1.0;p=0.1 |" in table
    stats = summarise(serial_rows)
    assert 0 <= stats[("stack", "n=1.0;p=0.1", "doremi")].success_mean <= 100
    paths = write_plots(grid, serial_rows, tmp_path)
    assert [p.name for p in paths] == ["success.png", "time.png"] and all(
        p.stat().st_size > 1000 for p in paths
    )


def test_bench_command_end_to_end(tmp_path, capsys):
    argv = ["bench", "arm", "--out", str(tmp_path), "--tasks", "pick-place", "--disturbances", "p=0.3"]
    code = main(
        [
            *argv,
            "--strategies",
            "doremi,saycan",
            "--seeds",
            "2",
            "--episodes",
            "1",
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    assert "| pick-place | p=0.3 |" in out and "episodes/s" in out
    assert (tmp_path / "table.md").is_file() and (tmp_path / "success.png").is_file()
    with (tmp_path / "episodes.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == 4


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--strategies", "yolo"], "unknown strategy 'yolo'"),
        (["--tasks", "juggling"], "unknown benchmark task 'juggling'; known: pick-place, stack"),
        (["--disturbances", "p=0.9"], "unknown disturbance 'p=0.9'; known: "),
        (["--backend", "slurm"], "unknown backend 'slurm'; accepted: process, ray"),
        (["--workers", "0"], "--workers must be >= 1"),
        (["--seeds", "0"], "need at least one seed"),
    ],
)
def test_bench_bad_input(extra, message, tmp_path, capsys):
    assert main(["bench", "arm", "--out", str(tmp_path), "--no-progress", *extra]) == 2
    assert message in capsys.readouterr().err


def test_unknown_grid(capsys):
    assert main(["bench", "kitchen"]) == 2
    assert "unknown benchmark 'kitchen'; known: arm" in capsys.readouterr().err


def test_make_jobs_validates():
    with pytest.raises(ConfigError):
        make_jobs(SMOKE, ["doremi"], seeds=1, episodes=0)
