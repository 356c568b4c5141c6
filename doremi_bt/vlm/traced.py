"""The detector's scoring path replayed as TorchScript graphs on the CPU.

A call of the bundled model is a few hundred small tensor operations; on one CPU thread, Python's
dispatch of each through the transformers modules costs about a third of the call. Here the two
halves of the path — pixels of the views to the averaged image tokens, and image tokens with the
question rows to Yes-minus-No log-odds — are recorded once per input shape with
``torch.jit.trace``, frozen and replayed: the same operations on the same weights, so the same
answers (tests/test_traced.py compares them with the eager path).

A trace holds the shapes it was recorded with, so the question rows are padded to a power of two
(at least ``MIN_ROWS``), extra rows repeating the last (which leaves every tensor's range, and so
the int8 layers' dynamic scales, as they were) and dropped after; the width is left as it is
(more padding would change those scales, and the int8 answers with them).

A trace costs 0.3-0.4 s and saves 1-2.5 ms a call, so by default a shape is traced once it has
been used ``TRACE_AFTER_USES`` times (until then its calls run the same functions eagerly): a single
episode, a hundred calls, traces nothing and costs what it did, while a benchmark, an episode
loop or a long-running robot pays at most about twice the break-even. ``traced=1`` traces every
shape at its first use. Each detector keeps its own graphs (the spec-built detectors are loaded
once per process, ``load_detector``, so an episode loop's count runs on across episodes).

A graph holds the weights as they were when it was traced and runs no module hooks: with a
forward hook registered on the model the call goes the eager way, and a model changed in place
needs ``TracedScoring.forget()``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

from doremi_bt.vlm.image_features import features_of_views

MIN_ROWS = 4  # question rows are padded to a power of two, at least this many
MAX_GRAPHS = 16  # kept per detector (2-18 MB each); past this the oldest go
TRACE_AFTER_USES = 200  # a trace (0.3-0.4 s) is recouped in ~150-350 calls of its shape


class TracingUnavailable(RuntimeError):
    """``torch.jit`` could not trace this model (deprecated upstream since torch 2.10; the pinned
    torch 2.13 has it): the caller runs the eager modules instead."""


def padded_rows(rows: int) -> int:
    size = MIN_ROWS
    while size < rows:
        size *= 2
    return size


def can_trace(model: Any, device: str) -> bool:
    """Whether the traced path serves this model: a BLIP-2 with a decoder-only language model on
    the CPU (InstructBLIP's Q-Former reads the question; encoder-decoder models are not traced)."""
    config = model.config
    return (
        device == "cpu"
        and str(getattr(config, "model_type", "")) == "blip-2"
        and not bool(getattr(config, "is_encoder_decoder", False))
    )


class _ImageTokens:
    """Pixels of ``views`` shifted copies of one frame -> the averaged language-model inputs, as
    the eager path makes them (``features_of_views``)."""

    def __init__(self, model: Any, views: int) -> None:
        self.model = model
        self.views = views

    def __call__(self, pixel_values: Any) -> Any:
        import torch

        one_frame = torch.zeros(1, dtype=torch.long)
        features, _ = features_of_views(self.model, pixel_values, one_frame, None, self.views)
        return features.pooler_output


class _LogOdds:
    """Image tokens of one frame and its question rows -> Yes-minus-No log-odds per row."""

    def __init__(self, model: Any, score: Callable[..., Any]) -> None:
        from transformers.models.blip_2.modeling_blip_2 import BaseModelOutputWithVisionQformerOutputs

        self.model = model
        self.score = score
        self.outputs = BaseModelOutputWithVisionQformerOutputs

    def __call__(self, tokens: Any, input_ids: Any, attention_mask: Any) -> Any:
        import torch

        features = self.outputs(pooler_output=tokens, vision_outputs=None, qformer_outputs=None)
        index = torch.zeros(input_ids.shape[0], dtype=torch.long)
        return self.score(self.model, features, index, input_ids, attention_mask)


def _as_module(function: Callable[..., Any], model: Any) -> Any:
    """The callable as the ``torch.nn.Module`` that ``torch.jit.trace`` takes."""
    import torch

    class Traceable(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.model = model  # registered, so freezing folds its weights into the graph

        def forward(self, *inputs: Any) -> Any:
            return function(*inputs)

    return Traceable().eval()


class TracedScoring:
    """``log_odds(pixel_values, input_ids, attention_mask)`` for one frame's views and its
    question rows, through a graph per shape once that shape has been used ``trace_after`` times."""

    def __init__(
        self, model: Any, views: int, score: Callable[..., Any], trace_after: int = TRACE_AFTER_USES
    ) -> None:
        self.model = model
        self.trace_after = trace_after  # eager uses of a shape before it is traced (0: at once)
        self._modules = list(model.modules())  # walked once: the hook check runs every call
        self._graphs: dict[tuple[Any, ...], Any] = {}
        self._uses: dict[tuple[Any, ...], int] = {}
        self._image = _ImageTokens(model, views)
        self._log_odds = _LogOdds(model, score)

    def log_odds(self, pixel_values: Any, input_ids: Any, attention_mask: Any) -> Any:
        import torch

        image_key = ("image", tuple(pixel_values.shape))
        if self._due(image_key):
            tokens = self._graph(image_key, self._image, (pixel_values,))
        else:
            tokens = self._image(pixel_values)
        rows, width = input_ids.shape
        extra = padded_rows(rows) - rows
        rows_key = ("log-odds", tuple(tokens.shape), rows + extra, width)
        if not self._due(rows_key):  # the rows as they are: padding them costs an eager call
            return self._log_odds(tokens, input_ids, attention_mask)
        ids, mask = input_ids, attention_mask
        if extra:
            ids = torch.cat([ids, ids[-1:].expand(extra, -1)])
            mask = torch.cat([mask, mask[-1:].expand(extra, -1)])
        return self._graph(rows_key, self._log_odds, (tokens, ids, mask))[:rows]

    def _due(self, key: tuple[Any, ...]) -> bool:
        """Whether calls of this shape run a graph: traced already, or used often enough now."""
        if key in self._graphs:
            return True
        uses = self._uses.get(key, 0)
        if uses < self.trace_after:
            self._uses[key] = uses + 1
            return False
        return True

    def _graph(self, key: tuple[Any, ...], function: Callable[..., Any], inputs: Sequence[Any]) -> Any:
        graph = self._graphs.get(key)
        if graph is None:
            from transformers.utils import logging as transformers_logging

            verbosity = transformers_logging.get_verbosity()
            transformers_logging.set_verbosity_error()  # type: ignore[no-untyped-call]  # notes the tracer sets off
            try:
                graph = self._trace(function, inputs)
            finally:
                transformers_logging.set_verbosity(verbosity)
            if len(self._graphs) >= MAX_GRAPHS:
                del self._graphs[next(iter(self._graphs))]
            self._graphs[key] = graph
        return graph(*inputs)

    def hooked(self) -> bool:
        """Whether a forward hook is registered on the model, one of its modules, or globally: a
        traced graph would not run it, so the call must go the eager way."""
        from torch.nn.modules import module as torch_module

        if torch_module._global_forward_hooks or torch_module._global_forward_pre_hooks:
            return True
        return any(m._forward_hooks or m._forward_pre_hooks for m in self._modules)

    def forget(self) -> None:
        """Drop the traced graphs and the use counts (after the weights were changed in place)."""
        self._graphs.clear()
        self._uses.clear()

    @property
    def graph_count(self) -> int:
        return len(self._graphs)

    def _trace(self, function: Callable[..., Any], inputs: Sequence[Any]) -> Any:
        import torch

        with warnings.catch_warnings():
            # The tracer warns where transformers reads a shape as a Python number (each graph is
            # only replayed on inputs of the shape it was traced with), and transformers where the
            # tracer reads its deprecated attributes.
            warnings.simplefilter("ignore")
            module = _as_module(function, self.model)
            try:
                traced = torch.jit.trace(module, tuple(inputs), check_trace=False)  # type: ignore[no-untyped-call]
                return torch.jit.freeze(traced)
            except (AttributeError, RuntimeError, TypeError) as error:
                raise TracingUnavailable(f"{type(error).__name__}: {str(error).splitlines()[0]}") from None
