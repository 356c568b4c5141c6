"""Does the learned detector ground stacks it was never shown? DoReMi stacks 4 blocks in orders
made only of held-out colour pairs, in orders with colours the training never showed, and the
default 4-block stack, with the learned detector beside the oracle, over the same seeds.

    .venv/bin/python benchmarks/bench_grounding.py                    # 10 seeds, bundled weights
    .venv/bin/python benchmarks/bench_grounding.py --detector blip2:out/vlm/model --seeds 10
"""

from __future__ import annotations

from loop_cases import Cases, loop_main

CASES: Cases = {
    "held-out pairs only (green,blue,yellow,brown)": ("stack", {"order": "green,blue,yellow,brown"}),
    "unseen colours (orange,red,cyan,blue)": ("stack", {"order": "orange,red,cyan,blue"}),
    "unseen colours (purple,yellow,pink,green)": ("stack", {"order": "purple,yellow,pink,green"}),
    "unseen colours (brown,orange,blue,purple)": ("stack", {"order": "brown,orange,blue,purple"}),
    "default 4 blocks (--blocks 4)": ("stack", {"blocks": 4}),
}


if __name__ == "__main__":
    loop_main(CASES, __doc__, "vlm")
