"""Both IK back-ends reach random reachable tool poses and agree with each other."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from doremi_bt.errors import ConfigError
from robots.arm_world import HOME_Q, WORKSPACE_X_M, WORKSPACE_Y_M
from robots.assets import TOOL_FRAME, ur5_assets
from robots.ik import IK_BACKENDS, IKResult, IKSolver, MinkIK, PinocchioIK, Pose, make_ik

POSITION_OK_M = 1e-3  # [m]
ORIENTATION_OK_RAD = np.radians(1.0)  # [rad]
N_TARGETS = 24


@pytest.fixture(scope="module")
def solvers() -> dict[str, IKSolver]:
    return {name: make_ik(name) for name in IK_BACKENDS}


def reachable_targets(fk: IKSolver, n: int, seed: int = 7) -> list[tuple[np.ndarray, Pose]]:
    """Joint configurations near the home posture whose tool points down over the workspace."""
    rng = np.random.default_rng(seed)
    span = np.array([1.2, 0.8, 1.0, 1.0, 0.3, 1.5])  # [rad] around HOME_Q
    found: list[tuple[np.ndarray, Pose]] = []
    while len(found) < n:
        q = np.clip(HOME_Q + rng.uniform(-span, span), fk.lower, fk.upper)
        pose = fk.forward_kinematics(q)
        x, y, z = pose.position
        pointing_down = -pose.rotation[2, 2] > np.cos(np.radians(20))
        inside = WORKSPACE_X_M[0] <= x <= WORKSPACE_X_M[1] and WORKSPACE_Y_M[0] <= y <= WORKSPACE_Y_M[1]
        if pointing_down and inside and 0.02 <= z <= 0.4:
            found.append((q, pose))
    return found


def assert_reaches(solver: IKSolver, target: Pose, result: IKResult) -> None:
    reached = solver.forward_kinematics(result.q)
    pos_err, rot_err = reached.distance_to(target)
    assert result.converged, result
    assert pos_err <= POSITION_OK_M and rot_err <= ORIENTATION_OK_RAD, (pos_err, rot_err)
    assert abs(result.position_error_m - pos_err) < 1e-6
    assert np.all(result.q >= solver.lower - 1e-9) and np.all(result.q <= solver.upper + 1e-9)


def test_assets_are_processed_into_the_cache() -> None:
    assets = ur5_assets()
    repo = Path(__file__).resolve().parents[2]
    assert Path(tempfile.gettempdir()) in assets.urdf_path.parents
    assert repo not in assets.urdf_path.parents
    urdf = assets.urdf_path.read_text()
    assert "package://" not in urdf and ".dae" not in urdf
    assert f'link name="{TOOL_FRAME}"' in urdf
    mjcf = assets.mjcf_path.read_text()
    assert f'site name="{TOOL_FRAME}"' in mjcf and "visual" not in mjcf.lower()


def test_backends_satisfy_the_protocol(solvers: dict[str, IKSolver]) -> None:
    assert isinstance(solvers["pinocchio"], PinocchioIK)
    assert isinstance(solvers["mink"], MinkIK)
    for solver in solvers.values():
        assert isinstance(solver, IKSolver)
        assert solver.name in repr(solver).lower() or type(solver).__name__ in repr(solver)


def test_forward_kinematics_agree(solvers: dict[str, IKSolver]) -> None:
    rng = np.random.default_rng(3)
    pin_ik, mink_ik = solvers["pinocchio"], solvers["mink"]
    for _ in range(20):
        q = rng.uniform(pin_ik.lower, pin_ik.upper)
        pos_err, rot_err = pin_ik.forward_kinematics(q).distance_to(mink_ik.forward_kinematics(q))
        assert pos_err < 1e-6 and rot_err < 1e-6


@pytest.mark.parametrize("name", IK_BACKENDS)
def test_reaches_random_reachable_poses_from_home(solvers: dict[str, IKSolver], name: str) -> None:
    solver = solvers[name]
    for _, target in reachable_targets(solvers["pinocchio"], N_TARGETS):
        assert_reaches(solver, target, solver.solve(target, HOME_Q))


def test_backends_agree_from_the_same_nearby_seed(solvers: dict[str, IKSolver]) -> None:
    rng = np.random.default_rng(11)
    pin_ik, mink_ik = solvers["pinocchio"], solvers["mink"]
    for q_true, target in reachable_targets(pin_ik, 20, seed=5):
        seed = q_true + rng.normal(0.0, 0.1, 6)
        a, b = pin_ik.solve(target, seed), mink_ik.solve(target, seed)
        assert_reaches(pin_ik, target, a)
        assert_reaches(mink_ik, target, b)
        pos_err, rot_err = pin_ik.forward_kinematics(a.q).distance_to(mink_ik.forward_kinematics(b.q))
        assert pos_err <= POSITION_OK_M and rot_err <= ORIENTATION_OK_RAD
        # Same start near the answer: same branch, so the joint vectors agree too.
        np.testing.assert_allclose(a.q, b.q, atol=1e-2)


def test_unreachable_target_reports_not_converged(solvers: dict[str, IKSolver]) -> None:
    far = Pose(np.array([2.0, 0.0, 0.1]), np.diag([1.0, -1.0, -1.0]))
    for solver in solvers.values():
        result = solver.solve(far, HOME_Q)
        assert not result.converged
        assert result.position_error_m > 0.5
        assert np.all(result.q >= solver.lower - 1e-9) and np.all(result.q <= solver.upper + 1e-9)


def test_pose_accepts_quaternion_and_is_read_only() -> None:
    pose = Pose(
        np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    )  # 90 deg about z
    np.testing.assert_allclose(pose.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    with pytest.raises(ValueError):
        pose.position[0] = 1.0
    with pytest.raises(ConfigError, match="3x3"):
        Pose(np.zeros(3), np.eye(2))
    assert "Pose(position=[0.1000, 0.2000, 0.3000] m" in repr(pose)


def test_unknown_backend_lists_accepted_names() -> None:
    with pytest.raises(ConfigError, match="'pinocchio', 'mink'"):
        make_ik("ikfast")
