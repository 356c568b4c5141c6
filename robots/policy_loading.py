"""Building a humanoid walking policy from its spec: the bundled roboschool network, a TorchScript
file, or any object with ``act``. torch is imported only here, when a torch policy is built, so
``pip install doremi-bt`` without the ``humanoid`` extra runs everything else and a humanoid task
says which extra it needs."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

from doremi_bt.errors import ConfigError
from robots.locomotion import LocomotionPolicy

POLICY_FORMS = ("roboschool", "torchscript:PATH/TO/POLICY.pt")


def load_policy(spec: str | LocomotionPolicy = "roboschool", **kwargs: Any) -> LocomotionPolicy:
    """``"roboschool"`` (default), ``"torchscript:PATH"`` (roboschool observation layout), or a
    policy object, which is returned as is."""
    if not isinstance(spec, str):
        if not isinstance(spec, LocomotionPolicy):
            raise ConfigError(f"policy {spec!r} has no act(state, command); accepted: {POLICY_FORMS}")
        return spec
    name, _, argument = spec.partition(":")
    if name == "roboschool" and not argument:
        roboschool: LocomotionPolicy = _torch_policy().RoboschoolPolicy()
        return roboschool
    if name == "torchscript" and argument:
        path = Path(argument)
        if not path.is_file():
            raise ConfigError(f"TorchScript policy {argument!r} not found; accepted: {POLICY_FORMS}")
        program: LocomotionPolicy = _torch_policy().load_torchscript(path, **kwargs)
        return program
    raise ConfigError(f"unknown locomotion policy {spec!r}; accepted: {', '.join(POLICY_FORMS)}")


INSTALL_HUMANOID = "pip install 'doremi-bt[humanoid]'"


def _torch_policy() -> ModuleType:
    """:mod:`robots.torch_policy`, or a one-line ConfigError naming the extra that brings torch."""
    try:
        import robots.torch_policy as torch_policy
    except ModuleNotFoundError as error:
        if error.name is None or error.name.split(".")[0] != "torch":
            raise
        raise ConfigError(
            f"the humanoid's walking policy needs torch, which the base install leaves out; "
            f"install it with: {INSTALL_HUMANOID}"
        ) from None
    return torch_policy
