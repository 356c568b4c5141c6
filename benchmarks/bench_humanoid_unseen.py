"""The humanoid's learned detector on cases its benchmark does not name: a box dropped mid-walk,
denser obstacles and several obstacle slots, beside the oracle over the same
seeds (run them on seeds the other benchmarks do not use, e.g. ``--first-seed 20``).

    .venv/bin/python benchmarks/bench_humanoid_unseen.py --first-seed 20 --detector vlm
"""

from __future__ import annotations

from loop_cases import Cases, loop_main

CASES: Cases = {
    "move-box, a drop at 15 s": ("move-box", {"drop_at_s": 15.0}),
    "obstacle-avoidance, density 0.6": ("obstacle-avoidance", {"density": 0.6}),
    "obstacle-avoidance, density 0.5, 3 slots": ("obstacle-avoidance", {"density": 0.5, "obstacle_slots": 3}),
}


if __name__ == "__main__":
    loop_main(CASES, __doc__, "vlm")
