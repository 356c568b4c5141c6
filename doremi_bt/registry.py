"""Name registries, the Gymnasium way: ``STRATEGIES.register("doremi", "trees.doremi:DoReMi")``
stores an entry point that is imported only when first used. Registries also read the
``doremi_bt.<kind>`` entry-point group of installed packages, so a user's own package adds
strategies, tasks, detectors or planners without touching this repository.

Skills join existing tasks the same way: the ``doremi_bt.skills`` group maps a task name to a
``SkillRegistry`` (or a leaf class, or a list of them) that the task's ``skills`` merge (see
``installed_skills``; ``SKILLS.register("stack", PUSH_SKILLS)`` does it in-process)."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

from doremi_bt.errors import DoremiError, UnknownNameError

T = TypeVar("T")


def load_entry_point(spec: str) -> Any:
    """Import ``"package.module:attribute"``."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise DoremiError(f"entry point {spec!r} must look like 'package.module:attribute'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise DoremiError(f"entry point {spec!r} cannot be loaded: {error}") from error
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise DoremiError(f"entry point {spec!r}: module {module_name!r} has no {attribute!r}") from None


class Registry(Generic[T]):
    """Named factories of one kind, loaded lazily."""

    def __init__(self, kind: str, singular: str) -> None:
        self.kind = kind
        self.singular = singular
        self._specs: dict[str, str | T] = {}
        self._loaded: dict[str, T] = {}
        self._read_entry_points = False

    def register(self, name: str, entry_point: str | T) -> None:
        self._specs[name] = entry_point
        self._loaded.pop(name, None)

    def _discover(self) -> None:
        if self._read_entry_points:
            return
        self._read_entry_points = True
        for point in entry_points(group=f"doremi_bt.{self.kind}"):
            self._specs.setdefault(point.name, point.value)

    def names(self) -> list[str]:
        self._discover()
        return sorted(self._specs)

    def get(self, name: str, built_in: tuple[str, ...] = ()) -> T:
        """The entry called ``name``; an unknown one is an error listing the known names, those the
        caller handles itself (``built_in``: "oracle", "rule") first."""
        self._discover()
        if name in self._loaded:
            return self._loaded[name]
        if name not in self._specs:
            known = ", ".join([*built_in, *self.names()]) or "(none registered)"
            raise UnknownNameError(f"unknown {self.singular} {name!r}; known: {known}")
        spec = self._specs[name]
        value: T = load_entry_point(spec) if isinstance(spec, str) else spec
        self._loaded[name] = value
        return value

    def __contains__(self, name: object) -> bool:
        return name in self.names()

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self.names())})"


STRATEGIES: Registry[Any] = Registry("strategies", "strategy")
TASKS: Registry[Any] = Registry("tasks", "task")
DETECTORS: Registry[Any] = Registry("detectors", "detector")
PLANNERS: Registry[Any] = Registry("planners", "planner")
BENCHMARKS: Registry[Any] = Registry("benchmarks", "benchmark")
SCENE_SETS: Registry[Any] = Registry("scene_sets", "scene-set generator")


class SkillSets:
    """Skills added to tasks by name: the ``doremi_bt.skills`` entry-point group (entry name = a
    task name such as ``stack``, value = ``"package.module:REGISTRY"``) plus in-process
    ``register(task, skills)`` calls. Several packages may add to one task."""

    group = "doremi_bt.skills"

    def __init__(self) -> None:
        self._added: dict[str, list[Any]] = {}
        self._installed: dict[str, list[Any]] = {}  # the entry points, read once per task

    def register(self, task: str, skills: Any) -> None:
        """Add ``skills`` (a SkillRegistry, a leaf class or a list of them) to task ``task``."""
        self._added.setdefault(task, []).append(skills)

    def unregister(self, task: str) -> None:
        """Forget the in-process additions to ``task`` (installed entry points stay)."""
        self._added.pop(task, None)

    def for_task(self, task: str) -> list[Any]:
        """Everything added to ``task``: installed entry points first (by name), then ``register``."""
        if task not in self._installed:
            # Scanning the installed distributions costs milliseconds, and every episode asks.
            points = sorted(entry_points(group=self.group, name=task), key=lambda point: point.value)
            self._installed[task] = [load_entry_point(point.value) for point in points]
        return list(self._installed[task]) + list(self._added.get(task, ()))

    def __repr__(self) -> str:
        return f"SkillSets({self.group!r})"


SKILLS = SkillSets()
