"""doremi_bt: DoReMi plan monitoring and recovery on py_trees.

The main names are importable from the package itself (``from doremi_bt import RunSpec, run``);
each loads its module on first use, so ``import doremi_bt`` stays light (no simulator, no
model) and the package's modules, which import each other by full path, meet no import circle.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any


def _version() -> str:
    try:
        return metadata.version("doremi-bt")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "0+unknown"


__version__ = _version()

# name -> the module that defines it
_EXPORTS = {
    "Episode": "doremi_bt.episode",
    "EpisodeLimits": "doremi_bt.episode",
    "EpisodeRecord": "doremi_bt.record",
    "RunSpec": "doremi_bt.runner",
    "run": "doremi_bt.runner",
    "build_episode": "doremi_bt.runner",
    "World": "doremi_bt.world",
    "RunContext": "doremi_bt.context",
    "SkillLeaf": "doremi_bt.skill",
    "SkillRegistry": "doremi_bt.skill",
    "Detector": "doremi_bt.detector",
    "Verdict": "doremi_bt.detector",
    "FusedDetector": "doremi_bt.fused_detector",
    "Planner": "doremi_bt.planner",
    "ScriptedPlanner": "doremi_bt.planner",
    "RulePlanner": "doremi_bt.rule_planner",
    "Constraint": "doremi_bt.plan",
    "Step": "doremi_bt.plan",
    "parse_plan": "doremi_bt.plan",
    "Task": "doremi_bt.task",
    "DoremiError": "doremi_bt.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'doremi_bt' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
