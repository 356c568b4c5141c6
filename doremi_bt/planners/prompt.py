"""Few-shot prompts in the paper's format, read from editable text files (one per task).

A prompt file holds the preamble and examples, then ``Task: {task}.`` and ``{history}``, and may
hold ``{scene}``: the objects in the scene and the admissible steps (``scene_text``). Lines
that start with ``#`` are comments. ``{history}`` becomes the numbered steps so far, each with its
detector feedback, then the open line ``(n)`` that the model completes. Files are looked up in
``$DOREMI_PROMPTS`` (a folder of the user's own files) first, then in the bundled ``prompts/``;
a task named ``symbolic-stack`` uses ``stack.txt`` unless ``symbolic-stack.txt`` exists.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from doremi_bt.errors import ConfigError
from doremi_bt.plan import STANDARD_ACTIONS, ActionTemplate, Feedback
from doremi_bt.planner import ExecutedStep, render_history

BUNDLED_DIR = Path(__file__).resolve().parent / "prompts"
PROMPTS_ENV = "DOREMI_PROMPTS"
PLACEHOLDERS = ("{task}", "{history}")
OPTIONAL_PLACEHOLDERS = ("{scene}",)
_PLACEHOLDER = re.compile("|".join(re.escape(p) for p in (*PLACEHOLDERS, *OPTIONAL_PLACEHOLDERS)))
MAX_LISTED_STEPS = 60  # a scene with more admissible steps lists these and says how many more
# For chat models: what the reply must look like, so a model need not guess it from the examples.
SYSTEM_MESSAGE = (
    "You plan a robot's next step. Reply with exactly one line in the format of the examples: "
    "the step's number, an action from the admissible steps, then [Constraint: ...] with the facts "
    "that must hold while it runs, and a comma; or the number and Done. when the task is complete. "
    "Write nothing else."
)


def scene_text(objects: Sequence[str], steps: Sequence[str]) -> str:
    """What ``{scene}`` becomes: the scene's names and the steps the robot can take."""
    listed = list(steps[:MAX_LISTED_STEPS])
    more = len(steps) - len(listed)
    lines = [f"Objects in the scene: {', '.join(objects)}."] if objects else []
    if listed:
        lines.append(
            "Steps the robot can take: " + "; ".join(listed) + (f"; and {more} more." if more else ".")
        )
    return "\n".join(lines)


def prompt_dirs() -> tuple[Path, ...]:
    user = os.environ.get(PROMPTS_ENV)
    return (Path(user), BUNDLED_DIR) if user else (BUNDLED_DIR,)


def available_prompts() -> list[str]:
    return sorted({path.stem for folder in prompt_dirs() if folder.is_dir() for path in folder.glob("*.txt")})


def find_prompt_file(task_name: str) -> Path:
    """The prompt file for a task: its own name first, else the longest name it ends with."""
    for folder in prompt_dirs():
        exact = folder / f"{task_name}.txt"
        if exact.is_file():
            return exact
    suffixes = sorted((n for n in available_prompts() if task_name.endswith(f"-{n}")), key=len, reverse=True)
    for name in suffixes:
        for folder in prompt_dirs():
            if (folder / f"{name}.txt").is_file():
                return folder / f"{name}.txt"
    raise ConfigError(
        f"no prompt file for task {task_name!r}; available: {', '.join(available_prompts())} "
        f"(searched {', '.join(str(d) for d in prompt_dirs())}; set ${PROMPTS_ENV} to a folder "
        f"holding {task_name}.txt to add one)"
    )


@dataclass(frozen=True)
class PromptTemplate:
    """A few-shot prompt with ``{task}`` and ``{history}`` placeholders; ``source`` names its file."""

    text: str
    source: str = "(inline)"

    def __post_init__(self) -> None:
        missing = [p for p in PLACEHOLDERS if self.text.count(p) != 1]
        missing += [p for p in OPTIONAL_PLACEHOLDERS if self.text.count(p) > 1]
        if missing:
            raise ConfigError(
                f"prompt {self.source} must hold each of {', '.join(PLACEHOLDERS)} exactly once; "
                f"check {', '.join(missing)}"
            )
        if not self.text.rstrip().endswith("{history}"):
            raise ConfigError(f"prompt {self.source} must end with {{history}}, where the model continues")

    @classmethod
    def from_file(cls, path: str | Path) -> PromptTemplate:
        file = Path(path)
        if not file.is_file():
            raise ConfigError(
                f"prompt file {str(file)!r} not found; available: {', '.join(available_prompts())}"
            )
        lines = file.read_text(encoding="utf-8").splitlines()
        return cls("\n".join(line for line in lines if not line.lstrip().startswith("#")).strip(), str(file))

    @classmethod
    def for_task(cls, task_name: str) -> PromptTemplate:
        return cls.from_file(find_prompt_file(task_name))

    def render(
        self,
        task: str,
        history: Sequence[ExecutedStep],
        feedback: Sequence[Feedback] = (),
        actions: Sequence[ActionTemplate] = STANDARD_ACTIONS,
        note: str | None = None,
        scene: str = "",
    ) -> str:
        """The prompt for step ``len(history) + 1``, ending with the open line ``(n)``.

        Feedback already attached to a history step is not repeated; other feedback (e.g. a scene
        description before the first step) gets a line of its own. ``note`` (a re-prompt's hint)
        goes just before the open line.
        """
        lines = [render_history(history, actions)] if history else []
        shown = {item for entry in history for item in entry.feedback}
        pending = [item for item in feedback if item not in shown]
        if pending:
            lines.append(", ".join(item.render() for item in pending) + ",")
        if note:
            lines.append(note)
        lines.append(f"({len(history) + 1})")
        values = {"{task}": task.strip().rstrip("."), "{history}": "\n".join(lines), "{scene}": scene}
        # One pass, so a placeholder inside the instruction or history is left as it is.
        text = _PLACEHOLDER.sub(lambda found: values[found.group(0)], self.text)
        return re.sub(r"\n{3,}", "\n\n", text)  # an empty {scene} leaves no gap
