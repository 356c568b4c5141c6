"""A sweep folder remembers its learned detectors' weights: a resume with other weights stops."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from doremi_bt.bench import Setting, make_jobs, read_rows, run_sweep
from doremi_bt.errors import ConfigError
from doremi_bt.sweep_weights import MANIFEST, check_detector_weights, manifest_key, weights_fingerprint


def _weights(folder: Path, content: bytes) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "model.safetensors").write_bytes(content)
    (folder / "config.json").write_text("{}")  # not a weight file: not in the fingerprint
    return folder


def test_the_fingerprint_follows_the_weights_and_only_learned_detectors_have_one(tmp_path: Path) -> None:
    folder = _weights(tmp_path / "m", b"first")
    spec = f"blip2:{folder},confirm=3"
    first = weights_fingerprint(spec, "stack")
    assert (
        first is not None and weights_fingerprint(f"blip2:{folder}", "stack") == first
    )  # options do not count
    (folder / "config.json").write_text('{"changed": 1}')
    assert weights_fingerprint(spec, "stack") == first
    (folder / "model.safetensors").write_bytes(b"second")
    assert weights_fingerprint(spec, "stack") not in (None, first)
    assert weights_fingerprint(f"holding=suction,*=blip2:{folder}", "stack") == weights_fingerprint(
        spec, "stack"
    )
    assert weights_fingerprint("oracle", "stack") is None
    assert weights_fingerprint("oracle:tpr=0.9,fpr=0.1", "stack") is None
    # vlm reads the task's world's bundled folder: the arm's and the humanoid's differ
    arm, humanoid = weights_fingerprint("vlm", "stack"), weights_fingerprint("vlm", "move-box")
    assert None not in (arm, humanoid) and arm != humanoid
    assert weights_fingerprint("vlm:finetuned=0", "prepare-food") == humanoid


def test_a_resume_with_other_weights_stops_and_a_fresh_detector_is_recorded(tmp_path: Path) -> None:
    folder = _weights(tmp_path / "m", b"first")
    spec, out = f"blip2:{folder}", tmp_path / "sweep"
    check_detector_weights([(spec, "stack"), ("oracle", "stack")], out, ran=set())
    recorded = json.loads((out / MANIFEST).read_text())
    assert list(recorded) == [manifest_key(spec, "stack")]  # the oracle reads no weights
    (folder / "model.safetensors").write_bytes(b"second")
    with pytest.raises(ConfigError, match=r"run with other weights .* a new --out folder"):
        check_detector_weights([(spec, "stack")], out, ran={(spec, "stack")})
    assert json.loads((out / MANIFEST).read_text()) == recorded  # nothing rewritten
    check_detector_weights([(spec, "stack")], out, ran=set())  # no rows of it yet: the new weights
    key = manifest_key(spec, "stack")
    assert json.loads((out / MANIFEST).read_text())[key] != recorded[key]


def test_run_sweep_checks_before_touching_the_episodes(tmp_path: Path) -> None:
    jobs = make_jobs([Setting("stack", "p=0.0", {})], ["doremi"], seeds=1, episodes=1)
    path = run_sweep(jobs, tmp_path, workers=1, progress=False)
    assert not (tmp_path / MANIFEST).exists() and len(read_rows(path)) == 1
    text = path.read_text().replace(",oracle,", ",vlm,")  # as if a vlm sweep had written the row
    path.write_text(text)
    (tmp_path / MANIFEST).write_text(json.dumps({manifest_key("vlm", "stack"): "0" * 64}))  # other weights
    vlm_jobs = make_jobs([Setting("stack", "p=0.0", {})], ["doremi"], seeds=1, episodes=1, detector="vlm")
    with pytest.raises(ConfigError, match="stack episodes of --detector vlm run with other weights"):
        run_sweep(vlm_jobs, tmp_path, workers=1, progress=False)
    assert path.read_text() == text
