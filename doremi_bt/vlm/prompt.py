"""The paper's yes/no question and the language-model inputs built from it, for any BLIP-2 tokenizer.

Inputs are built by hand rather than with ``Blip2Processor``: every row holds exactly
``num_query_tokens`` image-token ids at its front (with one fewer, ``masked_scatter`` silently
shifts image embeddings between rows), rows are left-padded so the next-token logits of every row
sit in the last position, and the tokenizer's vocabulary is never changed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from doremi_bt.errors import DetectorError
from doremi_bt.facts import as_clause

YES_FORMS = ("Yes", " Yes", "yes", " yes")
NO_FORMS = ("No", " No", "no", " no")


def question_for(constraint: str) -> str:
    """The paper's question: "Question: Is the robot is holding red block satisfied? Answer:"."""
    return f"Question: Is {as_clause(constraint).rstrip('.')} satisfied? Answer:"


def answer_token_ids(tokenizer: Any) -> tuple[list[int], list[int]]:
    """First-token ids of the ways a tokenizer spells Yes and No (case and leading space vary)."""
    found: list[list[int]] = []
    for forms, word in ((YES_FORMS, "yes"), (NO_FORMS, "no")):
        ids: list[int] = []
        for form in forms:
            pieces = tokenizer(form, add_special_tokens=False)["input_ids"]
            if not pieces:
                continue
            first = int(pieces[0])
            decoded = tokenizer.decode([first]).strip().lower()
            if decoded == word and first != tokenizer.unk_token_id and first not in ids:
                ids.append(first)
        if not ids:
            raise DetectorError(
                f"the tokenizer has no token for {word!r} (tried {list(forms)}); a BLIP-2 detector scores "
                "the next token Yes against No, so the tokenizer must spell both"
            )
        found.append(ids)
    return found[0], found[1]


def encode_questions(
    tokenizer: Any, texts: Sequence[str], num_query_tokens: int, image_token_id: int, pad_token_id: int
) -> tuple[list[list[int]], list[list[int]]]:
    """Left-padded ``input_ids`` and ``attention_mask`` rows: image tokens, then the question."""
    rows = []
    for text in texts:
        ids = [int(i) for i in tokenizer(text, add_special_tokens=True)["input_ids"]]
        if image_token_id in ids:
            raise DetectorError(f"question {text!r} contains the image token; it may not")
        rows.append([image_token_id] * num_query_tokens + ids)
    width = max(len(row) for row in rows)
    input_ids = [[pad_token_id] * (width - len(row)) + row for row in rows]
    attention = [[0] * (width - len(row)) + [1] * len(row) for row in rows]
    return input_ids, attention
