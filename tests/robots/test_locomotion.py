"""The roboschool running policy: weights from the installed wheel, the observation layout, plug-ins."""

import math

import numpy as np
import pytest
import torch

from doremi_bt.errors import ConfigError
from robots.humanoid_world import CONTROL_DT_S, HumanoidWorld, HumanoidWorldConfig
from robots.locomotion import (
    ACTION_DIM,
    JOINT_NAMES,
    OBSERVATION_DIM,
    HumanoidState,
    LocomotionPolicy,
    WalkCommand,
    installed_policy_file,
    read_policy_weights,
    roboschool_observation,
)
from robots.policy_loading import load_policy
from robots.torch_policy import RoboschoolPolicy, RunningMLP, TorchPolicy


@pytest.fixture(scope="module")
def world():
    with HumanoidWorld(HumanoidWorldConfig()) as w:
        yield w


def test_weights_are_read_from_the_installed_wheel_as_literals():
    path = installed_policy_file()
    assert path.name == "enjoy_TF_HumanoidFlagrunHarderBulletEnv_v1_2017jul.py"
    weights = read_policy_weights()
    assert weights["weights_dense1_w"].shape == (OBSERVATION_DIM, 256)
    assert weights["weights_final_b"].shape == (ACTION_DIM,)
    assert float(np.abs(weights["weights_dense2_w"]).sum()) > 1.0  # real numbers, not zeros


def test_the_torch_module_computes_the_reference_mlp():
    weights = read_policy_weights()
    module = RunningMLP.from_installed_file()
    x = np.random.default_rng(3).normal(size=(5, OBSERVATION_DIM)).astype(np.float32)
    # The script's SmallReactivePolicy.act, re-derived: relu(x W1 + b1) -> relu(. W2 + b2) -> . W3 + b3.
    hidden = np.maximum(x @ weights["weights_dense1_w"] + weights["weights_dense1_b"], 0)
    hidden = np.maximum(hidden @ weights["weights_dense2_w"] + weights["weights_dense2_b"], 0)
    expected = hidden @ weights["weights_final_w"] + weights["weights_final_b"]
    with torch.no_grad():
        got = module(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)


def _state(**overrides):
    lower = np.linspace(-1.0, -0.2, ACTION_DIM)
    upper = np.linspace(0.3, 1.5, ACTION_DIM)
    fields = dict(
        torso_position_m=(2.0, -1.0, 1.05),
        torso_rpy_rad=(0.05, -0.1, math.pi / 2),
        torso_velocity_m_s=(0.0, 2.0, -0.3),
        joint_positions_rad=lower.copy(),
        joint_velocities_rad_s=np.arange(ACTION_DIM, dtype=float),
        joint_lower_rad=lower,
        joint_upper_rad=upper,
        feet_contact=(1.0, 0.0),
    )
    fields.update(overrides)
    return HumanoidState(**fields)


def test_observation_builder_matches_the_reference_layout_slot_by_slot():
    state = _state()
    # Target straight ahead of a robot facing +y: bearing 0 -> sin 0, cos 1.
    obs = roboschool_observation(state, WalkCommand((2.0, 9.0)))
    assert obs.shape == (44,) and obs.dtype == np.float32
    assert obs[0] == pytest.approx(1.05 - 0.8)
    assert obs[1] == pytest.approx(0.0, abs=1e-6) and obs[2] == pytest.approx(1.0)
    # Moving +y while facing +y is forward speed 2 m/s in the yaw frame: 0.3 * (2, 0, -0.3).
    np.testing.assert_allclose(obs[3:6], [0.6, 0.0, -0.09], atol=1e-6)
    np.testing.assert_allclose(obs[6:8], [0.05, -0.1], atol=1e-6)
    np.testing.assert_allclose(obs[8:42:2], -1.0, atol=1e-6)  # every joint at its lower limit
    np.testing.assert_allclose(obs[9:42:2], np.clip(0.1 * np.arange(ACTION_DIM), -5, 5), atol=1e-6)
    np.testing.assert_allclose(obs[42:44], [1.0, 0.0])
    # A target to the robot's left (-x of a robot facing +y... is its right): bearing -90°.
    right = roboschool_observation(state, WalkCommand((9.0, -1.0)))
    assert right[1] == pytest.approx(-1.0) and right[2] == pytest.approx(0.0, abs=1e-6)
    upper = roboschool_observation(
        _state(joint_positions_rad=state.joint_upper_rad.copy()), WalkCommand((2, 9))
    )
    np.testing.assert_allclose(upper[8:42:2], 1.0, atol=1e-6)
    slowed = roboschool_observation(state, WalkCommand((2.0, 9.0), slowdown=1.5))
    assert slowed[3] == pytest.approx(0.9)
    fast = _state(joint_velocities_rad_s=np.full(ACTION_DIM, 100.0))
    assert roboschool_observation(fast, WalkCommand((2, 9)))[9] == pytest.approx(5.0)  # clipped to ±5


def test_the_world_feeds_the_builder_the_measured_state(world):
    world.reset(np.random.default_rng(0))
    world.set_torso_pose((0.0, 0.0, 1.4), (0.0, 0.0, 0.7), velocity_m_s=(1.0, 0.5, 0.0))
    world.set_joint_state(world.state().joint_lower_rad, np.zeros(ACTION_DIM))
    state = world.state()
    assert state.yaw_rad == pytest.approx(0.7, abs=1e-6)
    obs = roboschool_observation(state, WalkCommand((100.0, 0.0)))
    np.testing.assert_allclose(obs[8:42:2], -1.0, atol=1e-5)
    vx = math.cos(0.7) * 1.0 + math.sin(0.7) * 0.5
    assert obs[3] == pytest.approx(0.3 * vx, abs=1e-5)
    assert len(JOINT_NAMES) == 17


def test_the_policy_keeps_the_humanoid_up_for_30_s_of_straight_running(world):
    world.reset(np.random.default_rng(11))
    start = world.torso_position()
    for _ in range(round(30.0 / CONTROL_DT_S)):
        world.walk_towards((1000.0, 0.0))
        world.step()
    assert not world.fallen
    assert world.torso_position()[2] > 0.8
    travelled = world.torso_position()[0] - start[0]
    assert travelled > 50.0, f"only {travelled:.1f} m in 30 s"  # ~2.7 m/s measured


@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
def test_a_torchscript_policy_plugs_in_and_acts_like_the_module(tmp_path):
    scripted = torch.jit.script(RunningMLP.from_installed_file())
    path = tmp_path / "policy.pt"
    scripted.save(str(path))
    user = load_policy(f"torchscript:{path}")
    reference = RoboschoolPolicy()
    state, command = _state(), WalkCommand((5.0, 5.0))
    np.testing.assert_allclose(user.act(state, command), reference.act(state, command), atol=1e-5)
    assert isinstance(user, LocomotionPolicy)


def test_a_custom_observation_builder_reaches_the_module():
    seen = []

    class Velocity(torch.nn.Module):
        def forward(self, x):
            return torch.tanh(x[:, :ACTION_DIM])

    def command_first(state, command):
        seen.append(command)
        return np.concatenate([[command.slowdown], np.zeros(ACTION_DIM - 1)]).astype(np.float32)

    action = TorchPolicy(Velocity(), command_first).act(_state(), WalkCommand((1, 1), 2.0))
    assert action[0] == pytest.approx(math.tanh(2.0)) and len(seen) == 1


def test_bad_policy_specs_and_commands_are_refused():
    with pytest.raises(ConfigError, match="accepted: roboschool"):
        load_policy("mujoco-menagerie")
    with pytest.raises(ConfigError, match="not found"):
        load_policy("torchscript:/no/such/policy.pt")
    with pytest.raises(ConfigError, match="slowdown"):
        WalkCommand((1.0, 1.0), slowdown=0.5)
    with pytest.raises(ConfigError, match="threads"):
        TorchPolicy(RunningMLP(), threads=0)
