"""Per-batch latency of the VLM detector: one camera frame, a step's constraints, one call.

The frame is rendered once (rendering is the world's cost, not the detector's); each repeat runs
the detector's whole path — image preprocessing, one vision pass, one batched language-model pass,
Yes/No scoring. Run:
.venv/bin/python benchmarks/bench_vlm.py [--model DIR] [--threads 1] [--views 2] [--traced 0]

This machine's speed varies about 3x from day to day, so the same run also times a fixed torch
workload (``reference_ms``: 24 float32 256 x 256 matrix products on the same threads) and prints the
detector's time as a multiple of it, which compares across days.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from doremi_bt.plan import Constraint
from doremi_bt.vlm.detector import (
    BUNDLED_WEIGHTS,
    DTYPES,
    Blip2Detector,
    DetectorOptions,
    default_dtype,
    default_views,
)
from doremi_bt.vlm.traced import TRACE_AFTER_USES
from robots.arm_world import CAMERA_SIZE_PX, ArmWorld, ArmWorldConfig

CONSTRAINTS = (
    Constraint("The robot is holding green block"),
    Constraint("the green block is on the red block"),
    Constraint("the red block is on the brown block"),
)
TARGET_MS = 10.0


def reference_ms(repeats: int) -> float:
    """Median time of a fixed workload: 24 products of 256 x 256 float32 matrices."""
    import torch

    generator = torch.Generator().manual_seed(0)
    a = torch.randn(256, 256, generator=generator) / 16
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        x = a
        for _ in range(24):
            x = x @ a
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--model", default=str(BUNDLED_WEIGHTS))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--camera-size-px", type=int, default=CAMERA_SIZE_PX)
    parser.add_argument(
        "--dtype",
        default=None,
        choices=DTYPES,
        help="default: as --detector vlm for the bundled weights, else float32",
    )
    parser.add_argument(
        "--views", type=int, default=None, help="default: as --detector vlm for the bundled weights, else 1"
    )
    parser.add_argument(
        "--traced",
        type=int,
        default=None,
        choices=(0, 1),
        help="1: trace at once; 0: the eager transformers modules; default: traced after the warm-up",
    )
    args = parser.parse_args()

    views = args.views if args.views is not None else default_views(args.model)
    dtype = args.dtype or default_dtype(args.model)
    detector = Blip2Detector(
        args.model, DetectorOptions(threads=args.threads, views=views, dtype=dtype, traced=args.traced)
    )
    with ArmWorld(ArmWorldConfig(camera_size_px=args.camera_size_px)) as world:
        world.reset(np.random.default_rng(0))
        frame = world.render_rgb()
    # Warm-up: past the uses after which the default traces a shape, so the figure is the
    # steady state a loop reaches (a single episode's first calls run eager).
    warm_up = TRACE_AFTER_USES + 10 if detector.traced is not None else 10
    for _ in range(warm_up):
        detector.detect(frame, CONSTRAINTS)
    times_ms = []
    reference = []
    for i in range(args.repeats):  # the reference interleaved, so both see the same machine
        start = time.perf_counter()
        detector.detect(frame, CONSTRAINTS)
        times_ms.append((time.perf_counter() - start) * 1e3)
        if i % 10 == 0:
            reference.append(reference_ms(3))
    times_ms.sort()
    path = "traced" if detector.traced is not None and detector.traced.graph_count else "eager"
    reference_median = statistics.median(reference)
    median = statistics.median(times_ms)
    p90 = times_ms[int(0.9 * len(times_ms)) - 1]
    print(
        f"{args.model}: batch of {len(CONSTRAINTS)} constraints on a {args.camera_size_px} px frame, "
        f"{args.threads} thread(s), {views} view(s), {dtype}, {path}: "
        f"median {median:.2f} ms, p90 {p90:.2f} ms, "
        f"min {times_ms[0]:.2f} ms "
        f"over {args.repeats} calls "
        f"(target <= {TARGET_MS:.0f} ms: {'met' if median <= TARGET_MS else 'missed'})"
    )
    print(
        f"fixed reference (24 matrix products 256x256, same threads): median {reference_median:.2f} ms; "
        f"the detector's median is {median / reference_median:.2f}x the reference"
    )


if __name__ == "__main__":
    main()
