"""``check_skill``: hold a skill leaf class against the authoring contract of docs/skills.md, the
way Gymnasium's ``check_env`` holds an environment. Every rule has a name; the report lists each
one, passed or broken, and a broken one raises ``SkillConformanceError`` naming it."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from doremi_bt import defaults
from doremi_bt.clock import TIME_EPSILON_S, ManualClock
from doremi_bt.skill import SkillConformanceError, SkillLeaf, template_slots

__all__ = ["RULES", "RuleResult", "SkillCheckReport", "check_skill"]

VALID_STATUSES = (Status.RUNNING, Status.SUCCESS, Status.FAILURE)

DECLARES = "declares skill and template"
CONSTRUCTS = "constructs without a world"
RENDERS = "renders in text and dot"
TERMINATES = "survives terminate(INVALID) twice before setup"
SETUP_SUPER = "setup calls super().setup(**kwargs)"
CLOCK = "setup hands the leaf a clock"
RAISES = "ticks without raising"
STATUSES = "returns only RUNNING, SUCCESS or FAILURE"
NON_BLOCKING = "update returns within one control period of sim time"
HALT_ONCE = "halts exactly once per activation"
HALT_ABORT = "halts once when its parent aborts it"
EVENTS = "reports each start and end to the context"
RESTARTS = "restarts after being stopped"
RULES = (DECLARES, CONSTRUCTS, RENDERS, TERMINATES, SETUP_SUPER, CLOCK, RAISES, STATUSES,
         NON_BLOCKING, HALT_ONCE, HALT_ABORT, EVENTS, RESTARTS)  # fmt: skip


@dataclass(frozen=True)
class RuleResult:
    rule: str
    ok: bool
    detail: str = ""

    def __str__(self) -> str:
        return f"{'ok ' if self.ok else 'BROKEN'} {self.rule}" + (f": {self.detail}" if self.detail else "")


class SkillCheckReport(list[str]):
    """The names of the rules that passed (a list, as before); ``results`` holds every rule
    checked with its verdict and detail, and ``str()`` prints one line per rule."""

    def __init__(self, leaf_name: str, results: Sequence[RuleResult]) -> None:
        super().__init__(r.rule for r in results if r.ok)
        self.leaf_name = leaf_name
        self.results = list(results)

    @property
    def broken(self) -> list[RuleResult]:
        return [r for r in self.results if not r.ok]

    def __str__(self) -> str:
        return f"check_skill({self.leaf_name}):\n" + "\n".join(f"  {r}" for r in self.results)


class _WorldClock:
    """The clock check_skill hands a leaf when given none: the world's own ``time_s``."""

    def __init__(self, world: Any) -> None:
        self.world = world

    @property
    def now_s(self) -> float:
        return float(self.world.time_s)

    def advance(self, dt_s: float) -> None:
        """The world's steps move this clock."""


class _Events:
    """The run context check_skill hands a leaf when given none: it keeps the events."""

    def __init__(self, clock: Any) -> None:
        self.clock = clock
        self.events: list[dict[str, Any]] = []

    @property
    def now_s(self) -> float:
        return float(self.clock.now_s)

    def emit(self, kind: str, **fields: Any) -> None:
        self.events.append({"kind": kind, **fields})


class _Gate(Behaviour):  # type: ignore[misc]
    """The higher-priority sibling that aborts the leaf from outside, as a violated constraint does."""

    def __init__(self) -> None:
        super().__init__("abort?")
        self.abort = False

    def update(self) -> Status:
        return Status.SUCCESS if self.abort else Status.FAILURE


def check_skill(
    leaf_cls: type[SkillLeaf],
    *,
    args: Sequence[str] | None = None,
    world: Any = None,
    clock: Any = None,
    max_ticks: int = 50,
    step_world: Callable[[Any], None] | None = None,
    context: Any = None,
) -> SkillCheckReport:
    """Check a skill leaf class against the authoring contract; return the report (the names of
    the rules that passed; ``str(report)`` lists every rule). Raises ``SkillConformanceError``
    naming every broken rule.

    Without a world it checks what needs none: the constructor, renderings and a double
    ``terminate(INVALID)``. With ``world`` (and ``step_world(world)`` to advance it one control
    period, if it needs stepping) it sets the leaf up (with ``clock``, or one reading the world's
    ``time_s``; with ``context``, or one that keeps the events) and ticks it inside a selector, as a
    tree would: every status it returns, that no ``update`` lets a control period of sim time pass
    (a skill that steps the world itself blocks), that ``halt`` runs exactly once when it ends and
    once when its parent aborts it, however often py_trees terminates it, that it reports each
    start and end, and that it restarts.
    """
    results: list[RuleResult] = []

    def check(rule: str, ok: bool, detail: str = "") -> None:
        results.append(RuleResult(rule, ok, detail))

    slots = template_slots(leaf_cls.template)
    sample = tuple(args) if args is not None else tuple(f"sample {s}" for s in slots)
    check(DECLARES, bool(leaf_cls.skill and leaf_cls.template))
    try:
        leaf = leaf_cls(*sample)
    except Exception as error:  # the contract under test: the constructor must not need a world
        raise SkillConformanceError(
            f"{leaf_cls.__name__}({sample}) breaks the skill contract: {CONSTRUCTS}: {error!r}"
        ) from error
    check(CONSTRUCTS, True)
    text = py_trees.display.unicode_tree(leaf)
    dot = py_trees.display.dot_tree(leaf).to_string()
    check(RENDERS, leaf.name in text and leaf.name in dot, f"name {leaf.name!r} missing")
    try:
        leaf.stop(Status.INVALID)
        leaf.stop(Status.INVALID)
        check(TERMINATES, True)
    except Exception as error:
        check(TERMINATES, False, repr(error))

    if world is not None:
        _Ticking(leaf_cls(*sample), world, clock, context, step_world, check).run(max_ticks)
    report = SkillCheckReport(leaf_cls.__name__, results)
    if report.broken:
        broken = SkillConformanceError(
            f"{leaf_cls.__name__} breaks the skill contract: "
            + "; ".join(f"{r.rule}" + (f": {r.detail}" if r.detail else "") for r in report.broken)
            + f"\n{report}"
        )
        broken.report = report  # type: ignore[attr-defined]
        raise broken
    return report


class _Ticking:
    """The world half of check_skill: set up, one activation to its end, a restart and an abort."""

    def __init__(
        self, leaf: SkillLeaf, world: Any, clock: Any, context: Any, step_world: Any, check: Any
    ) -> None:
        self.leaf, self.world, self.step_world, self.check = leaf, world, step_world, check
        has_time = isinstance(getattr(world, "time_s", None), (int, float))
        self.clock = clock if clock is not None else _WorldClock(world) if has_time else ManualClock()
        self.context = context if context is not None else _Events(self.clock)
        period = getattr(world, "control_dt_s", None)
        self.period_s = float(period) if isinstance(period, (int, float)) else None
        self.halts: list[Status] = []
        self.longest: tuple[float, int] = (0.0, 0)  # [s] the most sim time one tick let pass, and which
        self.gate = _Gate()
        self.root = py_trees.composites.Selector("check_skill", memory=False, children=[self.gate, leaf])
        self.ticks = 0

    def _time(self) -> float | None:
        value = getattr(self.world, "time_s", None)
        return float(value) if isinstance(value, (int, float)) else None

    def _tick(self) -> Status:
        before = self._time()
        self.root.tick_once()
        self.ticks += 1
        after = self._time()
        if before is not None and after is not None and after - before > self.longest[0]:
            self.longest = (after - before, self.ticks)
        status: Status = self.leaf.status
        return status

    def _step(self) -> None:
        if self.step_world is not None:
            self.step_world(self.world)
        if isinstance(self.clock, ManualClock):
            self.clock.advance(self.period_s or defaults.CONTROL_DT_S)

    def run(self, max_ticks: int) -> None:
        leaf, check = self.leaf, self.check
        original_halt = leaf.halt

        def counting_halt(new_status: Status) -> None:
            self.halts.append(new_status)
            original_halt(new_status)

        leaf.halt = counting_halt  # type: ignore[method-assign]
        phase = "setup"
        try:
            leaf.setup(world=self.world, clock=self.clock, context=self.context)
            unset = f"{type(leaf).__name__}.setup() leaves self.world unset: call super().setup(**kwargs)"
            check(SETUP_SUPER, leaf.world is self.world, unset)
            if leaf.world is not self.world:
                return
            check(CLOCK, leaf.clock is not None, "self.clock is None after setup(clock=...)")
            phase = "the first activation"
            self._first_activation(max_ticks)
            phase = "a restart and an abort"
            self._restart_and_abort()
        except Exception as error:
            check(RAISES, False, f"{error!r} during {phase} (tick {self.ticks})")
            return
        finally:
            with_root_stopped(self.root)
        check(RAISES, True)
        self._check_time()
        self._check_events()

    def _first_activation(self, max_ticks: int) -> None:
        statuses = []
        for _ in range(max_ticks):
            statuses.append(self._tick())
            if statuses[-1] != Status.RUNNING:
                break
            self._step()
        bad = sorted({str(s) for s in statuses if s not in VALID_STATUSES})
        self.check(STATUSES, not bad, f"returned {', '.join(bad)}")
        self.root.stop(Status.INVALID)
        self.root.stop(Status.INVALID)  # py_trees may terminate a finished child again (#439)
        ran = f"halt ran {len(self.halts)} time(s) in one activation ended by {statuses[-1].name}"
        self.check(HALT_ONCE, len(self.halts) == 1, ran)

    def _restart_and_abort(self) -> None:
        self._step()
        status = self._tick()
        self.check(RESTARTS, status in VALID_STATUSES, f"returned {status} on its first tick after a stop")
        if status != Status.RUNNING:
            self.check(HALT_ABORT, True, "not tried: it ended on its first tick")
            return
        self._step()
        before = len(self.halts)
        self.gate.abort = True  # the higher-priority sibling succeeds: the selector aborts the leaf
        self._tick()
        self.root.stop(Status.INVALID)
        self.root.stop(Status.INVALID)
        got = [s.name for s in self.halts[before:]]
        self.check(HALT_ABORT, got == ["INVALID"], f"halt ran with {got} after the abort, expected [INVALID]")

    def _check_time(self) -> None:
        longest_s, tick = self.longest
        limit = self.period_s if self.period_s is not None else 0.0
        blocked = longest_s >= limit - TIME_EPSILON_S if limit else longest_s > TIME_EPSILON_S
        self.check(NON_BLOCKING, not blocked,
                   f"tick {tick} let {longest_s:.3f} s of sim time pass inside update() (the control "
                   f"period is {limit:g} s): a skill must not step the world, plan in start() and "
                   "advance a little each update()")  # fmt: skip

    def _check_events(self) -> None:
        events = getattr(self.context, "events", None)
        if events is None:
            return
        kinds = [e["kind"] for e in events if e.get("kind") in ("skill_started", "skill_ended")]
        started, ended = kinds.count("skill_started"), kinds.count("skill_ended")
        ok = started == ended == len(self.halts) and started > 0
        self.check(EVENTS, ok, f"{started} skill_started, {ended} skill_ended, {len(self.halts)} halts")


def with_root_stopped(root: Behaviour) -> None:
    """Leave the checked leaf stopped whatever happened (errors while stopping are not its rule)."""
    try:
        root.stop(Status.INVALID)
    except Exception:  # the check has already reported what broke
        return
