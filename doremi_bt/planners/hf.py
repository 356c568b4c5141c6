"""``HFPlanner``: a local transformers causal LM plans the way the paper runs Vicuna-13B.

Each admissible next step (every skill template filled with the scene's names, and Done) is
scored by its log-likelihood after the few-shot prompt, in batches; the most likely one is taken;
then the constraints are generated greedily after ``[Constraint:`` until ``]`` and parsed with the
plan parser. A generation that does not parse is re-asked with a note that lists the accepted
form, up to ``max_reprompts`` times, and then fails with a ``PlannerError`` quoting it.

    doremi-bt run stack --planner hf:/models/vicuna-13b-v1.5
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError, PlannerError
from doremi_bt.plan import ActionTemplate, Feedback, Step
from doremi_bt.planner import ExecutedStep
from doremi_bt.planners.admissible import AdmissibleStep, admissible_steps
from doremi_bt.planners.grounding import Grounder, GroundingConfig, ground_with_reprompts
from doremi_bt.planners.prompt import PromptTemplate

CONSTRAINT_OPENING = " [Constraint:"
_STOPS = ("]", "\n")


@dataclass(frozen=True)
class HFPlannerConfig:
    """How the model is asked. ``length_normalised`` scores by mean instead of summed token
    log-likelihood (the paper takes the most probable step, i.e. the sum)."""

    batch_size: int = 16  # continuations scored per forward pass
    max_constraint_tokens: int = 64
    length_normalised: bool = False
    device: str | None = None  # None: "cuda" when available, else "cpu"
    max_reprompts: int = 2

    def __post_init__(self) -> None:
        if not (isinstance(self.batch_size, int) and self.batch_size >= 1):
            raise ConfigError(f"batch_size must be an integer >= 1, got {self.batch_size!r}")
        if not (isinstance(self.max_constraint_tokens, int) and self.max_constraint_tokens >= 1):
            raise ConfigError(
                f"max_constraint_tokens must be an integer >= 1, got {self.max_constraint_tokens!r}"
            )
        if not (isinstance(self.max_reprompts, int) and self.max_reprompts >= 0):
            raise ConfigError(f"max_reprompts must be an integer >= 0, got {self.max_reprompts!r}")


@dataclass(frozen=True)
class StepChoice:
    """One ask of the model: the scores of every admissible phrase, the choice and its timings."""

    prompt: str
    phrases: tuple[str, ...]
    log_likelihoods: tuple[float, ...]  # [nats], summed (or mean) over the phrase's tokens
    chosen: str
    generated: str | None  # the text after "[Constraint:", None for Done
    scoring_s: float
    generation_s: float


class HFPlanner:
    """Plans with a local causal LM: log-likelihood scoring of admissible steps, then greedy
    constraint generation. ``traces`` keeps a ``StepChoice`` per ask."""

    def __init__(
        self,
        model: Any,
        tokenizer: Any,
        prompt: PromptTemplate,
        admissible: Sequence[AdmissibleStep],
        actions: Sequence[ActionTemplate],
        config: HFPlannerConfig | None = None,
        name: str = "model",
    ) -> None:
        self.model = model
        self.tokenizer = tokenizer
        self.prompt = prompt
        self.admissible = tuple(admissible)
        self.actions = tuple(actions)
        self.config = config or HFPlannerConfig()
        self.name = name
        self.grounder = Grounder(
            self.admissible,
            self.actions,
            embedder=_NoEmbedder(),
            config=GroundingConfig(max_reprompts=self.config.max_reprompts),
        )
        self.traces: list[StepChoice] = []

    @classmethod
    def from_folder(cls, folder: str | Path, task: Any, config: HFPlannerConfig | None = None) -> HFPlanner:
        """Load ``folder`` (written by ``save_pretrained``: config.json, tokenizer, weights) for ``task``."""
        config = config or HFPlannerConfig()
        model, tokenizer = load_causal_lm(folder, config.device)
        actions = task.skills.actions()
        prompt = PromptTemplate.for_task(getattr(task, "name", "") or type(task).__name__.lower())
        return cls(
            model, tokenizer, prompt, admissible_steps(task, actions), actions, config, Path(folder).name
        )

    # -- the planner protocol ----------------------------------------------------------------------
    def next_step(
        self, task: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        def ask(note: str | None) -> str:
            # No {scene} here: the admissible steps are scored one by one, so listing them in the
            # prompt would only lengthen a small local model's context.
            text = self.prompt.render(task, history, feedback, self.actions, note)
            choice = self.choose(text)
            return f"({len(history) + 1}) {choice.chosen}" + (
                "." if choice.generated is None else f",{CONSTRAINT_OPENING}{choice.generated}"
            )

        return ground_with_reprompts(ask, self.grounder).step

    # -- scoring and generation ------------------------------------------------------------------
    def choose(self, prompt: str) -> StepChoice:
        """Score every admissible step after ``prompt``, take the best, generate its constraints."""
        started = time.perf_counter()
        scores = self.log_likelihoods(prompt, [a.continuation() for a in self.admissible])
        best = self.admissible[int(np.argmax(scores))]
        scored = time.perf_counter()
        generated = None if best.done else self.generate(prompt + best.continuation() + CONSTRAINT_OPENING)
        choice = StepChoice(
            prompt,
            tuple(a.phrase for a in self.admissible),
            tuple(float(s) for s in scores),
            best.phrase,
            generated,
            scored - started,
            time.perf_counter() - scored,
        )
        self.traces.append(choice)
        return choice

    def log_likelihoods(self, prompt: str, continuations: Sequence[str]) -> np.ndarray:
        """log P(continuation | prompt) for each continuation [nats]: summed over its tokens, or
        their mean when ``length_normalised``."""
        import torch

        context = self._encode(prompt, special=True)
        if not context:
            raise PlannerError("the prompt encodes to no tokens; a continuation needs a context to score")
        rows = [context + self._continuation_ids(prompt, context, text) for text in continuations]
        self._check_length(max(len(r) for r in rows))
        scores = np.empty(len(rows))
        pad = self._pad_id()
        for first in range(0, len(rows), self.config.batch_size):
            chunk = rows[first : first + self.config.batch_size]
            width = max(len(r) for r in chunk)
            ids = torch.full((len(chunk), width), pad, dtype=torch.long)
            mask = torch.zeros((len(chunk), width), dtype=torch.long)
            for i, row in enumerate(chunk):
                ids[i, : len(row)] = torch.tensor(row)
                mask[i, : len(row)] = 1
            # Only positions from the context's last token on predict continuation tokens.
            keep = width - len(context) + 1
            with torch.inference_mode():
                logits = self.model(
                    input_ids=ids.to(self.model.device),
                    attention_mask=mask.to(self.model.device),
                    logits_to_keep=keep,
                ).logits
            log_probs = torch.log_softmax(logits.float(), dim=-1).cpu()
            for i, row in enumerate(chunk):
                targets = torch.tensor(row[len(context) :])
                picked = log_probs[i, : len(targets)].gather(1, targets[:, None])[:, 0]
                total = float(picked.sum())
                scores[first + i] = total / len(targets) if self.config.length_normalised else total
        return scores

    def generate(self, prefix: str) -> str:
        """Greedy continuation of ``prefix`` up to and including the first ']' (or a newline)."""
        import torch
        from transformers import GenerationConfig

        ids = self._encode(prefix, special=True)
        self._check_length(len(ids) + self.config.max_constraint_tokens)
        settings = GenerationConfig(  # type: ignore[no-untyped-call]
            do_sample=False,
            max_new_tokens=self.config.max_constraint_tokens,
            stop_strings=list(_STOPS),
            pad_token_id=self._pad_id(),
            eos_token_id=self.tokenizer.eos_token_id,
        )
        inputs = torch.tensor([ids], device=self.model.device)
        with torch.inference_mode():
            output = self.model.generate(
                input_ids=inputs,
                attention_mask=torch.ones_like(inputs),
                generation_config=settings,
                tokenizer=self.tokenizer,
            )
        text: str = self.tokenizer.decode(output[0, len(ids) :].tolist(), skip_special_tokens=True)
        ends = [i for i in (text.find(stop) for stop in _STOPS) if i >= 0]
        if not ends:
            return text
        end = min(ends)
        return text[: end + 1] if text[end] == "]" else text[:end]

    # -- internals ------------------------------------------------------------------------------
    def _encode(self, text: str, special: bool) -> list[int]:
        return list(self.tokenizer(text, add_special_tokens=special)["input_ids"])

    def _continuation_ids(self, prompt: str, context: list[int], text: str) -> list[int]:
        # Tokenise the whole text so a token that spans the boundary is scored as the tokenizer
        # would write it; fall back to the continuation alone when the context's tokens change.
        whole = self._encode(prompt + text, special=True)
        if whole[: len(context)] == context and len(whole) > len(context):
            return whole[len(context) :]
        alone = self._encode(text, special=False)
        if not alone:
            raise PlannerError(f"the continuation {text!r} encodes to no tokens")
        return alone

    def _pad_id(self) -> int:
        for candidate in (self.tokenizer.pad_token_id, self.tokenizer.eos_token_id):
            if candidate is not None:
                return int(candidate)
        return 0

    def _check_length(self, tokens: int) -> None:
        config = self.model.config
        limit = getattr(config, "max_position_embeddings", None) or getattr(config, "n_positions", None)
        if limit is not None and tokens > limit:
            raise PlannerError(
                f"the prompt needs {tokens} tokens but model {self.name!r} takes at most {limit}; "
                f"shorten the prompt file {self.prompt.source} or use a model with a longer context"
            )

    def __repr__(self) -> str:
        steps = len(self.admissible)
        return f"HFPlanner({self.name!r}, {steps} admissible steps, prompt={self.prompt.source!r})"


class _NoEmbedder:
    """The HF planner grounds only its own exact phrases; similarity is never needed."""

    def encode(self, texts: Sequence[str]) -> np.ndarray:
        raise PlannerError(f"HFPlanner chose a phrase outside its admissible steps: {list(texts)}")


def load_causal_lm(folder: str | Path, device: str | None = None) -> tuple[Any, Any]:
    """Model and tokenizer from a local folder; never downloads."""
    path = Path(folder).expanduser()
    if not str(folder).strip():
        raise ConfigError("the hf planner needs a model folder: --planner hf:/path/to/model")
    if not path.is_dir():
        raise ConfigError(
            f"model folder {str(path)!r} not found; --planner hf:DIR takes a local folder written by "
            f"save_pretrained (config.json, tokenizer files, weights)"
        )
    if not (path / "config.json").is_file():
        raise ConfigError(
            f"{str(path)!r} holds no config.json, so it is not a transformers model folder; found: "
            f"{', '.join(sorted(p.name for p in path.iterdir())[:10]) or '(empty)'}"
        )
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    chosen = device or ("cuda" if torch.cuda.is_available() else "cpu")
    try:
        tokenizer: Any = AutoTokenizer.from_pretrained(path, local_files_only=True)
        model: Any = AutoModelForCausalLM.from_pretrained(path, local_files_only=True, dtype="auto")
    except (OSError, ValueError, KeyError) as error:
        raise ConfigError(f"cannot load a causal LM and tokenizer from {str(path)!r}: {error}") from error
    return model.to(chosen).eval(), tokenizer


def make_hf_planner(argument: str, *, task: Any, model: str | None = None, rng: Any = None) -> HFPlanner:
    """``--planner hf:DIR``; ``--model`` names a subfolder of DIR when given. Decoding is greedy,
    so ``rng`` (the episode's planner stream) is not drawn from."""
    if not argument.strip():
        raise ConfigError("the hf planner needs a model folder: --planner hf:/path/to/model")
    folder = Path(argument).expanduser()
    if model:
        folder = folder / model
    return HFPlanner.from_folder(folder, task)
