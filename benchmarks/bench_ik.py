"""IK solve time per back-end over random reachable tool poses.

Targets: joint configurations near the home posture, kept when the tool points down (within 20°)
over the workspace, forward kinematics taken as the target; each solve starts from the home pose.

    .venv/bin/python benchmarks/bench_ik.py [--targets 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from robots.arm_world import HOME_Q, WORKSPACE_X_M, WORKSPACE_Y_M
from robots.ik import IK_BACKENDS, IKSolver, Pose, make_ik


def sample_targets(fk: IKSolver, n: int, rng: np.random.Generator) -> list[Pose]:
    span = np.array([1.2, 0.8, 1.0, 1.0, 0.3, 1.5])  # [rad] around HOME_Q
    targets: list[Pose] = []
    while len(targets) < n:
        q = np.clip(HOME_Q + rng.uniform(-span, span), fk.lower, fk.upper)
        pose = fk.forward_kinematics(q)
        x, y, z = pose.position
        if (
            -pose.rotation[2, 2] > np.cos(np.radians(20))
            and WORKSPACE_X_M[0] <= x <= WORKSPACE_X_M[1]
            and WORKSPACE_Y_M[0] <= y <= WORKSPACE_Y_M[1]
            and 0.02 <= z <= 0.4
        ):
            targets.append(pose)
    return targets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    solvers = {name: make_ik(name) for name in IK_BACKENDS}
    targets = sample_targets(solvers["pinocchio"], args.targets, np.random.default_rng(args.seed))
    for solver in solvers.values():  # warm up (imports, first-call caches)
        solver.solve(targets[0], HOME_Q)
    print(f"IK solve time, {len(targets)} random reachable targets, start from home pose")
    header = (
        f"{'backend':<10} {'median ms':>10} {'p90 ms':>8} {'max ms':>8} {'converged':>10} "
        f"{'iters med':>9} {'pos err max mm':>14} {'rot err max deg':>15}"
    )
    print(header)
    print("-" * len(header))
    for name, solver in solvers.items():
        times, iters, pos, rot, ok = [], [], [], [], 0
        for target in targets:
            start = time.perf_counter()
            result = solver.solve(target, HOME_Q)
            times.append(time.perf_counter() - start)
            iters.append(result.iterations)
            pos.append(result.position_error_m)
            rot.append(result.orientation_error_rad)
            ok += result.converged
        ms = np.array(times) * 1e3
        print(
            f"{name:<10} {np.median(ms):>10.3f} {np.percentile(ms, 90):>8.3f} {ms.max():>8.3f} "
            f"{ok:>5}/{len(targets):<4} {np.median(iters):>9.0f} {max(pos) * 1e3:>14.4f} "
            f"{np.degrees(max(rot)):>15.4f}"
        )


if __name__ == "__main__":
    main()
