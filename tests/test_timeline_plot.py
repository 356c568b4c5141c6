"""timeline.png: written by 'doremi-bt run' and 'doremi-bt view', drawn from events.jsonl."""

import pytest

from doremi_bt.cli import main
from doremi_bt.events import read_events
from doremi_bt.timeline_plot import timeline_figure

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _gids(figure):
    return {artist.get_gid() for axis in figure.axes for artist in axis.get_children()} - {None}


@pytest.fixture(scope="module")
def knocked(tmp_path_factory):
    out = tmp_path_factory.mktemp("knock")
    argv = ["run", "stack", "--seed", "0", "--knock-at", "4.5", "--no-images", "--dump-dir", str(out)]
    assert main(argv) in (0, 1)
    return out


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_run_writes_a_timeline_png_of_sane_size(knocked, capsys):
    path = knocked / "timeline.png"
    width, height = _png_size(path)
    assert 600 <= width <= 3000 and 200 <= height <= 3000
    assert path.stat().st_size > 5000
    path.unlink()
    assert main(["view", str(knocked)]) == 0  # view draws it too
    assert "timeline: " in capsys.readouterr().out and path.is_file()


def test_a_violation_draws_its_marker_and_the_replan_its_line(knocked):
    events = read_events(knocked / "events.jsonl")
    assert any(e["kind"] == "violation" for e in events)
    gids = _gids(timeline_figure(events))
    assert {"violation", "replan", "skill:aborted", "skill:succeeded", "answer:yes", "answer:no"} <= gids
    assert "disturbance" in gids


def test_no_violation_no_marker_and_skipped_disturbances_drawn_apart():
    events = [
        {"kind": "skill_started", "step": "(1) Pick", "t_s": 0.0},
        {"kind": "detector_query", "source": "detector", "satisfied": {"holding": True}, "t_s": 0.5},
        {"kind": "disturbance", "what": "drop", "skipped": "nothing held", "t_s": 0.7},
        {"kind": "skill_ended", "step": "(1) Pick", "outcome": "succeeded", "t_s": 1.0},
        {"kind": "episode_end", "success": True, "t_s": 1.0},
    ]
    gids = _gids(timeline_figure(events))
    assert "violation" not in gids and "replan" not in gids and "disturbance" not in gids
    assert {"disturbance:skipped", "skill:succeeded", "answer:yes"} <= gids


def test_a_log_without_times_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "events.jsonl").write_text('{"kind": "plan"}\n')
    from doremi_bt.timeline_plot import write_timeline

    with pytest.raises(Exception, match="no timed events"):
        write_timeline(tmp_path)
