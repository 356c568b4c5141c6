"""`detector train`'s settings: the command's defaults are ``TrainConfig``'s (one recipe), and a
bad value names what is accepted. Torch-free: neither module imports torch."""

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
    assert {"vision_steps", "language_steps", "joint_steps", "batch_images", "joint_lr"} <= set(shared)
    for name in shared:
        assert args[name] == getattr(recipe, name), name
    assert recipe.vision_steps == 9000 and recipe.threads == 2  # the grounding recipe (docs/vlm.md)


@pytest.mark.parametrize(
    ("field", "value", "accepted"),
    [("vision_steps", -1, "integer >= 0"), ("language_lr", -1e-3, "number > 0"), ("joint_lr", 0.0, "> 0")],
)
def test_bad_train_config_values_name_what_is_accepted(field: str, value: float, accepted: str) -> None:
    from doremi_bt.vlm.train_config import TrainConfig

    with pytest.raises(ConfigError, match=f"{field}=.*accepted: .*{accepted}"):
        TrainConfig(train_set="a.npz", out_dir="m", **{field: value})
