"""Colour words whose meaning comes from their colour: the language model's embedding of a colour
word is a learned function of the colour it names, not a row learned for that word.

While training, a question's slot words ("red" in "the red block is on the blue block") are
embedded from the colour that slot is drawn in on that image (random colours for half of the
training images), so the model must match the colour in the question against the colours in the
picture. Before saving, every colour word of the lexicon (``doremi_bt.vlm.colours``) gets the
row its colour gives (``bake``), so the saved folder is an ordinary BLIP-2 checkpoint and a
colour the training images never showed still has a grounded meaning. A question-conditioned
model (InstructBLIP's form) reads the question in its Q-Former too; its colour words get a
network of their own in the same way, so the query tokens look for the colour the question names.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.colours import NAMED_COLOURS, colour_rgb
from doremi_bt.vlm.dataset import COLORS
from doremi_bt.vlm.image_features import is_question_conditioned

FOURIER_BANDS = (1.0, 2.0, 4.0)  # colour features: rgb, then sin/cos of pi * band * rgb
STATE_FILE = "colour_words.safetensors"  # the colour networks beside a checkpoint (to resume)
QFORMER_PREFIX = "qformer."  # the Q-Former's colour network's weights in STATE_FILE


def colour_features(rgb: torch.Tensor) -> torch.Tensor:
    waves = [f(np.pi * band * rgb) for band in FOURIER_BANDS for f in (torch.sin, torch.cos)]
    return torch.cat([rgb, *waves], dim=-1)


class ColourWordEmbedding(torch.nn.Module):
    """A token embedding (OPT's, or the Q-Former's) with the colour words' rows computed from their colours.

    ``row_rgb`` (rows, len(COLORS), 3), when set, gives the colour each slot word stands for in
    each input row; otherwise a colour word stands for its lexicon colour."""

    slot_of_token: torch.Tensor  # (vocab,) the slot a token names, -1 for none
    rgb_of_token: torch.Tensor  # (vocab, 3) a colour word's lexicon colour
    is_colour: torch.Tensor  # (vocab,) bool

    def __init__(self, table: torch.nn.Embedding, tokenizer: Any, seed: int) -> None:
        super().__init__()
        self.table = table
        vocab, hidden = table.weight.shape
        width = colour_features(torch.zeros(1, 3)).shape[-1]
        generator = torch.Generator().manual_seed(seed + 7)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(width, 4 * width), torch.nn.GELU(), torch.nn.Linear(4 * width, hidden)
        )
        with torch.no_grad():
            for layer in (cast(torch.nn.Linear, self.net[0]), cast(torch.nn.Linear, self.net[2])):
                layer.weight.copy_(torch.randn(layer.weight.shape, generator=generator) * 0.1)
                layer.bias.zero_()
        slot = torch.full((vocab,), -1, dtype=torch.long)
        lexicon = torch.zeros(vocab, 3)
        colour = torch.zeros(vocab, dtype=torch.bool)
        for word in NAMED_COLOURS:
            token = int(tokenizer.convert_tokens_to_ids(word))
            if token == tokenizer.unk_token_id:
                continue
            colour[token] = True
            lexicon[token] = torch.from_numpy(colour_rgb(word))
            if word in COLORS:
                slot[token] = COLORS.index(word)
        self.register_buffer("slot_of_token", slot, persistent=False)
        self.register_buffer("rgb_of_token", lexicon, persistent=False)
        self.register_buffer("is_colour", colour, persistent=False)
        self.row_rgb: torch.Tensor | None = None

    @property
    def weight(self) -> torch.nn.Parameter:  # what OPT ties its output layer to
        return cast(torch.nn.Parameter, self.table.weight)

    def forward(self, input_ids: torch.Tensor) -> torch.Tensor:
        out = cast(torch.Tensor, self.table(input_ids))
        colour = self.is_colour[input_ids]
        if not bool(colour.any()):
            return out
        rgb = self.rgb_of_token[input_ids]
        if self.row_rgb is not None:
            slot = self.slot_of_token[input_ids]
            rows = torch.arange(input_ids.shape[0]).unsqueeze(1).expand_as(slot)
            drawn = self.row_rgb[rows, slot.clamp(min=0)]
            rgb = torch.where((slot >= 0).unsqueeze(-1), drawn, rgb)
        computed = cast(torch.Tensor, self.net(colour_features(rgb)))
        return torch.where(colour.unsqueeze(-1), computed.to(out.dtype), out)

    def bake(self) -> None:
        """Write each lexicon colour word's computed row into the plain table."""
        with torch.no_grad():
            tokens = torch.nonzero(self.is_colour).flatten()
            self.table.weight[tokens] = self.net(colour_features(self.rgb_of_token[tokens]))


ALIGNMENT_TEMPERATURE = 0.1


def alignment_loss(model: Any, image_tokens: torch.Tensor, rgb: torch.Tensor, valid: torch.Tensor) -> Any:
    """Each image token that describes a block (``image_tokens`` (B, K, hidden), the language
    model's inputs) should be nearer the embedding of that block's colour word than of the other
    blocks' colours in the same image: the question's colour then finds its block by content.
    ``rgb`` (B, K, 3) are the blocks' drawn colours, ``valid`` (B, K) which tokens describe one."""
    embedding = model.language_model.get_input_embeddings()
    if not isinstance(embedding, ColourWordEmbedding) or int(valid.sum(1).max()) < 2:
        return image_tokens.sum() * 0.0
    words = torch.nn.functional.normalize(embedding.net(colour_features(rgb)), dim=-1)
    tokens = torch.nn.functional.normalize(image_tokens, dim=-1)
    similarity = torch.einsum("bkh,bjh->bkj", tokens, words) / ALIGNMENT_TEMPERATURE
    similarity = similarity.masked_fill(~valid.unsqueeze(1), float("-inf"))
    rows = valid & (valid.sum(1, keepdim=True) >= 2)  # one block alone has nothing to tell apart
    target = torch.arange(valid.shape[1]).expand_as(valid)
    return torch.nn.functional.cross_entropy(similarity[rows], target[rows])


def _readers(model: Any) -> list[tuple[str, Any]]:
    """The modules that embed question words, with the prefix of their colour network's saved
    weights: the language model, and the Q-Former where it reads the question."""
    readers = [("", model.language_model)]
    if is_question_conditioned(model):
        readers.append((QFORMER_PREFIX, model.qformer))
    return readers


def _installed(model: Any) -> list[tuple[str, Any, ColourWordEmbedding]]:
    return [
        (prefix, reader, embedding)
        for prefix, reader in _readers(model)
        if isinstance(embedding := reader.get_input_embeddings(), ColourWordEmbedding)
    ]


def install(model: Any, tokenizer: Any, seed: int) -> ColourWordEmbedding:
    """Put a colour-word embedding in front of each reader of the question (training); returns
    the language model's."""
    for offset, (_, reader) in enumerate(_readers(model)):
        current = reader.get_input_embeddings()
        if not isinstance(current, ColourWordEmbedding):
            reader.set_input_embeddings(ColourWordEmbedding(current, tokenizer, seed + 10 * offset))
    return cast(ColourWordEmbedding, model.language_model.get_input_embeddings())


@contextmanager
def plain_embeddings(model: Any) -> Any:
    """Within: the colour rows baked and the plain tables in place (save_pretrained writes an
    ordinary checkpoint); afterwards the colour-word embeddings are back."""
    installed = _installed(model)
    for _, reader, embedding in installed:
        embedding.bake()
        reader.set_input_embeddings(embedding.table)
    try:
        yield
    finally:
        for _, reader, embedding in installed:
            reader.set_input_embeddings(embedding)


@contextmanager
def slot_colours(model: Any, row_rgb: torch.Tensor | None) -> Any:
    """Within: slot words in input row i stand for the colours ``row_rgb[i]`` (the Q-Former's
    question rows are the language model's)."""
    installed = _installed(model)
    for _, _, embedding in installed:
        embedding.row_rgb = row_rgb
    try:
        yield
    finally:
        for _, _, embedding in installed:
            embedding.row_rgb = None


def save_state(model: Any, folder: str | Path) -> None:
    from safetensors.torch import save_file

    state = {
        prefix + k: v.detach().contiguous()
        for prefix, _, embedding in _installed(model)
        for k, v in embedding.net.state_dict().items()
    }
    if state:
        save_file(state, str(Path(folder) / STATE_FILE))


def load_state(model: Any, folder: str | Path) -> bool:
    """Restore the colour networks saved beside a checkpoint; False when there are none. Raises
    ConfigError when the file lacks one of this model's (a Q-Former's beside a BLIP-2 run's)."""
    from safetensors.torch import load_file

    path = Path(folder) / STATE_FILE
    installed = _installed(model)
    if not path.is_file() or not installed:
        return False
    saved = load_file(str(path))
    for prefix, _, embedding in installed:
        part = {
            k[len(prefix) :]: v
            for k, v in saved.items()
            if k.startswith(prefix) and (prefix or not k.startswith(QFORMER_PREFIX))
        }
        if not part:
            reader = "Q-Former" if prefix else "language model"
            raise ConfigError(
                f"{str(path)!r} holds no colour network for the {reader}; accepted: the file a "
                "train run of this model's form saved beside it"
            )
        embedding.net.load_state_dict(part)
    return True
