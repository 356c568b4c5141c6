"""The skill-leaf authoring contract, the registry and check_skill."""

import pytest
from py_trees.common import Status

from doremi_bt.errors import UnknownNameError, WorldError
from doremi_bt.plan import Step
from doremi_bt.skill import SkillConformanceError, SkillLeaf, SkillRegistry, check_skill
from doremi_bt.symbolic import SYMBOLIC_SKILLS, SymbolicWorld


class Wave(SkillLeaf):
    skill = "wave"
    template = "Wave at the {person}"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.halts = []

    def start(self):
        self.ticks = 0

    def update(self):
        self.ticks += 1
        return Status.SUCCESS if self.ticks >= 3 else Status.RUNNING

    def halt(self, new_status):
        self.halts.append(new_status)


@pytest.mark.parametrize("leaf", list(SYMBOLIC_SKILLS), ids=lambda leaf: leaf.skill)
def test_every_registered_symbolic_skill_conforms(leaf):
    world = SymbolicWorld()
    passed = check_skill(
        leaf, args=_args(leaf), world=world, step_world=lambda w: w.step(0.05), max_ticks=100
    )
    assert "halts exactly once per activation" in passed
    assert "renders in text and dot" in passed


def _args(leaf):
    return ("red block",) if leaf.skill == "pick" else ("red block", "brown block")


def test_check_skill_without_a_world():
    assert "survives terminate(INVALID) twice before setup" in check_skill(Wave)


def test_halt_runs_once_per_activation_however_often_terminate_is_called():
    leaf = Wave("Ada")
    leaf.setup(world=object())
    leaf.tick_once()  # 1. R
    assert leaf.status == Status.RUNNING
    leaf.stop(Status.INVALID)  # abort
    leaf.stop(Status.INVALID)  # py_trees may stop it again (issue #439)
    assert leaf.halts == [Status.INVALID]
    for _ in range(3):
        leaf.tick_once()  # R, R, S
    assert leaf.status == Status.SUCCESS
    leaf.stop(Status.INVALID)  # a parent resets a finished child
    assert leaf.halts == [Status.INVALID, Status.SUCCESS]


def test_ticking_without_setup_is_a_clear_error():
    with pytest.raises(WorldError, match="before setup"):
        Wave("Ada").tick_once()
    with pytest.raises(WorldError, match="needs a world"):
        Wave("Ada").setup()


class Bad(SkillLeaf):
    skill = "bad"
    template = "Misbehave"

    def update(self):
        return "done"  # not a Status


class NeedsWorld(SkillLeaf):
    skill = "heavy"
    template = "Be heavy"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        raise RuntimeError("connects to the simulator in the constructor")


def test_check_skill_catches_broken_leaves():
    with pytest.raises(SkillConformanceError, match="RUNNING, SUCCESS or FAILURE"):
        check_skill(Bad, world=object())
    with pytest.raises(SkillConformanceError, match="without a world"):
        check_skill(NeedsWorld)


def test_registry_names_known_skills_and_checks_arguments():
    registry = SkillRegistry([Wave], name="party skills")
    assert registry.make(Step("wave", ("Ada",))).args == ("Ada",)
    with pytest.raises(UnknownNameError, match="known skills: wave"):
        registry.get("dance")
    with pytest.raises(UnknownNameError, match="takes 1 argument"):
        registry.make(Step("wave", ("Ada", "Bob")))
    assert [a.pattern for a in registry.actions()] == ["Wave at the {person}"]
