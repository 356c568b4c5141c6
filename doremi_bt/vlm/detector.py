"""``Blip2Detector``: a BLIP-2 or InstructBLIP checkpoint answering the paper's yes/no questions.

For each step the detector asks "Question: Is <constraint> satisfied? Answer:" about the camera
image for every constraint at once: one vision pass for the image, one batched language-model
pass for the questions. The probability of Yes is read from the next-token logits (Yes against
No, summed over the tokenizer's spellings of each); nothing is generated.

    doremi-bt run stack --detector blip2:/models/blip2-opt-2.7b   # a real checkpoint folder
    doremi-bt run stack --detector vlm                            # the small model trained here
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.plan import Constraint
from doremi_bt.vlm.image_features import features_of_views, is_question_conditioned, qformer_inputs
from doremi_bt.vlm.model import load_checkpoint, quantize_linear_layers
from doremi_bt.vlm.pixels import VIEW_OFFSETS_PX, frames_to_pixel_values, shifted_views
from doremi_bt.vlm.prompt import answer_token_ids, encode_questions, question_for
from doremi_bt.vlm.traced import TRACE_AFTER_USES, TracedScoring, TracingUnavailable, can_trace

BUNDLED_WEIGHTS = Path(__file__).parent / "weights"
DTYPES = ("float32", "float16", "bfloat16", "qint8")  # qint8: int8 linear layers on CPU
SUPPORTED_MODEL_TYPES = ("blip-2", "instructblip")
REQUIRED_FILES = ("config.json", "preprocessor_config.json")
BUNDLED_CONFIRM = 3  # --detector vlm: 3 agreeing Nos make a violation (0.4 s more reaction time)
BUNDLED_VIEWS = 2  # --detector vlm: +0.6-1.3 points on the seed-19 sets for 1.4x the time (docs/vlm.md)
BUNDLED_DTYPE = "qint8"  # --detector vlm: int8 linear layers, 1.4x faster, within 0.15 points
BUNDLED_RELEASE = 0.15  # --detector vlm (arm): a No above p 0.15 is hedged (docs/detectors.md)
VIEW_CHOICES = (1, len(VIEW_OFFSETS_PX))
OPTION_NAMES = ("device", "dtype", "threshold", "release", "threads", "confirm", "views", "traced")
NUMBER_FORMS = {"threshold": "P in (0, 1)", "release": "P in (0, threshold]", "views": "1|2", "traced": "0|1"}


@dataclass(frozen=True)
class DetectorOptions:
    """How to run a checkpoint: device ("cpu", "cuda", "cuda:1"), dtype, and the Yes threshold.

    ``views=2`` reads each frame twice, moved 2 px down-right and up-left, and averages the two
    Q-Former outputs before the one language-model pass (BLIP-2 checkpoints only)."""

    device: str = "cpu"
    dtype: str = "float32"
    threshold: float = 0.5
    threads: int | None = None  # torch intra-op threads on CPU; None leaves torch's setting
    confirm: int = 1  # consecutive "No" answers a condition needs to call a violation (1: the paper)
    views: int = 1  # shifted copies of the frame whose image features are averaged (1: the frame only)
    # A No above this probability is hedged: it does not overturn a constraint already seen
    # holding (None: every No counts, the paper; must not exceed the threshold).
    release: float | None = None
    # Replay the scoring path as traced TorchScript graphs (doremi_bt/vlm/traced.py): None where it
    # can (BLIP-2, decoder-only, CPU) for shapes used often enough, 0 never, 1 every shape at once.
    traced: int | None = None

    def __post_init__(self) -> None:
        if self.dtype not in DTYPES:
            raise ConfigError(f"dtype={self.dtype!r}; accepted: {list(DTYPES)}")
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            raise ConfigError(f"device={self.device!r}; accepted: 'cpu', 'cuda' or 'cuda:N'")
        if self.dtype == "qint8" and self.device != "cpu":
            raise ConfigError(
                f"dtype=qint8 runs on the CPU only; accepted with device={self.device!r}: "
                "float32, float16, bfloat16"
            )
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"threshold={self.threshold!r}; accepted: a probability in (0, 1)")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads={self.threads!r}; accepted: an integer >= 1")
        if not isinstance(self.confirm, int) or self.confirm < 1:
            raise ConfigError(f"confirm={self.confirm!r}; accepted: an integer >= 1")
        if self.views not in VIEW_CHOICES:
            raise ConfigError(f"views={self.views!r}; accepted: {' or '.join(map(str, VIEW_CHOICES))}")
        if self.traced not in (None, 0, 1):
            raise ConfigError(f"traced={self.traced!r}; accepted: 0 or 1")
        if self.traced == 1 and self.device != "cpu":
            raise ConfigError(
                f"traced=1 runs on the CPU only; accepted with device={self.device!r}: traced=0"
            )
        if self.release is not None and not 0.0 < self.release <= self.threshold:
            raise ConfigError(
                f"release={self.release!r}; accepted: a probability in (0, threshold={self.threshold}]"
            )

    @classmethod
    def parse(cls, text: str) -> DetectorOptions:
        """``"device=cuda,dtype=float16,threshold=0.6"`` (any subset)."""
        values: dict[str, Any] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, value = part.partition("=")
            key = key.strip()
            if not sep or key not in OPTION_NAMES:
                raise ConfigError(
                    f"detector option {part!r}; accepted: device=cpu|cuda[:N], dtype={'|'.join(DTYPES)}, "
                    "threshold=P, release=P, threads=N, confirm=N, views=1|2, traced=0|1"
                )
            try:
                text_valued = key in ("device", "dtype")
                real_valued = key in ("threshold", "release")
                values[key] = value if text_valued else float(value) if real_valued else int(value)
            except ValueError:
                accepted = f"{key}={NUMBER_FORMS.get(key, 'N, an integer')}"
                raise ConfigError(f"detector option {part!r} is not a number; accepted: {accepted}") from None
        return cls(**values)


def check_model_folder(folder: str | Path) -> Path:
    """The folder, if it looks like a BLIP-2/InstructBLIP checkpoint; else a clear error."""
    path = Path(folder).expanduser()
    expected = (
        "a local BLIP-2 or InstructBLIP checkpoint folder (config.json with model_type "
        f"{' or '.join(SUPPORTED_MODEL_TYPES)}, preprocessor_config.json, tokenizer files, "
        "*.safetensors), e.g. a downloaded Salesforce/blip2-opt-2.7b"
    )
    if not path.is_dir():
        raise DetectorError(f"model folder {str(path)!r} does not exist; expected {expected}")
    missing = [name for name in REQUIRED_FILES if not (path / name).is_file()]
    if missing:
        raise DetectorError(f"model folder {str(path)!r} lacks {missing}; expected {expected}")
    try:
        config = json.loads((path / "config.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DetectorError(
            f"{str(path / 'config.json')!r} is not valid JSON ({error}); expected {expected}"
        ) from None
    model_type = config.get("model_type") if isinstance(config, dict) else None
    if model_type not in SUPPORTED_MODEL_TYPES:
        raise DetectorError(
            f"{str(path / 'config.json')!r} has model_type {model_type!r}; expected {expected}"
        )
    return path


def score_questions(
    model: Any,
    image_features: Any,
    image_index: Any,
    input_ids: Any,
    attention_mask: Any,
    yes_ids: Sequence[int],
    no_ids: Sequence[int],
) -> Any:
    """Yes-minus-No log-odds, one per question row; row ``i`` reads the image tokens
    ``image_features[image_index[i]]`` (``doremi_bt.vlm.image_features``: per image for BLIP-2,
    whose questions on one image share them; per question for InstructBLIP).
    """
    import torch

    per_row = type(image_features)(
        pooler_output=image_features.pooler_output.index_select(0, image_index),
        vision_outputs=None,
        qformer_outputs=None,
    )
    kwargs: dict[str, Any] = {
        "input_ids": input_ids,
        "attention_mask": attention_mask,
        "pixel_values": None,
        "mm_encoder_outputs": {"image": per_row},
    }
    if is_question_conditioned(model):
        kwargs["qformer_input_ids"] = None  # the tokens above were made from the question already
    encoder_decoder = bool(getattr(model.config, "is_encoder_decoder", False))
    if encoder_decoder:
        start = model.config.text_config.decoder_start_token_id
        kwargs["decoder_input_ids"] = torch.full(
            (input_ids.shape[0], 1), int(start), dtype=torch.long, device=input_ids.device
        )
    logits = model(**kwargs).logits
    last = (logits[:, 0] if encoder_decoder else logits[:, -1]).float()
    yes = torch.logsumexp(last[:, list(yes_ids)], dim=-1)
    no = torch.logsumexp(last[:, list(no_ids)], dim=-1)
    return yes - no


def _is_bundled(folder: str | Path | None) -> bool:
    return folder is None or Path(folder).expanduser().resolve() == BUNDLED_WEIGHTS.resolve()


def default_views(folder: str | Path | None) -> int:
    """The ``views`` a folder is read with unless told: the bundled weights (``None``) as
    ``--detector vlm`` reads them, any other checkpoint one view."""
    return BUNDLED_VIEWS if _is_bundled(folder) else 1


def default_dtype(folder: str | Path | None) -> str:
    """The ``dtype`` a folder is run in unless told: the bundled weights (``None``) as
    ``--detector vlm`` runs them, any other checkpoint float32."""
    return BUNDLED_DTYPE if _is_bundled(folder) else "float32"


class Blip2Detector:
    """Scores each constraint Yes vs No with a local BLIP-2/InstructBLIP checkpoint."""

    def __init__(self, folder: str | Path, options: DetectorOptions | None = None) -> None:
        import torch

        self.folder = check_model_folder(folder)
        self.options = options or DetectorOptions()
        if self.options.device.startswith("cuda") and not torch.cuda.is_available():
            raise DetectorError(
                f"device={self.options.device!r} but torch sees no CUDA device; use device=cpu"
            )
        if self.options.threads is not None:
            torch.set_num_threads(self.options.threads)
        quantized = self.options.dtype == "qint8"
        self.dtype = torch.float32 if quantized else getattr(torch, self.options.dtype)  # of the pixels
        try:
            loaded = load_checkpoint(self.folder, self.dtype)
            self.model: Any = loaded[0]
            self.tokenizer, self.image_processor, self.qformer_tokenizer = loaded[1:]
        except (OSError, ValueError, TypeError, KeyError, RuntimeError) as error:
            raise DetectorError(
                f"cannot load the checkpoint in {str(self.folder)!r}: {error}; expected a complete local "
                "BLIP-2/InstructBLIP folder (config, weights, tokenizer, preprocessor)"
            ) from None
        self.model.to(self.options.device).eval()
        if quantized:
            self.model = quantize_linear_layers(self.model)
        self.instruct = is_question_conditioned(self.model)
        config = self.model.config
        if config.image_token_index is None:
            raise DetectorError(
                f"{str(self.folder)!r}: config has no image_token_index; accepted: checkpoints whose "
                "config and tokenizer carry the image token (transformers >= 4.46 layout)"
            )
        self.image_token_id = int(config.image_token_index)
        self.num_query_tokens = int(config.num_query_tokens)
        pad = self.tokenizer.pad_token_id
        self.pad_token_id = int(pad if pad is not None else self.tokenizer.eos_token_id)
        self.yes_ids, self.no_ids = answer_token_ids(self.tokenizer)
        # A step asks the same questions every tick: encode each set once (0.5 ms a call on CPU).
        self._encoded: dict[tuple[str, ...], tuple[Any, Any]] = {}
        self.traced = self._traced_scoring()

    def swap_model(self, model: Any) -> None:
        """Run ``model``, the checkpoint changed in memory (an adapter merged in): its own graphs."""
        self.model = model
        self.traced = self._traced_scoring()

    def _traced_scoring(self) -> TracedScoring | None:
        """The traced path where it serves (``traced`` unset) or is asked for (``traced=1``)."""
        if self.options.traced == 0:
            return None
        if not can_trace(self.model, self.options.device):
            if self.options.traced == 1:
                raise DetectorError(
                    f"traced=1: {str(self.folder)!r} is not a BLIP-2 with a decoder-only language model "
                    "run on the CPU, which is what the traced path serves; accepted here: traced=0"
                )
            return None
        at_once = self.options.traced == 1  # else a shape is traced once it has been used enough
        return TracedScoring(self.model, self.options.views, self._score, 0 if at_once else TRACE_AFTER_USES)

    def _give_up_tracing(self, error: TracingUnavailable) -> None:
        if self.options.traced == 1:
            raise DetectorError(
                f"traced=1, but torch.jit cannot trace {str(self.folder)!r}: {error}; accepted here: traced=0"
            ) from None
        warnings.warn(
            f"{str(self.folder)!r}: torch.jit cannot trace the scoring ({error}); it runs eager from now on "
            "(the same answers, slower; traced=0 says so up front)",
            RuntimeWarning,
            stacklevel=3,
        )
        self.traced = None

    def _score(self, model: Any, features: Any, index: Any, input_ids: Any, attention_mask: Any) -> Any:
        return score_questions(model, features, index, input_ids, attention_mask, self.yes_ids, self.no_ids)

    def pixel_values(self, images: Sequence[np.ndarray]) -> Any:
        for image in images:
            if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3):
                shape = getattr(image, "shape", None)
                raise DetectorError(f"camera image has shape {shape}; expected (H, W, 3) uint8 RGB")
        return frames_to_pixel_values(images, self.image_processor).to(self.options.device, self.dtype)

    def _encode(self, questions: tuple[str, ...]) -> tuple[Any, Any]:
        """``input_ids`` and ``attention_mask`` tensors for these questions, cached (inference only
        reads them)."""
        import torch

        if questions not in self._encoded:
            if len(self._encoded) >= 1024:
                self._encoded.clear()
            self._refuse_unknown_words(questions)
            input_ids, attention = encode_questions(
                self.tokenizer, questions, self.num_query_tokens, self.image_token_id, self.pad_token_id
            )
            device = self.options.device
            self._encoded[questions] = (
                torch.tensor(input_ids, device=device),
                torch.tensor(attention, device=device),
            )
        return self._encoded[questions]

    def _refuse_unknown_words(self, questions: tuple[str, ...]) -> None:
        """A word the tokenizer has no entry for would be read as ``<unk>``, and the answer about it
        would be a guess: say so instead (a word-level vocabulary, as the model trained here has)."""
        unk_id = getattr(self.tokenizer, "unk_token_id", None)
        if unk_id is None:
            return
        for question in questions:
            encoded = self.tokenizer(question, add_special_tokens=False, return_offsets_mapping=True)
            pairs = zip(encoded["input_ids"], encoded["offset_mapping"], strict=True)
            spans = [span for token, span in pairs if token == unk_id]
            if spans:
                unknown = sorted({question[start:end] for start, end in spans})
                known = sorted(w for w in self.tokenizer.get_vocab() if w.isalpha())
                raise DetectorError(
                    f"the detector's vocabulary has no {', '.join(map(repr, unknown))} (in {question!r}), "
                    f"so it cannot ground it; the words it knows: {', '.join(known)}"
                )

    def probabilities(self, image: np.ndarray, questions: Sequence[str]) -> list[float]:
        """P(Yes) for each question about one image, in one batched pass."""
        import torch

        if not questions:
            return []
        pixels = shifted_views(self.pixel_values([image]), self.options.views)
        device = self.options.device
        ids, mask = self._encode(tuple(questions))
        if self.traced is not None and not self.traced.hooked():
            try:
                with torch.inference_mode():
                    log_odds = self.traced.log_odds(pixels, ids, mask)
                return [float(p) for p in torch.sigmoid(log_odds)]
            except TracingUnavailable as error:
                self._give_up_tracing(error)
        with torch.inference_mode():
            index = torch.zeros(len(questions), dtype=torch.long, device=device)
            asked = None
            if self.instruct:  # the vision tower once a view, the Q-Former once per question and view
                assert self.qformer_tokenizer is not None
                asked = qformer_inputs(self.qformer_tokenizer, questions)
                asked = {name: tensor.to(device) for name, tensor in asked.items()}
            features, index = features_of_views(self.model, pixels, index, asked, self.options.views)
            log_odds = score_questions(self.model, features, index, ids, mask, self.yes_ids, self.no_ids)
        return [float(p) for p in torch.sigmoid(log_odds).cpu()]

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> list[float]:
        questions = [question_for(c.text) for c in constraints]
        image_for = getattr(observation, "image_for", None)
        if image_for is None:
            return self.probabilities(self._image(observation), questions)
        # A world with several cameras says which image shows each constraint: one pass per image.
        groups: dict[int, tuple[np.ndarray, list[int]]] = {}
        for row, constraint in enumerate(constraints):
            image = self._image(image_for(constraint.text))
            groups.setdefault(id(image), (image, []))[1].append(row)
        answers = [0.0] * len(constraints)
        for image, rows in groups.values():
            said = self.probabilities(image, [questions[r] for r in rows])
            for row, answer in zip(rows, said, strict=True):
                answers[row] = answer
        return answers

    def _image(self, observation: Any) -> np.ndarray:
        image = getattr(observation, "rgb", observation)
        if not isinstance(image, np.ndarray):
            raise DetectorError(
                f"{type(self).__name__} needs an observation with an .rgb image (or an (H, W, 3) array), "
                f"got {type(observation).__name__}"
            )
        return image

    def __repr__(self) -> str:
        return (
            f"Blip2Detector({str(self.folder)!r}, device={self.options.device!r}, "
            f"dtype={self.options.dtype!r}, threshold={self.options.threshold}, "
            f"release={self.options.release})"
        )


class ThresholdedDetector:
    """Turns a detector's probabilities into verdicts at its own threshold (not the default 0.5).

    ``confirmations`` (the ``confirm`` option) is read by the constraint conditions: with N > 1 a
    violation is called only after N consecutive "No" answers, so one misread frame does not abort
    a skill that is going fine, at the cost of (N - 1) detector periods of reaction time. The
    verdicts themselves are never held back: the check when a skill finishes takes the answer of
    that frame (a block that slid off as the cup left is not reported stacked).
    """

    def __init__(self, inner: Blip2Detector) -> None:
        self.inner = inner
        self.confirmations = inner.options.confirm

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> list[Any]:
        from doremi_bt.detector import Verdict

        threshold = self.inner.options.threshold
        release = self.inner.options.release
        floor = threshold if release is None else release
        return [
            Verdict(p >= threshold, p, hedged=floor <= p < threshold)
            for p in self.inner.detect(observation, constraints)
        ]

    def __repr__(self) -> str:
        return repr(self.inner)


_LOADED: dict[tuple[str, DetectorOptions], Blip2Detector] = {}
# What the ``vlm`` extra installs that the detector imports when it loads a checkpoint.
VLM_EXTRA_MODULES = ("torch", "transformers", "tokenizers", "safetensors")


def load_detector(folder: str | Path, options: DetectorOptions) -> Blip2Detector:
    """A loaded checkpoint, reused across the episodes of one process (inference keeps no state)."""
    key = (str(Path(folder).expanduser().resolve()), options)
    if key not in _LOADED:
        try:
            _LOADED[key] = Blip2Detector(folder, options)
        except ModuleNotFoundError as error:
            missing = (error.name or "").split(".")[0]
            if missing not in VLM_EXTRA_MODULES:
                raise
            raise DetectorError(
                f"the VLM detector needs {missing}, which the base install leaves out; "
                "install it with: pip install 'doremi-bt[vlm]'"
            ) from None
    return _LOADED[key]


def _split_argument(argument: str) -> tuple[str, DetectorOptions]:
    """``"DIR"`` or ``"DIR,device=cuda,dtype=float16,threshold=0.6"``."""
    folder, _, rest = argument.partition(",")
    return folder.strip(), DetectorOptions.parse(rest)


def make_blip2_detector(argument: str, *, task: Any = None, world: Any = None, rng: Any = None) -> Any:
    """``--detector blip2:DIR[,device=cuda,dtype=float16,threshold=P,release=P]``: a local checkpoint."""
    folder, options = _split_argument(argument)
    if not folder:
        raise DetectorError(
            "--detector blip2 needs a checkpoint folder: --detector blip2:DIR[,device=cuda,dtype=float16,"
            "threshold=0.5]"
        )
    return ThresholdedDetector(
        reads_the_cameras_frames(knows_the_task(load_detector(folder, options), task), world)
    )


def reads_the_cameras_frames(detector: Any, world: Any) -> Any:
    """Refuse, before the episode, a simulated camera that renders another size than the model
    reads: its processor would resize every frame, and a model trained on larger frames would lose
    the detail it was taught on (docs/vlm.md). A world without a camera size is not checked."""
    rendered = getattr(getattr(world, "config", None), "camera_size_px", None)
    reads = int(detector.model.config.vision_config.image_size)
    if isinstance(rendered, int) and rendered != reads:
        raise ConfigError(
            f"the detector's model reads {reads}-px frames but the camera renders {rendered} px; "
            f"accepted: a camera of the model's size ('run' and the loop benches: --camera-size-px {reads})"
        )
    return detector


def knows_the_task(detector: Any, task: Any) -> Any:
    """Refuse, before the episode, a task whose objects the detector has no words for (the model
    trained here knows the arm's colours and blocks; "the box" would be answered by guesses)."""
    names = [str(name) for name in getattr(task, "objects", ()) or ()]
    try:
        detector._refuse_unknown_words(tuple(f"the {name}" for name in names))
    except DetectorError as error:
        raise ConfigError(f"--detector cannot judge task {getattr(task, 'name', task)!r}: {error}") from None
    return detector
