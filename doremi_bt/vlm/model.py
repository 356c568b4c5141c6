"""A small BLIP-2 (ViT vision tower, Q-Former, OPT language model) built here, from scratch.

It is an ordinary ``Blip2ForConditionalGeneration`` with its own word-level tokenizer and a
``BlipImageProcessor``; ``save_small_blip2`` writes the same folder layout as a hub checkpoint,
so the detector loads it with the code path a real ``blip2-opt-2.7b`` takes. With
``question_conditioned`` it is an ``InstructBlipForConditionalGeneration`` instead: the question
is fed to the Q-Former too (its own copy of the tokenizer, right-padded, in ``qformer_tokenizer/``,
as a hub InstructBLIP folder has it), so the query tokens keep what the asked sentence needs.

Two defaults of transformers break training from scratch and are overridden: the vision tower's
``initializer_range`` (1e-10: every image would give the same features) and ``query_tokens``
(initialised to zeros). All weights are drawn from a seeded ``torch.Generator``.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.colours import NAMED_COLOURS
from doremi_bt.vlm.dataset import DEFAULT_IMAGE_SIZE_PX
from doremi_bt.vlm.image_features import INSTRUCTBLIP, is_question_conditioned

SPECIAL_TOKENS = ("<pad>", "<unk>", "<s>", "</s>", "<image>")
QUESTION_WORDS = (
    "question is satisfied answer : ? yes no the a an robot holding block on in of top fixture table not"
)
# Mean/std of the rendered scenes' pixels (0..1), rounded: the table dominates.
IMAGE_MEAN = (0.62, 0.56, 0.50)
IMAGE_STD = (0.30, 0.30, 0.32)


@dataclass(frozen=True)
class SmallBlip2Spec:
    """Sizes of the small BLIP-2; defaults give ~1.3 M parameters (5.3 MB in float32)."""

    image_size_px: int = DEFAULT_IMAGE_SIZE_PX
    patch_size_px: int = 16  # an 8 x 8 grid of patches: a block spans one or two of them
    vision_hidden: int = 128
    vision_layers: int = 4
    qformer_hidden: int = 128
    qformer_layers: int = 2
    num_query_tokens: int = 8
    text_hidden: int = 128
    text_layers: int = 2
    heads: int = 4
    mlp_ratio: int = 2
    # The vision tower reads its class token and this many salient patches (None: all of them;
    # doremi_bt.vlm.salient_patches).
    kept_patches: int | None = None

    @classmethod
    def for_image_size(cls, size_px: int) -> SmallBlip2Spec:
        """The default sizes with an 8 x 8 patch grid over ``size_px`` images."""
        if size_px % 8:
            raise ConfigError(f"image_size_px={size_px} must be a multiple of 8 (an 8 x 8 patch grid)")
        return cls(image_size_px=size_px, patch_size_px=size_px // 8)

    def __post_init__(self) -> None:
        if self.image_size_px % self.patch_size_px:
            raise ConfigError(
                f"image_size_px={self.image_size_px} must be a multiple of patch_size_px={self.patch_size_px}"
            )
        if self.kept_patches is not None:
            from doremi_bt.vlm.salient_patches import check_kept_patches

            check_kept_patches(self.kept_patches, (self.image_size_px // self.patch_size_px) ** 2)
        for name in ("vision_hidden", "qformer_hidden", "text_hidden"):
            if getattr(self, name) % self.heads:
                raise ConfigError(f"{name}={getattr(self, name)} must be a multiple of heads={self.heads}")


def _pre_tokenizer() -> Any:
    """Whitespace, then punctuation on its own: how the tokenizer splits a (lower-cased) text."""
    from tokenizers import pre_tokenizers

    return pre_tokenizers.Sequence([pre_tokenizers.Whitespace(), pre_tokenizers.Punctuation()])


def question_words(texts: Iterable[str]) -> set[str]:
    """The lower-cased words (and punctuation tokens) the tokenizer splits ``texts`` into."""
    split = _pre_tokenizer().pre_tokenize_str
    return {word for text in texts for word, _ in split(text.lower())}


def vocabulary(extra_words: Iterable[str] = ()) -> list[str]:
    """The tokenizer's words in id order: the special tokens, the question words and the colour
    names (the arm model's vocabulary, whose ids never change), then the sorted lower-cased
    ``extra_words`` not among them (a humanoid set's "box", "apple", ...). A word that is both
    a colour and something else ("orange" the food) keeps its one colour-word id."""
    base = list(dict.fromkeys([*SPECIAL_TOKENS, *QUESTION_WORDS.split(), *NAMED_COLOURS]))
    known = set(base)
    extra = list(extra_words)
    for word in extra:
        if not isinstance(word, str) or not word or any(c.isspace() for c in word):
            raise ConfigError(f"extra word {word!r}; accepted: non-empty words without spaces")
    added = sorted({word.lower() for word in extra} - known)
    return base + added


def build_tokenizer(extra_words: Iterable[str] = ()) -> Any:
    """A lower-casing word-level tokenizer over the constraint vocabulary, OPT-style (<s> first),
    with ``extra_words`` appended (see :func:`vocabulary`)."""
    from tokenizers import Tokenizer, models, normalizers, processors
    from transformers import PreTrainedTokenizerFast

    vocab = {word: index for index, word in enumerate(vocabulary(extra_words))}
    core = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    core.normalizer = normalizers.Lowercase()
    core.pre_tokenizer = _pre_tokenizer()
    core.post_processor = processors.TemplateProcessing(
        single="<s> $A", pair="<s> $A $B", special_tokens=[("<s>", vocab["<s>"])]
    )
    return PreTrainedTokenizerFast(  # type: ignore[no-untyped-call]
        tokenizer_object=core,
        pad_token="<pad>",
        unk_token="<unk>",
        bos_token="<s>",
        eos_token="</s>",
        extra_special_tokens={"image_token": "<image>"},
        padding_side="left",
    )


def build_image_processor(spec: SmallBlip2Spec) -> Any:
    from transformers import BlipImageProcessor

    return BlipImageProcessor(
        size={"height": spec.image_size_px, "width": spec.image_size_px},
        image_mean=list(IMAGE_MEAN),
        image_std=list(IMAGE_STD),
        do_convert_rgb=True,
    )


def build_small_blip2(
    spec: SmallBlip2Spec, seed: int, extra_words: Iterable[str] = (), question_conditioned: bool = False
) -> tuple[Any, Any, Any]:
    """A freshly initialised ``(model, tokenizer, image_processor)``; ``extra_words`` join the
    vocabulary after the arm's words (see :func:`vocabulary`); ``question_conditioned`` builds
    the InstructBLIP form (the Q-Former reads the question, with the same words)."""
    import torch
    from transformers import (
        Blip2Config,
        Blip2ForConditionalGeneration,
        InstructBlipConfig,
        InstructBlipForConditionalGeneration,
        OPTConfig,
    )

    tokenizer = build_tokenizer(extra_words)
    vision = {
        "hidden_size": spec.vision_hidden,
        "intermediate_size": spec.vision_hidden * spec.mlp_ratio,
        "num_hidden_layers": spec.vision_layers,
        "num_attention_heads": spec.heads,
        "image_size": spec.image_size_px,
        "patch_size": spec.patch_size_px,
        "initializer_range": 0.02,
    }
    qformer = {
        # BLIP-2's Q-Former never reads text; InstructBLIP's reads the question in these words.
        "vocab_size": len(tokenizer) if question_conditioned else 8,
        "hidden_size": spec.qformer_hidden,
        "num_hidden_layers": spec.qformer_layers,
        "num_attention_heads": spec.heads,
        "intermediate_size": spec.qformer_hidden * spec.mlp_ratio,
        "hidden_dropout_prob": 0.0,  # dropout would draw from torch's global generator
        "attention_probs_dropout_prob": 0.0,
        "max_position_embeddings": 64 if question_conditioned else 32,  # the question's tokens
        "cross_attention_frequency": 1,
        "pad_token_id": 0,
    }
    text = OPTConfig(
        vocab_size=len(tokenizer),
        hidden_size=spec.text_hidden,
        num_hidden_layers=spec.text_layers,
        ffn_dim=spec.text_hidden * spec.mlp_ratio,
        num_attention_heads=spec.heads,
        # The image tokens and the longest question (about 20 words) must fit; 64 up to 32 tokens.
        max_position_embeddings=max(64, spec.num_query_tokens + 32),
        word_embed_proj_dim=spec.text_hidden,
        dropout=0.0,
        attention_dropout=0.0,
        pad_token_id=tokenizer.pad_token_id,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
    )
    config_class: Any = InstructBlipConfig if question_conditioned else Blip2Config
    config = config_class(
        vision_config=vision,
        qformer_config=qformer,
        text_config=text.to_dict(),
        num_query_tokens=spec.num_query_tokens,
        image_token_index=tokenizer.convert_tokens_to_ids("<image>"),
    )
    model_class: Any = (
        InstructBlipForConditionalGeneration if question_conditioned else Blip2ForConditionalGeneration
    )
    model = model_class(config)
    reinitialise(model, torch.Generator().manual_seed(seed))
    if spec.kept_patches is not None:  # refused for InstructBLIP's tower, which it cannot wrap
        from doremi_bt.vlm.salient_patches import keep_salient_patches

        keep_salient_patches(model, spec.kept_patches)
    return model, tokenizer, build_image_processor(spec)


def reinitialise(model: Any, generator: Any) -> None:
    """Draw every weight from ``generator``: N(0, 0.02) matrices and embeddings, unit norms, zero biases."""
    import torch

    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if name.endswith("bias"):
                parameter.zero_()
            elif "norm" in name.lower() and parameter.dim() == 1:
                parameter.fill_(1.0)
            else:
                parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.02)


def save_small_blip2(model: Any, tokenizer: Any, image_processor: Any, folder: str | Path) -> Path:
    """Write model (safetensors), tokenizer and image processor as a hub checkpoint folder (an
    InstructBLIP model's with its Q-Former's tokenizer, right-padded, in ``qformer_tokenizer/``)."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(out, safe_serialization=True)
    tokenizer.save_pretrained(out)
    if is_question_conditioned(model):
        qformer_tokenizer(tokenizer).save_pretrained(out / "qformer_tokenizer")
    image_processor.save_pretrained(out)
    return out


def qformer_tokenizer(tokenizer: Any) -> Any:
    """The Q-Former's copy of ``tokenizer``: the same words, padded on the right (its position
    embeddings count from the question's first token, as BERT's do)."""
    import copy

    copied = copy.deepcopy(tokenizer)
    copied.padding_side = "right"
    return copied


def folder_model_type(folder: str | Path) -> str | None:
    """The ``model_type`` of a checkpoint folder's config.json (None when it names none); raises
    OSError or ValueError when the file cannot be read as a JSON object."""
    config = json.loads((Path(folder) / "config.json").read_text(encoding="utf-8"))
    if not isinstance(config, dict):
        raise ValueError("config.json holds no JSON object")
    model_type = config.get("model_type")
    return str(model_type) if model_type is not None else None


def quantize_linear_layers(model: Any) -> Any:
    """``model`` with its linear layers' weights in int8 and their inputs quantized per call
    (torch's dynamic quantization, CPU only); the rest stays float32. For the 8-px model on one
    thread 1.4x faster at the same accuracy within 0.1 point (docs/vlm.md)."""
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch 2.13 points eager-mode quantization at torchao
        return torch.ao.quantization.quantize_dynamic(model, {torch.nn.Linear}, dtype=torch.qint8)  # type: ignore[no-untyped-call]


def load_checkpoint(folder: str | Path, dtype: Any = None) -> tuple[Any, Any, Any, Any]:
    """``(model, tokenizer, image_processor, qformer_tokenizer)`` of a local BLIP-2 or InstructBLIP
    folder, as its config's ``model_type`` says (``qformer_tokenizer`` None for BLIP-2). Raises
    the loaders' own errors (OSError, ValueError, ...) for the caller to word."""
    from transformers import (
        AutoImageProcessor,
        AutoTokenizer,
        Blip2ForConditionalGeneration,
        InstructBlipForConditionalGeneration,
    )

    path = Path(folder)
    instruct = folder_model_type(path) == INSTRUCTBLIP
    model_class: Any = InstructBlipForConditionalGeneration if instruct else Blip2ForConditionalGeneration
    kwargs = {"dtype": dtype} if dtype is not None else {}
    model = model_class.from_pretrained(path, local_files_only=True, **kwargs)
    from doremi_bt.vlm.salient_patches import install_from_config

    install_from_config(model)  # the tower keeps the patches it was trained on
    tokenizer = AutoTokenizer.from_pretrained(path, local_files_only=True)
    processor = AutoImageProcessor.from_pretrained(path, local_files_only=True)
    qformer = (
        AutoTokenizer.from_pretrained(path, subfolder="qformer_tokenizer", local_files_only=True)
        if instruct
        else None
    )
    return model, tokenizer, processor, qformer
