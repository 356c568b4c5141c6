"""run --record FILE.gif|.mp4: the camera frames of the run as an animation."""

import imageio.v3 as iio

from doremi_bt.cli import main


def test_record_a_gif_of_a_short_stack(tmp_path, capsys):
    gif = tmp_path / "stack.gif"
    argv = [
        "run",
        "stack",
        "--seed",
        "0",
        "--no-images",
        "--dump-dir",
        str(tmp_path / "o"),
        "--record",
        str(gif),
    ]
    assert main(argv) == 0  # --record implied --frames
    assert "recording: " in capsys.readouterr().out
    frames = iio.imread(gif, index=None)
    assert frames.ndim == 4 and frames.shape[0] > 1 and frames.shape[-1] in (3, 4)
    assert (tmp_path / "o" / "frames.jsonl").is_file() and (tmp_path / "o" / "timeline.png").is_file()


def test_an_unknown_suffix_is_a_one_line_error(tmp_path, capsys):
    argv = ["run", "stack", "--no-images", "--dump-dir", str(tmp_path), "--record", str(tmp_path / "x.avi")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ".gif or .mp4" in err and "x.avi" in err
    assert not (tmp_path / "events.jsonl").exists()  # refused before the run


def test_a_task_without_a_camera_gets_the_frames_error(tmp_path, capsys):
    argv = ["run", "symbolic-stack", "--dump-dir", str(tmp_path), "--record", str(tmp_path / "x.gif")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--frames needs a world with a camera" in err
