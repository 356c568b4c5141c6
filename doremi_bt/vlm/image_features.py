"""The image tokens the language model reads: per image (BLIP-2), or per question (InstructBLIP).

BLIP-2's Q-Former sees only the image, so the questions on one image share its tokens.
InstructBLIP's Q-Former also reads the question, its query tokens attending to the question's
words beside the image, so each question row gets tokens of its own; the vision tower still
runs once per image. Training (stages 2 and 3), evaluation and the detector all build the
tokens here, from the vision tower's outputs, so a model is scored the way it was taught.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

INSTRUCTBLIP = "instructblip"  # the config's model_type of a question-conditioned model


def is_question_conditioned(model_or_config: Any) -> bool:
    """Whether the model (or its config) has a Q-Former that reads the question (InstructBLIP)."""
    config = getattr(model_or_config, "config", model_or_config)
    return str(getattr(config, "model_type", "")) == INSTRUCTBLIP


def qformer_inputs(qformer_tokenizer: Any, questions: Sequence[str]) -> dict[str, Any]:
    """The Q-Former's ``input_ids`` and ``attention_mask`` for the questions, right-padded."""
    encoded = qformer_tokenizer(list(questions), padding=True, padding_side="right", return_tensors="pt")
    return {"input_ids": encoded["input_ids"], "attention_mask": encoded["attention_mask"]}


def image_features(
    model: Any, vision_embeds: Any, image_index: Any, questions: dict[str, Any] | None = None
) -> tuple[Any, Any]:
    """``(features, index)`` for ``score_questions`` from the vision tower's outputs of N images
    (N, T, hidden), where question row ``i`` asks about image ``image_index[i]``.

    Without ``questions`` (BLIP-2) the features are per image and the index is returned as it
    came; with them (InstructBLIP: ``qformer_inputs`` of each row's question) the features are
    per row and the index is ``0..rows-1``.
    """
    import torch
    from transformers.models.blip_2.modeling_blip_2 import BaseModelOutputWithVisionQformerOutputs

    if questions is not None:
        vision_embeds = vision_embeds.index_select(0, image_index)
    count = vision_embeds.shape[0]
    query = model.query_tokens.expand(count, -1, -1)
    image_mask = torch.ones(vision_embeds.shape[:-1], dtype=torch.long, device=vision_embeds.device)
    if questions is None:
        out = model.qformer(
            query_embeds=query, encoder_hidden_states=vision_embeds, encoder_attention_mask=image_mask
        )
    else:
        query_mask = torch.ones(query.shape[:-1], dtype=torch.long, device=vision_embeds.device)
        out = model.qformer(
            input_ids=questions["input_ids"],
            attention_mask=torch.cat([query_mask, questions["attention_mask"]], dim=1),
            query_embeds=query,
            encoder_hidden_states=vision_embeds,
            encoder_attention_mask=image_mask,
        )
        image_index = torch.arange(count, device=vision_embeds.device)
    tokens = out[0][:, : query.shape[1]]  # InstructBLIP's output holds the question's tokens after them
    features = BaseModelOutputWithVisionQformerOutputs(
        pooler_output=model.language_projection(tokens), qformer_outputs=out
    )
    return features, image_index


def features_of_pixels(
    model: Any, pixel_values: Any, image_index: Any, questions: dict[str, Any] | None = None
) -> tuple[Any, Any]:
    """As :func:`image_features`, from pixels: one vision pass per image."""
    if questions is None:  # BLIP-2's own path, as the bundled weights were trained
        return model.get_image_features(pixel_values=pixel_values, return_dict=True), image_index
    vision = model.vision_model(pixel_values=pixel_values).last_hidden_state
    return image_features(model, vision, image_index, questions)


def mean_over_views(features: Any, views: int) -> Any:
    """Features of ``views * N`` view-major rows -> those of the N rows, averaged."""
    if views == 1:
        return features
    pooled = features.pooler_output
    mean = pooled.view(views, pooled.shape[0] // views, *pooled.shape[1:]).mean(0)
    return type(features)(pooler_output=mean, vision_outputs=None, qformer_outputs=None)


def features_of_views(
    model: Any, pixel_values: Any, image_index: Any, questions: dict[str, Any] | None = None, views: int = 1
) -> tuple[Any, Any]:
    """As :func:`features_of_pixels`, from ``views`` shifted copies of N frames (``pixel_values``
    view-major, ``views * N``), the language model's tokens averaged over the copies: per image
    for BLIP-2, per question row for InstructBLIP (each row asked of every copy of its image)."""
    import torch

    if questions is not None and views > 1:  # each question row once per copy, view-major
        count = pixel_values.shape[0] // views
        image_index = torch.cat([image_index + view * count for view in range(views)])
        questions = {name: tensor.repeat(views, 1) for name, tensor in questions.items()}
    features, index = features_of_pixels(model, pixel_values, image_index, questions)
    if questions is not None:  # per-row features: the first copy's rows index the averaged ones
        index = index[: index.shape[0] // views]
    return mean_over_views(features, views), index
