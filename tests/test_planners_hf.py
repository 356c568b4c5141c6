"""The transformers planner on tiny causal LMs built here (no downloads): a random-weight GPT-2
whose choices must equal log-likelihood argmaxes computed independently, and one trained for a
second on the rule planner's plan, which must reproduce that plan, constraints and all, through
the same ``from_pretrained`` path a real model folder takes."""

from __future__ import annotations

import contextlib
import json
import os

import numpy as np
import pytest
import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

from doremi_bt import cli
from doremi_bt.errors import ConfigError, PlannerError
from doremi_bt.plan import Feedback, Step, render_step
from doremi_bt.planner import ExecutedStep
from doremi_bt.planners.admissible import admissible_steps
from doremi_bt.planners.hf import HFPlanner, HFPlannerConfig, make_hf_planner
from doremi_bt.planners.prompt import BUNDLED_DIR, PromptTemplate
from doremi_bt.rule_planner import RulePlanner
from trees.arm_tasks import ArmStack

os.environ.setdefault("HF_HUB_OFFLINE", "1")
END = "<|endoftext|>"
SHORT_PROMPT = "# a short prompt, so the tiny model trains in a second\nTask: {task}.\n{history}\n"


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    # The CI machine is shared; one thread is several times faster than two contended ones.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def build_tiny_lm(folder, seed: int, init_std: float) -> tuple[GPT2LMHeadModel, PreTrainedTokenizerFast]:
    """A byte-level BPE tokenizer trained on the prompts and a 2-layer GPT-2, saved to ``folder``."""
    corpus = [(BUNDLED_DIR / name).read_text() for name in ("stack.txt", "pick-place.txt")]  # the arm's
    corpus += [a.phrase for a in admissible_steps(ArmStack(blocks=4))]
    bpe = Tokenizer(models.BPE())
    bpe.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    bpe.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=400,
        special_tokens=[END],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    bpe.train_from_iterator(corpus, trainer)
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=bpe, eos_token=END, pad_token=END, bos_token=END)
    config = GPT2Config(
        vocab_size=bpe.get_vocab_size(),
        n_positions=1024,
        n_embd=32,
        n_layer=2,
        n_head=2,
        resid_pdrop=0.0,
        embd_pdrop=0.0,
        attn_pdrop=0.0,
        bos_token_id=0,
        eos_token_id=0,
    )
    model = GPT2LMHeadModel(config)
    generator = torch.Generator().manual_seed(seed)  # the weights come from this seed alone
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.copy_(torch.randn(parameter.shape, generator=generator) * init_std)
    model.save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    return model, tokenizer


@pytest.fixture(scope="module")
def random_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("random-lm")
    build_tiny_lm(folder, seed=7, init_std=0.5)
    return folder


def rule_examples(task, prompt: PromptTemplate) -> list[tuple[str, str]]:
    """(prompt, the rule planner's next line) for each step of its plan, and Done."""
    history: list[ExecutedStep] = []
    examples = []
    actions = task.skills.actions()
    while True:
        step = RulePlanner().next_step(task.instruction, history, ())
        text = prompt.render(task.instruction, history, (), actions)
        if step is None:
            return [*examples, (text, " Done.")]
        examples.append((text, " " + render_step(step, None, actions)))
        history.append(ExecutedStep(step, "succeeded"))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny LM fitted to the rule planner's stack plan under a short user prompt file."""
    prompts = tmp_path_factory.mktemp("prompts")
    (prompts / "stack.txt").write_text(SHORT_PROMPT)
    folder = tmp_path_factory.mktemp("trained-lm")
    model, tokenizer = build_tiny_lm(folder, seed=1, init_std=0.02)
    task = ArmStack(drop_prob_per_s=0.0, place_noise_cm=0.0)
    rows = []
    for context, line in rule_examples(task, PromptTemplate.from_file(prompts / "stack.txt")):
        ids = tokenizer(context + line)["input_ids"]
        rows.append((ids, len(tokenizer(context)["input_ids"])))
    width = max(len(ids) for ids, _ in rows)
    inputs = torch.zeros((len(rows), width), dtype=torch.long)
    labels = torch.full((len(rows), width), -100, dtype=torch.long)
    mask = torch.zeros((len(rows), width), dtype=torch.long)
    for i, (ids, start) in enumerate(rows):
        inputs[i, : len(ids)] = torch.tensor(ids)
        mask[i, : len(ids)] = 1
        labels[i, start : len(ids)] = torch.tensor(ids[start:])  # learn the answers only
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    model.train()
    for _ in range(300):
        loss = model(input_ids=inputs, attention_mask=mask, labels=labels).loss
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if loss.item() < 0.01:
            break
    assert loss.item() < 0.05, f"the tiny model did not fit the plan (loss {loss.item():.3f})"
    model.eval().save_pretrained(folder)
    return folder, prompts, task


def independent_log_likelihoods(folder, prompt: str, continuations: list[str]) -> np.ndarray:
    """One unpadded forward pass per continuation over the whole text, every position's logits."""
    tokenizer = PreTrainedTokenizerFast.from_pretrained(folder)
    model = GPT2LMHeadModel.from_pretrained(folder).eval()
    context = tokenizer(prompt)["input_ids"]
    scores = []
    for text in continuations:
        ids = tokenizer(prompt + text)["input_ids"]
        assert ids[: len(context)] == context
        with torch.no_grad():
            log_probs = torch.log_softmax(model(input_ids=torch.tensor([ids])).logits[0], dim=-1)
        scores.append(sum(float(log_probs[t - 1, ids[t]]) for t in range(len(context), len(ids))))
    return np.array(scores)


HISTORIES = {
    "start": ((), ()),
    "two steps": (
        (
            ExecutedStep(Step("pick", ("red block",), ("The robot is holding red block",)), "succeeded"),
            ExecutedStep(Step("place", ("red block", "brown block")), "planned"),
        ),
        (),
    ),
    "feedback": (
        (
            ExecutedStep(
                Step("pick", ("green block",)), "failed", (Feedback("the robot is not holding green block"),)
            ),
        ),
        (Feedback("the robot is not holding green block"),),
    ),
}


@pytest.mark.parametrize("length_normalised", [False, True], ids=["sum", "mean"])
@pytest.mark.parametrize("case", sorted(HISTORIES))
def test_the_choice_is_the_argmax_of_independently_computed_log_likelihoods(
    random_folder, case, length_normalised
):
    task = ArmStack()
    planner = HFPlanner.from_folder(
        random_folder, task, HFPlannerConfig(batch_size=5, length_normalised=length_normalised)
    )
    history, feedback = HISTORIES[case]
    prompt = planner.prompt.render(task.instruction, history, feedback, planner.actions)
    choice = planner.choose(prompt)
    continuations = [a.continuation() for a in planner.admissible]
    expected = independent_log_likelihoods(random_folder, prompt, continuations)
    if length_normalised:
        lengths = [
            len(planner.tokenizer(prompt + c)["input_ids"]) - len(planner.tokenizer(prompt)["input_ids"])
            for c in continuations
        ]
        expected = expected / np.array(lengths)
    np.testing.assert_allclose(choice.log_likelihoods, expected, rtol=1e-4, atol=1e-4)
    assert choice.chosen == planner.admissible[int(np.argmax(expected))].phrase
    assert len(set(np.round(expected, 3))) > 1, "the scores should tell the steps apart"


def test_random_weights_choose_different_steps_for_different_prompts(random_folder):
    # Guards the argmax test against a planner that always says the same thing.
    task = ArmStack()
    planner = HFPlanner.from_folder(random_folder, task, HFPlannerConfig(length_normalised=True))
    chosen = {
        planner.choose(planner.prompt.render(task.instruction, h, f, planner.actions)).chosen
        for h, f in HISTORIES.values()
    }
    assert len(chosen) > 1


def test_a_trained_model_plans_the_stack_with_its_constraints(trained, monkeypatch):
    folder, prompts, task = trained
    monkeypatch.setenv("DOREMI_PROMPTS", str(prompts))
    planner = make_hf_planner(str(folder), task=task)
    history: list[ExecutedStep] = []
    while (step := planner.next_step(task.instruction, history, ())) is not None:
        assert step == RulePlanner().next_step(task.instruction, history, ())
        history.append(ExecutedStep(step, "planned"))
    assert [s.step.skill for s in history] == ["pick", "place", "pick", "place"]
    assert history[3].step.constraints[1].text == "the green block is on the red block"
    generated = [t.generated for t in planner.traces]
    assert generated[0] == " The robot is holding red block]" and generated[-1] is None  # Done
    assert all(t.scoring_s > 0 for t in planner.traces)


def test_a_truncated_generation_is_a_planner_error_quoting_it(trained, monkeypatch):
    folder, prompts, task = trained
    monkeypatch.setenv("DOREMI_PROMPTS", str(prompts))
    planner = HFPlanner.from_folder(folder, task, HFPlannerConfig(max_constraint_tokens=3, max_reprompts=0))
    with pytest.raises(
        PlannerError,
        match=r"after 1 try .*'\(1\) Pick the red block, \[Constraint: The robot is'.*unbalanced '\['",
    ):
        planner.next_step(task.instruction, (), ())


def test_a_reprompt_carries_a_note_and_asks_again(trained, monkeypatch):
    folder, prompts, task = trained
    monkeypatch.setenv("DOREMI_PROMPTS", str(prompts))
    planner = HFPlanner.from_folder(folder, task, HFPlannerConfig(max_constraint_tokens=3, max_reprompts=1))
    with contextlib.suppress(PlannerError):  # the note is out of the tiny model's training: any answer
        planner.next_step(task.instruction, (), ())
    assert len(planner.traces) == 2
    assert "was not usable" not in planner.traces[0].prompt and "was not usable" in planner.traces[1].prompt


def test_the_cli_runs_an_arm_episode_with_the_model(trained, monkeypatch, tmp_path, capsys):
    folder, prompts, _ = trained
    monkeypatch.setenv("DOREMI_PROMPTS", str(prompts))
    out = tmp_path / "out"
    argv = ["run", "stack", "--planner", f"hf:{folder}", "--drop-prob", "0", "--place-noise-cm", "0"]
    assert cli.main([*argv, "--dump-dir", str(out), "--no-images", "--json"]) == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert record["success"], record["failure_reason"]
    assert json.loads((out / "record.json").read_text())["success"]


def test_missing_or_wrong_folders_are_clear_errors(tmp_path, capsys):
    with pytest.raises(ConfigError, match="needs a model folder"):
        make_hf_planner("", task=ArmStack())
    with pytest.raises(ConfigError, match=r"model folder .*nowhere' not found; --planner hf:DIR"):
        make_hf_planner(str(tmp_path / "nowhere"), task=ArmStack())
    (tmp_path / "weights.bin").write_text("x")
    with pytest.raises(ConfigError, match=r"holds no config.json.*found: weights.bin"):
        make_hf_planner(str(tmp_path), task=ArmStack())
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ConfigError, match="cannot load a causal LM"):
        make_hf_planner(str(tmp_path), task=ArmStack())
    assert cli.main(["run", "stack", "--planner", f"hf:{tmp_path / 'nowhere'}"]) == 2
    assert "not found" in capsys.readouterr().err


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="batch_size"):
        HFPlannerConfig(batch_size=0)
    with pytest.raises(ConfigError, match="max_constraint_tokens"):
        HFPlannerConfig(max_constraint_tokens=0)
