"""Lumped-error identity (eq. 3), its dependence on the readings, and joint-error propagation."""

import numpy as np
import pytest

from rcm_control.exceptions import InputError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6, position_orientation_error
from rcm_control.lumped_error import (
    LumpedEstimate,
    imaginary_poses,
    lumped_transform,
    propagate_joint_errors,
    true_tip_pose,
)


@pytest.fixture(scope="module")
def kin():
    return PsmKinematics.from_config()


def sample(kin, rng):
    lo, hi = kin.lower.copy(), kin.upper.copy()
    lo[2], hi[2] = 0.08, 0.2
    q_read = rng.uniform(lo, hi)
    e = np.concatenate(([0.05, -0.3, 0.02, 0.6], rng.uniform(-0.1, 0.1, kin.n - 4)))
    T_c_bminus = exp6(rng.normal(0, [0.05, 0.05, 0.05, 0.5, 0.5, 0.5]))
    T_bminus_b = exp6(np.array([0.008, -0.005, 0.003, 0.02, -0.03, 0.01]))
    return q_read, e, T_c_bminus, T_bminus_b


def test_imaginary_chain_reproduces_true_poses_with_wrong_joints(kin):
    rng = np.random.default_rng(0)
    for _ in range(20):
        q_read, e, T_c_bminus, T_bminus_b = sample(kin, rng)
        q_true = q_read + e
        L = lumped_transform(kin, q_read, q_true, T_bminus_b)
        est = LumpedEstimate(L, e[4:])
        T_c_nb, T_c_tip = imaginary_poses(kin, q_read, est, T_c_bminus)
        np.testing.assert_allclose(
            T_c_tip, true_tip_pose(kin, q_read, e, T_c_bminus, T_bminus_b), atol=1e-12
        )
        np.testing.assert_allclose(
            T_c_nb, T_c_bminus @ T_bminus_b @ kin.nb_pose(q_true), atol=1e-12
        )
        # the out-of-view joints stay wrong: the uncorrected chain misses by centimetres
        uncorrected = T_c_bminus @ kin.tip_pose(est.corrected_q(kin, q_read))
        assert position_orientation_error(uncorrected, T_c_tip)[0] > 0.01


def test_lumped_transform_moves_with_readings(kin):
    rng = np.random.default_rng(1)
    q_read, e, _, T_bminus_b = sample(kin, rng)
    L1 = lumped_transform(kin, q_read, q_read + e, T_bminus_b)
    q2 = q_read.copy()
    q2[:4] += [0.2, -0.1, 0.03, 0.5]
    L2 = lumped_transform(kin, q2, q2 + e, T_bminus_b)
    dp, dr = position_orientation_error(L1, L2)
    assert dp > 1e-3 and dr > 1e-2
    # with no joint error it is the calibration error, whatever the readings
    z = np.zeros(kin.n)
    np.testing.assert_allclose(
        lumped_transform(kin, q2, q2 + z, T_bminus_b), T_bminus_b, atol=1e-12
    )


def test_propagation_folds_joint_errors_into_a_left_factor(kin):
    rng = np.random.default_rng(2)
    for _ in range(20):
        q_read, e, _, _ = sample(kin, rng)
        X = propagate_joint_errors(kin, q_read, e[:4])
        q_true = q_read.copy()
        q_true[:4] += e[:4]
        np.testing.assert_allclose(X @ kin.nb_pose(q_read), kin.nb_pose(q_true), atol=1e-12)


def test_propagation_includes_the_first_joint(kin):
    """Only a yaw error: the factor must be a rotation about the yaw axis, not the identity."""
    q = np.array([0.3, 0.2, 0.12, 0.1, 0.0, 0.0])
    X = propagate_joint_errors(kin, q, np.array([0.1, 0.0, 0.0, 0.0]))
    assert not np.allclose(X, np.eye(4))
    q_true = q.copy()
    q_true[0] += 0.1
    np.testing.assert_allclose(X @ kin.nb_pose(q), kin.nb_pose(q_true), atol=1e-12)


def test_estimate_validation(kin):
    with pytest.raises(ShapeError, match="in_view_correction"):
        LumpedEstimate(np.eye(4), np.zeros(3)).check(kin)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InputError, match="rotation"):
        LumpedEstimate(bad, np.zeros(2)).check(kin)
