"""``doremi-bt detector reproduce``: the bundled arm weights' recipe as one resumable command."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from doremi_bt.cli import main
from doremi_bt.errors import ConfigError
from doremi_bt.vlm import recipe
from doremi_bt.vlm.detector import BUNDLED_WEIGHTS

pytest.importorskip("torch")


def test_the_last_step_is_the_run_that_made_the_bundled_weights():
    record = json.loads((BUNDLED_WEIGHTS / "training.json").read_text())
    assert record["stage"] == "done"
    made = record["train"]
    last = recipe.STEPS[-1]
    assert last.out == recipe.FINAL_MODEL
    assert [Path(p).name for p in made["train_set"].split(",")] == list(last.train_sets)
    assert (
        made["joint_steps"],
        made["joint_lr"],
        made["language_steps"],
        made["patch_px"],
        made["kept_patches"],
        made["threads"],
    ) == (
        last.joint_steps,
        last.joint_lr,
        last.language_steps,
        last.patch_px,
        last.kept_patches,
        last.threads,
    )
    assert Path(made["resume_from"]).name == last.resume_from  # the step before it, in its folder there
    assert record["spec"]["kept_patches"] == last.kept_patches


def test_each_run_resumes_an_earlier_step_and_reads_sets_made_before_it():
    made: set[str] = set()
    for step in recipe.STEPS:
        if isinstance(step, recipe.TrainStep):
            assert set(step.train_sets) <= made and "heldout.npz" in made
            assert step.resume_from is None or step.resume_from in made
            assert step.vision_from is None or step.vision_from in made
        made.add(step.out)


def test_each_run_keeps_its_recorded_thread_count_unless_told(tmp_path):
    record = json.loads((BUNDLED_WEIGHTS / "training.json").read_text())
    assert recipe.STEPS[-1].threads == record["train"]["threads"]
    first = next(s for s in recipe.STEPS if isinstance(s, recipe.TrainStep) and s.out == "blip2")
    assert (first.threads, first.vision_from) == (1, "tower")  # out/vlm/blip2 ran on one thread
    assert recipe.train_config(first, tmp_path, 1.0).threads == 1
    assert recipe.train_config(first, tmp_path, 1.0, threads=2).threads == 2
    assert recipe.train_config(first, tmp_path, 1.0).vision_from == str(tmp_path / "tower")


def test_a_step_made_on_another_thread_count_is_not_taken_for_the_recorded_one(tmp_path):
    from dataclasses import asdict

    tower = next(s for s in recipe.STEPS if isinstance(s, recipe.TrainStep) and s.out == "tower")
    made = asdict(recipe.train_config(tower, tmp_path, 1.0, threads=1))  # recorded: 2 threads
    (tmp_path / "tower").mkdir()
    (tmp_path / "tower" / "training.json").write_text(json.dumps({"stage": "done", "train": made}))
    with pytest.raises(
        ConfigError, match=r"\(threads=1 where it has 2\); accepted: the --scale and --threads"
    ):
        recipe.step_done(tower, tmp_path, 1.0)
    assert recipe.step_done(tower, tmp_path, 1.0, threads=1)  # the count it was made with


def test_a_shrunk_run_makes_a_loadable_detector_and_a_second_run_skips_every_step(tmp_path, capsys):
    from doremi_bt.vlm.detector import Blip2Detector, DetectorOptions

    work = tmp_path / "recipe"
    assert main(["detector", "reproduce", "--work-dir", str(work), "--scale", "0.0005"]) == 0
    first = capsys.readouterr().out
    assert first.count(" done in ") == len(recipe.STEPS)
    assert not list(work.glob("*.partial*"))  # each set written aside and renamed when complete
    final = work / recipe.FINAL_MODEL
    # The model records the loop frames it was trained on: what a run is checked against once bundled.
    with np.load(work / recipe.LOOP_SET) as loop_set:
        first = recipe.image_digests(loop_set["images"][:1])
    assert json.loads((final / recipe.LOOP_FRAMES_RECORD).read_text()) == {"frames": first}
    assert recipe.check_loop_frames(final, 1, print)
    detector = Blip2Detector(final, DetectorOptions(threads=1))
    assert detector.model.config.vision_config.patch_size == 8
    assert detector.model.config.vision_config.kept_patches == 64
    (answer,) = detector.probabilities(np.zeros((128, 128, 3), np.uint8), ["Is the red block on the table?"])
    assert 0.0 <= answer <= 1.0

    assert main(["detector", "reproduce", "--work-dir", str(work), "--scale", "0.0005"]) == 0
    again = capsys.readouterr().out
    assert " done in " not in again and again.count(" done ") == len(recipe.STEPS)

    # A run cut off in its last step runs that step again, and only that one.
    record = final / "training.json"
    record.write_text(json.dumps({**json.loads(record.read_text()), "stage": "joint step 1"}))
    assert main(["detector", "reproduce", "--work-dir", str(work), "--scale", "0.0005"]) == 0
    resumed = capsys.readouterr().out
    assert resumed.count(" done in ") == 1 and f"{recipe.FINAL_MODEL} done in" in resumed

    # The shrunk sets and models are never taken for the recorded recipe's, nor overwritten.
    before = (work / "train.npz").stat().st_mtime_ns
    with pytest.raises(
        ConfigError,
        match=r"train.npz' was made with other arguments .* at scale 1 \(scenes=13 where it has 26000, .*\); accepted",
    ):
        recipe.reproduce(str(work), scale=1.0)
    assert main(["detector", "reproduce", "--work-dir", str(work), "--plan"]) == 2
    assert (work / "train.npz").stat().st_mtime_ns == before


def test_bad_options_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"scale=2; accepted: a number in \(0, 1\]"):
        recipe.reproduce(str(tmp_path / "r"), scale=2)
    with pytest.raises(ConfigError, match="workers=0; accepted: an integer >= 1"):
        recipe.reproduce(str(tmp_path / "r"), workers=0)
    assert not (tmp_path / "r").exists()  # refused before anything was written
    (tmp_path / "a file").write_text("")
    with pytest.raises(ConfigError, match=r"work folder .* cannot be made .*accepted: a folder path"):
        recipe.reproduce(str(tmp_path / "a file"))


def test_a_run_says_whether_it_draws_the_loop_frames_the_weights_were_trained_on(tmp_path):
    (drawn,) = recipe.loop_frame_digests(1)
    said: list[str] = []
    record = tmp_path / recipe.LOOP_FRAMES_RECORD
    record.write_text(json.dumps({"frames": [drawn, "later frames"]}))
    assert recipe.check_loop_frames(tmp_path, 1, said.append)
    assert "the first 1 loop frames drawn are those" in said[-1]
    record.write_text(json.dumps({"frames": ["another frame"]}))
    assert not recipe.check_loop_frames(tmp_path, 1, said.append)
    assert "(frame 0 of the first 1 on): the run makes comparable weights, not those bits" in said[-1]
    record.unlink()
    assert not recipe.check_loop_frames(tmp_path, 1, said.append)
    assert "no record of 1 loop frames" in said[-1]


def test_the_bundled_weights_record_the_loop_frames_they_were_trained_on():
    record = json.loads((BUNDLED_WEIGHTS / recipe.LOOP_FRAMES_RECORD).read_text())
    frames = record["frames"]
    assert len(frames) >= recipe.CHECKED_LOOP_FRAMES and all(len(f) == 16 for f in frames)


def test_sets_are_drawn_beside_the_first_training_step_that_leaves_a_core_free():
    step_of = {step.out: n for n, step in enumerate(recipe.STEPS, 1)}
    later_sets = [step_of["train-seed1.npz"], step_of["loop-seed2.npz"]]
    assert recipe.sets_beside(None, cores=2) == {step_of["blip2"]: later_sets}  # its 1 thread
    assert recipe.sets_beside(None, cores=4) == {step_of["tower"]: later_sets}  # its 2 threads
    assert recipe.sets_beside(None, cores=1) == {}
    assert recipe.sets_beside(2, cores=2) == {}  # every run told to take both cores
    plan = recipe.plan_lines(Path("/nonexistent/recipe"))
    beside = recipe.sets_beside(None, os.cpu_count() or 1)
    aside = {n for numbers in beside.values() for n in numbers}
    total = sum(s.minutes for n, s in enumerate(recipe.STEPS, 1) if n not in aside)
    assert f"in all ~{total} min" in plan[-2]
