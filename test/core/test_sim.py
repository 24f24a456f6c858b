"""Simulator: plant, oracle tracker, protocol sampling and rollout."""

import numpy as np
import pytest

from rcm_control import linalg as L
from rcm_control.controllers import ControllerConfig
from rcm_control.controllers.chain import BatchChain
from rcm_control.exceptions import (
    ConfigError,
    InputError,
    JointLimitError,
    NonFiniteError,
    ShapeError,
)
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import imaginary_poses, lumped_transform
from rcm_control.safety import SafetyLimits
from rcm_control.sim.oracle import OracleConfig, OracleTracker, exact_lumped_batch
from rcm_control.sim.plant import KinematicPlant
from rcm_control.sim.protocol import ProtocolConfig, make_episodes, rollout, sampling_bounds


@pytest.fixture(scope="module")
def kin():
    return PsmKinematics.from_config()


@pytest.fixture(scope="module")
def proto():
    return ProtocolConfig.from_yaml()


Q0 = np.array([0.2, -0.3, 0.15, 0.5, 0.1, -0.2])
BIAS = np.array([0.0, 0.2, 0.03, 0.4])


def test_plant_readings_steps_and_limits(kin):
    plant = KinematicPlant(kin, Q0, BIAS, in_view_bias=[0.01, 0.0], jaw=0.3)
    np.testing.assert_allclose(plant.q_read, Q0 - np.r_[BIAS, 0.01, 0.0])
    qd = np.array([0.1, 0, 0, 0, 0, 0])
    plant.step(qd, 0.5, jaw_rate=0.2)
    np.testing.assert_allclose(plant.q_true, Q0 + 0.5 * qd)
    assert plant.jaw == pytest.approx(0.4) and plant.t == pytest.approx(0.5)
    plant.step(np.array([0, 0, 1.0, 0, 0, 0]), 1.0)
    assert plant.q_true[2] == kin.upper[2]
    plant.step(np.zeros(6), 0.1, jaw_rate=-100.0)
    assert plant.jaw == kin.jaw.lower
    T = plant.true_pose("tool_tip")
    np.testing.assert_allclose(T, kin.tip_pose(plant.q_true))


def test_plant_bad_inputs(kin):
    with pytest.raises(JointLimitError):
        KinematicPlant(kin, np.r_[Q0[:2], 0.5, Q0[3:]], BIAS)
    with pytest.raises(ShapeError):
        KinematicPlant(kin, Q0, BIAS[:3])
    plant = KinematicPlant(kin, Q0, BIAS)
    with pytest.raises(NonFiniteError):
        plant.step(np.r_[np.nan, np.zeros(5)], 0.1)
    with pytest.raises(ShapeError):
        plant.step(np.zeros(4), 0.1)
    with pytest.raises(InputError):
        plant.step(np.zeros(6), -0.1)
    kin5 = PsmKinematics.from_config(tool="single_wrist_5dof")
    with pytest.raises(InputError):
        KinematicPlant(kin5, Q0[:5], BIAS, jaw=0.1)


def test_oracle_makes_the_imaginary_chain_exact(kin):
    T_c_b = L.make_transform(L.exp3(np.array([3.0, 0.1, 0.0])), np.array([0.0, 0.01, 0.15]))
    T_c_bminus = T_c_b @ L.make_transform(
        L.exp3(np.array([0.02, 0, 0.01])), np.array([0.003, 0, 0])
    )
    plant = KinematicPlant(kin, Q0, BIAS, in_view_bias=[0.05, -0.02], T_c_b=T_c_b)
    est = OracleTracker(kin, T_c_bminus, T_c_b).update(0.0, plant.q_true, plant.q_read)
    T_c_nb, T_c_tip = imaginary_poses(kin, plant.q_read, est, T_c_bminus)
    np.testing.assert_allclose(T_c_tip, plant.true_pose("tool_tip"), atol=1e-12)
    np.testing.assert_allclose(T_c_nb, plant.true_pose("link4"), atol=1e-12)
    ch = BatchChain(kin)
    T_bminus_b = L.inverse(T_c_bminus) @ T_c_b
    batch = exact_lumped_batch(ch, plant.q_read[None], plant.q_true[None], T_bminus_b)
    np.testing.assert_allclose(
        batch[0], lumped_transform(kin, plant.q_read, plant.q_true, T_bminus_b), atol=1e-12
    )


def test_oracle_latency_rate_and_seeded_noise(kin):
    q1, q2 = Q0, Q0 + np.r_[0.1, 0, 0, 0, 0, 0]
    r1, r2 = q1 - np.r_[BIAS, 0, 0], q2 - np.r_[BIAS, 0, 0]
    late = OracleTracker(kin, np.eye(4), np.eye(4), OracleConfig(latency_s=0.2))
    e0 = late.update(0.0, q1, r1)
    assert late.update(0.1, q2, r2) is e0  # the t = 0.1 measurement is not yet 0.2 s old
    assert late.update(0.2, q2, r2) is e0
    e1 = late.update(0.3, q2, r2)  # now the t = 0.1 one is delivered
    assert e1 is not e0 and not np.allclose(e1.T_bminus_bplus, e0.T_bminus_bplus)
    slow = OracleTracker(kin, np.eye(4), np.eye(4), OracleConfig(rate_hz=5.0))
    a = slow.update(0.0, q1, r1)
    assert slow.update(0.1, q2, r2) is a  # held between measurements
    assert slow.update(0.2, q2, r2) is not a
    with pytest.raises(InputError):
        slow.update(0.1, q1, r1)  # time went backwards
    cfg = OracleConfig(position_noise_m=1e-3, rotation_noise_rad=1e-3, in_view_noise_rad=1e-3)
    with pytest.raises(InputError):
        OracleTracker(kin, np.eye(4), np.eye(4), cfg)
    n1 = OracleTracker(kin, np.eye(4), np.eye(4), cfg, np.random.default_rng(3)).measure(q1, r1)
    n2 = OracleTracker(kin, np.eye(4), np.eye(4), cfg, np.random.default_rng(3)).measure(q1, r1)
    exact = OracleTracker(kin, np.eye(4), np.eye(4)).measure(q1, r1)
    np.testing.assert_array_equal(n1.T_bminus_bplus, n2.T_bminus_bplus)
    d = L.position_orientation_error(n1.T_bminus_bplus, exact.T_bminus_bplus)
    # noisy, and by the noise's size: 1e-2 is ten times the per-axis standard deviation (1e-3);
    # the norm over three axes averages 1.6e-3 with a spread of 0.7e-3
    assert 0.0 < d[0] < 1e-2 and 0.0 < d[1] < 1e-2
    with pytest.raises(ConfigError):
        OracleConfig(latency_s=-1.0)


def test_episodes_respect_limits_and_levels(kin, proto):
    eps = make_episodes(kin, proto, "full", [0.0, 50.0, 100.0], episodes=20)
    lo, hi = sampling_bounds(kin, proto, "full")
    for q in (eps.q_start, eps.q_end):
        for qq in (q, q - eps.bias):  # true and read joints inside the sampling limits
            assert np.all(qq >= lo - 1e-12) and np.all(qq <= hi + 1e-12)
    e_max = np.array(proto.e_max)
    for lv in (0.0, 50.0, 100.0):
        sel = eps.level_percent == lv
        np.testing.assert_allclose(np.abs(eps.bias[sel, :4]), np.tile(lv / 100 * e_max, (20, 1)))
        assert np.all(eps.bias[sel, 4:] == 0.0)
    # insertion: at 100 % only 0.0565 / 0.24 remain, as the paper's e_max implies
    full = eps.level_percent == 100.0
    assert np.allclose(
        np.sort(np.r_[eps.q_start[full, 2], (eps.q_start - eps.bias)[full, 2]])[[0, -1]],
        [0.0565, 0.24],
    )
    signs = np.sign(eps.bias[eps.level_percent == 50.0, 1:])
    assert (signs > 0).any() and (signs < 0).any()


def test_episode_sampling_is_seeded_and_independent_of_the_level_list(kin, proto):
    a = make_episodes(kin, proto, "out_of_view", [0.0, 33.3], episodes=3)
    b = make_episodes(kin, proto, "out_of_view", [33.3], episodes=3)
    np.testing.assert_array_equal(a.q_start[3:], b.q_start)
    np.testing.assert_array_equal(a.bias[3:], b.bias)
    assert np.all(a.q_start[:, 4:] == 0.0)
    with pytest.raises(ConfigError):
        make_episodes(kin, proto, "wrist", [0.0])


@pytest.mark.slow
@pytest.mark.parametrize("study", ["out_of_view", "full"])
def test_rollout_at_zero_error_converges_and_reports_metrics(kin, proto, study):
    eps = make_episodes(kin, proto, study, [0.0], episodes=12)
    res = rollout(
        kin,
        study,
        proto.method("rr"),
        eps,
        proto,
        ControllerConfig.from_yaml(),
        SafetyLimits.from_yaml(kin),
    )
    # With exact readings RR converges wherever the joints can follow the goal. Start and end
    # rolls are sampled over +-180 deg each, and the slerped goal turns the shaft the short way:
    # for rolls more than 180 deg apart that way may run into the roll limit (one such episode
    # per study does not converge: it stops 4 deg and 21 deg off). Rolls less than 180 deg apart
    # (9 of the 12 episodes in the out-of-view study, 8 in the full one) must all converge.
    direct = np.abs(eps.q_end[:, 3] - eps.q_start[:, 3]) < np.pi
    assert direct.sum() >= 6 and res.converged[direct].all()
    c = res.converged
    assert np.all(res.final_pos_mm[c] < 1.0) and np.all(res.final_ori_deg[c] < 0.5)
    assert np.all(res.steps[c] > proto.goal_steps) and np.all(res.steps <= proto.steps)
    assert np.all(res.track_pos_mm > 0.0) and res.controller_steps == res.steps.sum()


def test_protocol_config_validation(proto):
    assert len(proto.grid_levels_percent()) == 51 + 3
    assert proto.grid_levels_percent()[:2] == (0.0, 2.0)
    with pytest.raises(ConfigError):
        proto.method("pid")
