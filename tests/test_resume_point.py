"""A training run cut off mid-stage goes on from its resume point to the same bits."""

from dataclasses import replace
from pathlib import Path

import pytest

pytest.importorskip("torch")

from safetensors.torch import load_file

from doremi_bt.vlm import optim
from doremi_bt.vlm.dataset import DatasetConfig, generate_scenes
from doremi_bt.vlm.resume_point import RESUME_FILE, ResumePoint
from doremi_bt.vlm.train import train
from doremi_bt.vlm.train_config import TrainConfig, tiny_config


class CutOff(Exception):
    pass


def _cut_at(monkeypatch, label: str, step: int) -> None:
    """Make the run stop right after step ``step`` (from 0) of the stage logged as ``label``."""
    add = optim.StepLog.add

    def add_then_stop(self, at, loss, accuracy):
        add(self, at, loss, accuracy)
        if self.label == label and at == step:
            raise CutOff

    monkeypatch.setattr(optim.StepLog, "add", add_then_stop)


def _weights(folder: Path) -> dict:
    return load_file(str(folder / "model.safetensors"))


def test_a_run_cut_off_in_each_stage_ends_with_the_weights_of_a_run_never_stopped(tmp_path, monkeypatch):
    scenes = generate_scenes(DatasetConfig(scenes=6, image_size_px=32, seed=2)).save(tmp_path / "s.npz")
    config = replace(
        tiny_config(TrainConfig(train_set=str(scenes), out_dir=str(tmp_path / "whole"))),
        vision_steps=4,
        language_steps=4,
        joint_steps=4,
        checkpoint_every=2,
    )
    whole = train(config, echo=None)
    assert not (whole / RESUME_FILE).exists()  # removed once done

    cut = replace(config, out_dir=str(tmp_path / "cut"))
    for label in ("vision", "language", "joint"):  # cut after step 3 of each, a point at step 2
        with monkeypatch.context() as patched:
            _cut_at(patched, label, 2)
            with pytest.raises(CutOff):
                train(cut, echo=None)
        assert (Path(cut.out_dir) / RESUME_FILE).is_file()
    lines: list[str] = []
    resumed = train(cut, echo=lines.append)
    assert any("resuming from" in line and "joint step 2" in line for line in lines)
    assert not any("vision step" in line or "language step" in line for line in lines)  # nothing redone
    mine, theirs = _weights(resumed), _weights(whole)
    assert mine.keys() == theirs.keys()
    assert all(bool((mine[k] == theirs[k]).all()) for k in mine), "resumed weights differ"


def test_a_point_is_used_only_by_a_run_with_the_same_arguments(tmp_path):
    import numpy as np
    import torch

    config = TrainConfig(train_set="s.npz", out_dir=str(tmp_path), threads=2)
    model, rng = torch.nn.Linear(2, 2), np.random.default_rng(7)
    rng.random(3)
    ResumePoint(tmp_path, config).save(
        "language", 2, model, rng, optimizer=torch.optim.SGD(model.parameters())
    )
    said: list[str] = []
    # How often it logs and checkpoints leaves the weights alone; threads and rates do not.
    same = ResumePoint(tmp_path, replace(config, log_every=5, checkpoint_every=10))
    assert same.load(said.append) and "resuming from" in said[-1] and "language step 2" in said[-1]
    assert same.start("vision", 9).done == 9 and same.start("joint", 9).done == 0
    stream = np.random.default_rng(0)
    same.start("language", 9).restore(stream)
    assert stream.random() == rng.random()  # the stream goes on where it was saved
    for other in (replace(config, threads=1), replace(config, joint_lr=1e-4)):
        assert not ResumePoint(tmp_path, other).load(said.append)
        assert "was made with other" in said[-1] and said[-1].endswith("not used, the run starts afresh")
    (tmp_path / RESUME_FILE).write_bytes(b"not a resume point")
    assert not ResumePoint(tmp_path, config).load(said.append)
    assert "unreadable" in said[-1] and "the run starts afresh" in said[-1]
    torch.save(torch.zeros(3), tmp_path / RESUME_FILE)  # readable, but not a point
    assert not ResumePoint(tmp_path, config).load(said.append)
    assert "is not one this code writes: not used, the run starts afresh" in said[-1]
