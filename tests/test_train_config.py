"""`detector train`'s settings: the command's defaults are ``TrainConfig``'s (one recipe), and a
bad value names what is accepted (`detector eval`'s too, before it loads anything). The settings
module and the CLI import no torch."""

from __future__ import annotations

import pytest

from doremi_bt.errors import ConfigError


def test_the_train_command_defaults_are_the_train_configs() -> None:
    import argparse

    from doremi_bt.vlm.cli import add_commands
    from doremi_bt.vlm.train_config import TrainConfig

    parser = argparse.ArgumentParser()
    add_commands(parser.add_subparsers())
    args = vars(parser.parse_args(["detector", "train"]))
    recipe = TrainConfig(train_set="a.npz", out_dir="m")
    shared = [name for name in args if hasattr(recipe, name) and name not in ("train_set", "heldout_set")]
    assert {"vision_steps", "language_steps", "joint_steps", "batch_images", "joint_lr", "shift_px"} <= set(
        shared
    )
    for name in shared:
        assert args[name] == getattr(recipe, name), name
    assert recipe.vision_steps == 9000 and recipe.threads == 2  # the grounding recipe (docs/vlm.md)


@pytest.mark.parametrize(
    ("field", "value", "accepted"),
    [
        ("vision_steps", -1, "integer >= 0"),
        ("language_lr", -1e-3, "number > 0"),
        ("joint_lr", 0.0, "> 0"),
        ("shift_px", 9, "integer 0..8"),
    ],
)
def test_bad_train_config_values_name_what_is_accepted(field: str, value: float, accepted: str) -> None:
    from doremi_bt.vlm.train_config import TrainConfig

    with pytest.raises(ConfigError, match=f"{field}=.*accepted: .*{accepted}"):
        TrainConfig(train_set="a.npz", out_dir="m", **{field: value})


@pytest.mark.parametrize(
    ("option", "accepted"), [("--threshold=1.5", "a probability in"), ("--threads=0", "integer >= 1")]
)
def test_detector_eval_refuses_bad_options_before_it_loads_anything(
    option: str, accepted: str, capsys
) -> None:
    pytest.importorskip("torch")
    from doremi_bt.cli import main

    # The scene set does not exist: the options are checked first, so their error is the one given.
    assert main(["detector", "eval", "--scenes", "missing.npz", option]) == 2
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and accepted in error
