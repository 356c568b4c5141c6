"""The skill-leaf authoring contract, the registry and check_skill."""

import pytest
from py_trees.common import Status

from doremi_bt.errors import UnknownNameError, WorldError
from doremi_bt.plan import Step
from doremi_bt.skill import SkillConformanceError, SkillLeaf, SkillRegistry
from doremi_bt.skill_check import check_skill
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


def _symbolic_check(leaf, **kwargs):
    return check_skill(
        leaf, args=("red block",), world=SymbolicWorld(), step_world=lambda w: w.step(0.05), **kwargs
    )


class Timed(SkillLeaf):
    """Uses the clock: check_skill hands it one (the world's time) when given none."""

    skill = "wait"
    template = "Wait for the {obj}"

    def start(self):
        self.until_s = self.clock.now_s + 0.2

    def update(self):
        return Status.SUCCESS if self.clock.now_s >= self.until_s - 1e-9 else Status.RUNNING


class Blocking(Timed):
    def update(self):  # runs the whole wait inside one tick: the world steps under it
        while super().update() == Status.RUNNING:
            self.world.step(0.05)
        return Status.SUCCESS


class NoSuper(Timed):
    def setup(self, **kwargs):
        self.configured = True


class NoSuperInitialise(Timed):
    def initialise(self):  # skips the base class: never engaged, so halt never runs
        self.start()


def test_check_skill_provides_a_clock_and_lists_every_rule():
    report = _symbolic_check(Timed)
    assert "setup hands the leaf a clock" in report
    assert "update returns within one control period of sim time" in report
    assert "halts once when its parent aborts it" in report
    assert "reports each start and end to the context" in report
    assert str(report).count("\n") == len(report.results) and "BROKEN" not in str(report)


def test_check_skill_names_a_blocking_update():
    with pytest.raises(SkillConformanceError, match="update returns within one control period") as caught:
        _symbolic_check(Blocking)
    assert "let 0.200 s of sim time pass inside update()" in str(caught.value)


def test_check_skill_names_a_setup_without_super():
    with pytest.raises(SkillConformanceError, match=r"setup calls super\(\)\.setup\(\*\*kwargs\)"):
        _symbolic_check(NoSuper)
    with pytest.raises(WorldError, match=r"must call super\(\)\.setup"):
        leaf = NoSuper("red block")
        leaf.setup(world=SymbolicWorld())
        leaf.tick_once()


def test_check_skill_drives_halt_from_outside():
    with pytest.raises(
        SkillConformanceError, match="halts exactly once per activation: halt ran 0 time"
    ) as caught:
        _symbolic_check(NoSuperInitialise)
    assert "halts once when its parent aborts it" in str(caught.value)
    assert "reports each start and end to the context" in str(caught.value)
