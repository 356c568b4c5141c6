"""The detector protocol: answer a batch of constraint texts about one observation.

A detector returns one answer per constraint, in order: a probability that it holds (a float in
[0, 1], as a VLM scoring Yes against No gives) or a verdict (a bool, as an oracle gives).
``to_verdicts`` normalises both into ``Verdict``s, refusing anything else (a string, NaN, a
probability outside [0, 1]); numpy's scalars count as the numbers and bools they are.
``TimedDetector`` gives each call a time budget, so a detector that hangs ends the episode with
a ``DetectorError`` instead of stalling it. ``LaggedDetector`` states that answers arrive some sim
time after the frame they judge (a VLM at 1 Hz, a cloud model); the conditions wait for them.
"""

from __future__ import annotations

import math
import numbers
import queue
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from doremi_bt.errors import ConfigError, DetectorError, UnknownNameError
from doremi_bt.facts import FACT_FORMS, Fact, parse_fact
from doremi_bt.plan import Constraint

Answer = float | bool


@dataclass(frozen=True)
class Verdict:
    """Whether a constraint holds, with the detector's probability when it gave one.

    ``hedged`` marks a "No" too unsure to overturn a constraint already seen holding (a detector
    with a ``release`` probability below its threshold answered between the two): the conditions
    then keep the constraint holding, since a misread of a steady scene looks like that and a
    change of it rarely does (docs/detectors.md "Hedged answers")."""

    satisfied: bool
    probability: float | None = None
    hedged: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.satisfied, (bool, np.bool_)):
            raise DetectorError(
                f"Verdict(satisfied={self.satisfied!r}): satisfied must be a bool (True: the "
                f"constraint holds), got {type(self.satisfied).__name__}"
            )
        object.__setattr__(self, "satisfied", bool(self.satisfied))
        if self.probability is not None:
            probability = _probability(self.probability)
            if probability is None:
                raise DetectorError(
                    f"Verdict(probability={self.probability!r}): accepted: None or a probability in [0, 1]"
                )
            object.__setattr__(self, "probability", probability)
        if self.hedged and self.satisfied:
            raise DetectorError("Verdict(satisfied=True, hedged=True): only a No can be hedged")

    def __str__(self) -> str:
        word = "yes" if self.satisfied else "hedged no" if self.hedged else "no"
        return word if self.probability is None else f"{word} (p={self.probability:.2f})"


@runtime_checkable
class Detector(Protocol):
    """Judges constraints on an observation (an image, a simulator state, ...).

    A detector may also carry ``confirmations`` (an int, default 1): how many consecutive "No"
    answers a constraint condition needs before it calls a violation; and ``latency_s`` (a float,
    default 0): how much sim time passes between the frame it is asked about and its answer.
    """

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> Sequence[Answer | Verdict]: ...


def _probability(value: Any) -> float | None:
    """``value`` as a float in [0, 1] (numpy scalars included), or ``None`` when it is not one."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    number = float(value)
    return number if 0.0 <= number <= 1.0 else None  # NaN fails both comparisons


def to_verdicts(
    answers: Sequence[Answer | Verdict], constraints: Sequence[Constraint], threshold: float = 0.5
) -> list[Verdict]:
    """Normalise a detector's answers, rejecting a wrong count or a value that is not an answer."""
    if isinstance(answers, np.ndarray) and answers.ndim == 1:
        answers = list(answers)
    if isinstance(answers, (str, bytes)) or not isinstance(answers, Sequence):
        raise DetectorError(
            f"detector returned {type(answers).__name__}; expected a sequence of one probability "
            f"(float in [0, 1]) or verdict (bool) per constraint"
        )
    if len(answers) != len(constraints):
        raise DetectorError(
            f"detector answered {len(answers)} time(s) for {len(constraints)} constraint(s) "
            f"{[c.text for c in constraints]}; expected one answer per constraint"
        )
    verdicts = []
    for answer, constraint in zip(answers, constraints, strict=True):
        if isinstance(answer, Verdict):
            verdicts.append(answer)
        elif isinstance(answer, (bool, np.bool_)):
            verdicts.append(Verdict(bool(answer)))
        elif (probability := _probability(answer)) is not None:
            verdicts.append(Verdict(probability >= threshold, probability))
        else:
            raise DetectorError(
                f"detector answered {answer!r} ({type(answer).__name__}) for {constraint.text!r}; "
                f"expected a probability in [0, 1], a bool or a Verdict"
            )
    return verdicts


def ask_detector(
    detector: Detector,
    observation: Any,
    constraints: Sequence[Constraint],
    purpose: str,
    now_s: float,
) -> list[Verdict]:
    """One detector call on an observation; whatever goes wrong becomes a ``DetectorError`` that
    names the detector, what it was asked for, and when."""
    try:
        return to_verdicts(detector.detect(observation, constraints), constraints)
    except DetectorError as error:
        raise DetectorError(
            f"detector {detector_name(detector)}: {error} (while checking {purpose!r} at t={now_s:.2f} s)"
        ) from error
    except Exception as error:  # any detector bug becomes a clear, attributable error
        raise DetectorError(
            f"detector {detector_name(detector)} raised {error!r} while checking {purpose!r} "
            f"at t={now_s:.2f} s on {[c.text for c in constraints]}"
        ) from error


def detector_name(detector: Any) -> str:
    """The detector's class name, looking through wrappers (``TimedDetector``, ``LaggedDetector``)."""
    while isinstance(detector, DetectorWrapper):
        detector = detector.inner
    return type(detector).__name__


class DetectorWrapper:
    """Base of detectors that wrap another (``inner``): its confirmations pass through, and its
    name is the inner one's (``detector_name``)."""

    def __init__(self, inner: Detector) -> None:
        self.inner: Detector = inner

    @property
    def confirmations(self) -> Any:
        return getattr(self.inner, "confirmations", 1)

    def confirmations_for(self, constraint: Constraint) -> int:
        return detector_confirmations(self.inner, constraint)


class TimedDetector(DetectorWrapper):
    """Gives every ``detect`` call of ``inner`` a budget of ``timeout_s`` wall-clock seconds.

    The call runs in one worker thread (a daemon, the same thread every time, so a model's
    thread-bound state stays put); a call that overruns raises a ``DetectorError`` naming the
    budget, and every later call is refused at once, since the worker is still stuck. Python
    cannot stop a thread: the hung call goes on in the background until the process exits.
    """

    def __init__(self, inner: Detector, timeout_s: float) -> None:
        if isinstance(timeout_s, bool) or not isinstance(timeout_s, numbers.Real):
            raise ConfigError(f"detector timeout must be a number of seconds > 0, got {timeout_s!r}")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ConfigError(f"detector timeout must be a finite number of seconds > 0, got {timeout_s!r}")
        super().__init__(inner)
        self.timeout_s: float = float(timeout_s)
        self._requests: queue.Queue[tuple[Any, Sequence[Constraint]]] = queue.Queue()
        self._replies: queue.Queue[tuple[bool, Any]] = queue.Queue()
        self._worker: threading.Thread | None = None
        self._stuck: bool = False

    @property
    def latency_s(self) -> Any:
        return getattr(self.inner, "latency_s", 0.0)

    def _serve(self) -> None:
        while True:
            observation, constraints = self._requests.get()
            try:
                self._replies.put((True, self.inner.detect(observation, constraints)))
            except BaseException as error:  # handed to the caller's thread, which raises it
                self._replies.put((False, error))

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> Any:
        name = detector_name(self.inner)
        if self._stuck:
            raise DetectorError(
                f"detector {name} is still busy with a call that overran its {self.timeout_s:g} s budget"
            )
        if self._worker is None:
            self._worker = threading.Thread(target=self._serve, name=f"detector-{name}", daemon=True)
            self._worker.start()
        self._requests.put((observation, constraints))
        try:
            ok, value = self._replies.get(timeout=self.timeout_s)
        except queue.Empty:
            self._stuck = True
            raise DetectorError(
                f"detector {name} did not answer within its {self.timeout_s:g} s budget "
                f"(--detector-timeout); accepted: an answer per call within the budget"
            ) from None
        if not ok:
            raise value
        return value

    def __repr__(self) -> str:
        return f"TimedDetector({self.inner!r}, timeout_s={self.timeout_s:g})"


class RecordingDetector(DetectorWrapper):
    """``inner``, with every query also handed to ``keep(observation, constraint texts)`` first
    (the scene sets keep the frames the loop asks about); the answers are ``inner``'s."""

    def __init__(self, inner: Detector, keep: Callable[[Any, list[str]], None]) -> None:
        super().__init__(inner)
        self.keep = keep

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> Any:
        self.keep(observation, [c.text for c in constraints])
        return self.inner.detect(observation, constraints)


class LaggedDetector(DetectorWrapper):
    """``inner``, whose answers about a frame arrive ``latency_s`` of sim time after that frame.

    The answers are computed on the frame asked about (what a slow model would say of it); the
    run context hands them to the tree only ``latency_s`` later (``RunContext.latency_s``), so a
    condition acts on a verdict that is that old, and a step-end check waits for it.
    """

    def __init__(self, inner: Detector, latency_s: float) -> None:
        if isinstance(latency_s, bool) or not isinstance(latency_s, numbers.Real):
            raise ConfigError(f"detector latency must be a number of seconds >= 0, got {latency_s!r}")
        if not (math.isfinite(latency_s) and latency_s >= 0):
            raise ConfigError(f"detector latency must be a finite number of seconds >= 0, got {latency_s!r}")
        super().__init__(inner)
        self.latency_s: float = float(latency_s)

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> Any:
        return self.inner.detect(observation, constraints)

    def __repr__(self) -> str:
        return f"LaggedDetector({self.inner!r}, latency_s={self.latency_s:g})"


def detector_latency(detector: Detector) -> float:
    """[s] of sim time between the frame a detector is asked about and its answer (default 0)."""
    latency = getattr(detector, "latency_s", 0.0)
    if isinstance(latency, np.floating | np.integer):
        latency = float(latency)
    if (
        isinstance(latency, bool)
        or not isinstance(latency, int | float)
        or not (math.isfinite(latency) and latency >= 0)
    ):
        raise DetectorError(
            f"detector {type(detector).__name__} states latency_s={latency!r}; accepted: a finite number "
            f"of seconds >= 0"
        )
    return float(latency)


def detector_confirmations(detector: Detector, constraint: Constraint | None = None) -> int:
    """The consecutive "No" answers a detector asks for before a violation counts (default 1);
    for ``constraint``, its ``confirmations_for(constraint)`` where it has one (a fused detector:
    the suction cup needs one answer where the VLM beside it needs three)."""
    per_constraint = getattr(detector, "confirmations_for", None)
    asked = per_constraint(constraint) if constraint is not None and callable(per_constraint) else None
    if asked is None:
        asked = getattr(detector, "confirmations", 1)
    if isinstance(asked, np.integer):
        asked = int(asked)
    if not (isinstance(asked, int) and not isinstance(asked, bool) and asked >= 1):
        raise DetectorError(
            f"detector {type(detector).__name__} asks for confirmations={asked!r}; accepted: an integer >= 1"
        )
    return asked


# The paper's VLM confusion counts (appendix): (task, phase) -> (tp, fn, fp, tn), where
# "positive" means the constraint is satisfied and the detector said Yes.
PAPER_CONFUSION = {
    ("obstacle", "before_finetune"): (120, 5, 0, 14),
    ("move_box", "before_finetune"): (140, 0, 6, 22),
    ("prepare_food", "before_finetune"): (78, 27, 8, 25),
    ("obstacle", "after_finetune"): (121, 4, 0, 14),
    ("move_box", "after_finetune"): (140, 0, 2, 26),
    ("prepare_food", "after_finetune"): (99, 6, 1, 32),
}


@dataclass(frozen=True)
class ConfusionRates:
    """How often a detector says Yes: ``tpr`` when the constraint holds, ``fpr`` when it does not."""

    tpr: float = 1.0
    fpr: float = 0.0

    def __post_init__(self) -> None:
        for name, value in (("tpr", self.tpr), ("fpr", self.fpr)):
            if not 0.0 <= value <= 1.0:
                raise DetectorError(f"confusion rate {name} must be in [0, 1], got {value!r}")

    @classmethod
    def from_counts(cls, tp: int, fn: int, fp: int, tn: int) -> ConfusionRates:
        return cls(tp / (tp + fn), fp / (fp + tn))

    @classmethod
    def parse(cls, spec: str) -> ConfusionRates:
        """``"tpr=0.95,fpr=0.05"`` or a row of the paper's table: ``"prepare_food/before_finetune"``."""
        text = spec.strip()
        if "/" in text:
            task, _, phase = text.partition("/")
            if (task, phase) not in PAPER_CONFUSION:
                known = ", ".join(f"{t}/{p}" for t, p in PAPER_CONFUSION)
                raise DetectorError(f"no confusion counts for {text!r}; known: {known}")
            return cls.from_counts(*PAPER_CONFUSION[(task, phase)])
        values: dict[str, float] = {}
        for part in text.split(","):
            key, sep, value = part.partition("=")
            if not sep or key.strip() not in ("tpr", "fpr"):
                raise DetectorError(
                    f"confusion spec {spec!r} must look like 'tpr=0.95,fpr=0.05' or 'TASK/PHASE'"
                )
            try:
                values[key.strip()] = float(value)
            except ValueError:
                raise DetectorError(f"confusion rate {part!r} is not a number") from None
        return cls(**values)


class NoisyDetector:
    """Wraps a detector (an oracle) with a confusion model drawn from the episode's generator."""

    def __init__(self, inner: Detector, rates: ConfusionRates, rng: Any) -> None:
        self.inner = inner
        self.rates = rates
        self.rng = rng

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> list[Verdict]:
        truths = to_verdicts(self.inner.detect(observation, constraints), constraints)
        draws = self.rng.random(len(truths))
        return [
            Verdict(bool(draw < (self.rates.tpr if truth.satisfied else self.rates.fpr)))
            for truth, draw in zip(truths, draws, strict=True)
        ]

    def __repr__(self) -> str:
        return f"NoisyDetector({self.inner!r}, tpr={self.rates.tpr:.3f}, fpr={self.rates.fpr:.3f})"


class FactOracle:
    """Base of ground-truth detectors: each constraint is read as a ``Fact`` and judged on the
    observed state by ``judge``. A sentence outside the fact grammar, or naming something the
    world does not have, is an error, never a silent Yes."""

    def state_of(self, observation: Any) -> Any:
        """What ``judge`` reads, from the observation (reject the wrong kind here)."""
        return observation

    def judge(self, state: Any, fact: Fact) -> bool:
        raise NotImplementedError

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> list[bool]:
        state = self.state_of(observation)
        answers = []
        for constraint in constraints:
            fact = parse_fact(constraint.text)
            if fact is None:
                raise DetectorError(
                    f"{type(self).__name__} cannot read {constraint.text!r}; "
                    f"accepted forms: {', '.join(FACT_FORMS)}"
                )
            try:
                answers.append(self.judge(state, fact))
            except UnknownNameError as error:
                raise DetectorError(f"constraint {constraint.text!r} names {error}") from None
        return answers

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
