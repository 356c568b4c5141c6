"""The episode viewer: its data from an event log, the command's errors, and the page itself in a
real (headless) Chromium, which is moved to the violation of a knocked stack."""

import shutil
import subprocess

import pytest

from doremi_bt.cli import main
from doremi_bt.events import read_events
from doremi_bt.viewer import episode_view_data

CHROMIUM = next(
    (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None
)


@pytest.fixture(scope="module")
def knocked_stack(tmp_path_factory):
    """``run stack --seed 0 --knock-at 4.5 --frames 100``: the tower is toppled mid-place."""
    out = tmp_path_factory.mktemp("knocked")
    argv = ["run", "stack", "--seed", "0", "--knock-at", "4.5", "--frames", "100", "--dump-dir", str(out)]
    assert main([*argv, "--no-images"]) == 0
    assert main(["view", str(out)]) == 0
    return out


def test_view_data_has_the_tree_as_the_replan_found_it(knocked_stack):
    data = episode_view_data(read_events(knocked_stack / "events.jsonl"))
    before = [t for t in data["ticks"] if t.get("note") == "before replan-1"]
    assert len(before) == 1 and before[0]["tick"] == 93
    nodes = data["trees"][before[0]["tree"]]["nodes"]
    status = dict(zip([n["name"] for n in nodes], before[0]["status"], strict=False))
    assert status["place(green block, red block)"] == "H"  # aborted: ran, then halted
    index = data["ticks"].index(before[0])
    in_force = [p for p in data["plans"] if p["tick"] <= index][-1]["text"]
    assert in_force.startswith("(1) Pick the red block")  # the new plan only after this moment
    assert "the red block is on the brown block" in data["lanes"]
    assert any(m["kind"] == "violation" and m["t_s"] == pytest.approx(4.6) for m in data["markers"])


def test_view_and_frames_refuse_bad_input(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nothing")]) == 2
    assert "no events.jsonl" in capsys.readouterr().err
    argv = ["run", "symbolic-stack", "--frames", "--dump-dir", str(tmp_path), "--no-images"]
    assert main(argv) == 2
    assert "--frames needs a world with a camera" in capsys.readouterr().err
    zero = ["run", "stack", "--frames", "0", "--record", str(tmp_path / "r.gif"), "--dump-dir", str(tmp_path)]
    assert main(zero) == 2  # not silently overridden by --record
    assert "--frames 0: accepted: an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "r.gif").exists()


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary found (Debian: apt-get install chromium)")
def test_browser_shows_the_violation_moment(knocked_stack, tmp_path):
    page = (knocked_stack / "view.html").resolve().as_uri() + "#tick=93"
    flags = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars"]
    dom = subprocess.run([*flags, "--dump-dom", page], capture_output=True, text=True, timeout=120).stdout
    assert "tick 93 at 4.60 s (before replan-1)" in dom
    assert 'data-name="the red block is on the brown block?" data-status="FAILURE"' in dom
    assert 'data-name="place(green block, red block)" data-status="INVALID: halted"' in dom
    assert 'src="data:image/jpeg;base64,' in dom  # the camera frame at that moment
    assert "violated: the red block is on the brown block" in dom
    shot = tmp_path / "view-tick-93.png"
    subprocess.run(
        [*flags, "--window-size=1400,900", f"--screenshot={shot}", page], capture_output=True, timeout=120
    )
    imageio = pytest.importorskip("imageio.v3")
    assert imageio.imread(shot).shape[:2] == (900, 1400)
