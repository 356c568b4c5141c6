"""The command line's input checks: one-line usage errors, output folders that can be written,
UTF-8 input files, planner options that would be ignored, and a stdout kept for JSON alone."""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import NoReturn

from doremi_bt.errors import ConfigError
from doremi_bt.runner import split_spec

EXIT_BAD_INPUT = 2
# Planners that take no model, and no argument after "NAME:".
MODEL_LESS_PLANNERS = ("rule", "script")


def package_version() -> str:
    for name in ("doremi-bt", "doremi_bt"):
        try:
            return version(name)
        except PackageNotFoundError:
            continue
    return "unknown (not installed)"


class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (the usage itself stays in --help)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see: {self.prog} --help)\n")


def one_line(text: str) -> str:
    return " | ".join(part.strip() for part in str(text).splitlines() if part.strip())


def fail(message: str) -> NoReturn:
    raise ConfigError(message)


def positive_seconds(flag: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        fail(f"{flag} {value!r}: accepted: a finite number of seconds > 0")


def non_negative_seconds(flag: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value >= 0):
        fail(f"{flag} {value!r}: accepted: a finite number of seconds >= 0")


def folder(text: str, flag: str) -> Path:
    """The output folder ``text``, made now and known to be writable, or a clear error."""
    if not text.strip():
        fail(f"{flag} is empty; accepted: a folder path, e.g. {flag} out ('.' for the current folder)")
    path = Path(text)
    if path.exists() and not path.is_dir():
        fail(f"{flag} {text!r} is a file, not a folder; accepted: a folder that exists or can be made")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        fail(f"{flag} {text!r} cannot be written ({error.strerror or error}); accepted: a writable folder")
    return path


def utf8_file(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        fail(f"{what} {str(path)!r} is not UTF-8 text (byte {error.start}: {error.reason}); accepted: UTF-8")
    except OSError as error:
        fail(f"{what} {str(path)!r} cannot be read: {error.strerror or error}")


def check_planner(spec: str, model: str | None) -> None:
    """Refuse what a planner would silently ignore: a model or an argument it does not take."""
    name, argument = split_spec(spec)
    if name in MODEL_LESS_PLANNERS and model is not None:
        fail(
            f"--model {model!r} is not used by --planner {name}; accepted: --model with a planner that "
            f"serves several models (openai:URL, hf:DIR)"
        )
    if name == "rule" and argument:
        fail(f"--planner rule takes no argument, got {spec!r}; accepted: rule, script:PLAN.txt, NAME[:ARG]")
    if name == "script" and Path(argument).is_file():
        utf8_file(Path(argument), "plan script")


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Everything written to stdout, by Python or by C libraries (pybullet), goes to stderr."""
    sys.stdout.flush()
    saved: int | None = None
    try:
        saved = os.dup(1)
        os.dup2(2, 1)
    except OSError:
        saved = None
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)  # C stdio buffers, before fd 1 is stdout again
        if saved is not None:
            os.dup2(saved, 1)
            os.close(saved)
