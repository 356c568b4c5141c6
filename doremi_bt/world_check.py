"""``check_world``: hold any world against the ``World`` contract, as Gymnasium's ``check_env``
holds an environment against ``gymnasium.Env``.

    from doremi_bt.testing import check_world
    check_world(lambda: MyWorld(config))      # raises WorldConformanceError listing what broke
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from doremi_bt.errors import DoremiError
from doremi_bt.plan import Constraint
from doremi_bt.world import Disturbance, ImageObservation, World, require_world


class WorldConformanceError(DoremiError):
    """A world that breaks the contract; the message lists every broken rule."""


def _fingerprint(observation: Any) -> Any:
    """What two observations must share to count as the same world: the image when there is
    one, else the observation's fields."""
    if isinstance(observation, ImageObservation):
        return np.asarray(observation.rgb).tobytes()
    if dataclasses.is_dataclass(observation) and not isinstance(observation, type):
        return dataclasses.asdict(observation)
    return repr(observation)


def _trace(world: World, seed: int, steps: int) -> list[Any]:
    world.reset(np.random.default_rng(seed))
    trace = [_fingerprint(world.observe())]
    for _ in range(steps):
        world.step()
        trace.append(_fingerprint(world.observe()))
    trace.append(list(world.disturbances))
    return trace


def check_world(make_world: Callable[[], Any], *, seed: int = 0, steps: int = 5) -> list[str]:
    """Check the world ``make_world()`` builds; return the checks that passed.

    The rules: it has every member of ``World``; reset with the same seed gives the same
    observations and disturbances over ``steps`` control periods; observations carry the world's
    time, which starts at 0 and advances by ``control_dt_s`` a step; its disturbances are
    ``Disturbance`` records and its describable constraints ``Constraint``s; a step of a negative
    period is refused with the project's error; ``close`` can be called twice, and what fails
    after it fails with the project's error. The world is closed at the end.
    """
    problems: list[str] = []
    passed: list[str] = []

    def check(label: str, ok: bool, detail: str = "") -> None:
        (passed if ok else problems).append(label + ("" if ok or not detail else f": {detail}"))

    world = make_world()
    try:
        require_world(world)
    except DoremiError as error:
        raise WorldConformanceError(str(error)) from None
    try:
        _check_running(world, seed, steps, check)
    except DoremiError as error:
        problems.append(f"a contract call raised {error!r}")
    except Exception as error:  # the contract under test: only the project's errors may escape
        problems.append(f"raised {type(error).__name__}, not a doremi_bt error: {error!r}")
    _check_close(world, check)
    if problems:
        raise WorldConformanceError(
            f"{type(world).__name__} breaks the World contract: " + "; ".join(problems)
        )
    return passed


def _check_running(world: World, seed: int, steps: int, check: Callable[..., None]) -> None:
    dt = world.control_dt_s
    check("control_dt_s is a period in (0, 1] s", isinstance(dt, float) and 0 < dt <= 1.0, f"got {dt!r}")
    first, second = _trace(world, seed, steps), _trace(world, seed, steps)
    check("same seed gives the same observations and disturbances", first == second)
    world.reset(np.random.default_rng(seed))
    times = [world.observe().time_s]
    for _ in range(steps):
        world.step()
        times.append(world.observe().time_s)
    check("time starts at 0 after reset", math.isclose(times[0], 0.0, abs_tol=1e-9), f"got {times[0]!r}")
    advances = [b - a for a, b in itertools.pairwise(times)]
    check(
        "observation time advances by control_dt_s a step",
        all(math.isclose(a, dt, rel_tol=1e-6, abs_tol=1e-9) for a in advances),
        f"advances {advances} for control_dt_s={dt}",
    )
    check("observation time is the world's time", math.isclose(world.observe().time_s, world.time_s))
    bad = [d for d in world.disturbances if not isinstance(d, Disturbance)]
    check("disturbances are doremi_bt.world.Disturbance", not bad, f"got {bad[:3]}")
    described = list(world.describable_constraints())
    odd = [c for c in described if not isinstance(c, Constraint)]
    check("describable constraints are Constraints", not odd, f"got {odd[:3]}")
    try:
        world.step(-dt)
        check("a negative step is refused with a doremi_bt error", False, "it was accepted")
    except DoremiError:
        check("a negative step is refused with a doremi_bt error", True)


def _check_close(world: World, check: Callable[..., None]) -> None:
    try:
        world.close()
        world.close()
        check("close can be called twice", True)
    except Exception as error:
        check("close can be called twice", False, repr(error))
        return
    try:
        world.step()
        world.observe()
        check("after close, calls work or fail with a doremi_bt error", True)
    except DoremiError:
        check("after close, calls work or fail with a doremi_bt error", True)
    except Exception as error:
        check("after close, calls work or fail with a doremi_bt error", False, repr(error))
