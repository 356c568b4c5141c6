"""The humanoid's learned detector in the loop: DoReMi moves the box (the task's defaults) and
avoids obstacles at density 0.3 with the detector before and after fine-tuning, beside the
oracle, over the same seeds (issue: within 10 points of the oracle).

    .venv/bin/python benchmarks/bench_humanoid_loop.py              # bundled weights, 10 seeds
    .venv/bin/python benchmarks/bench_humanoid_loop.py --detector "blip2:out/hum/model" --seeds 4
"""

from __future__ import annotations

from loop_cases import Cases, loop_main

CASES: Cases = {
    "move-box (defaults)": ("move-box", {}),
    "obstacle-avoidance, density 0.3": ("obstacle-avoidance", {"density": 0.3}),
}


if __name__ == "__main__":
    loop_main(CASES, __doc__, "vlm:finetuned=0;vlm")
