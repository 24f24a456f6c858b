"""The physical bound on the lumped transform (rcm_control/lumped_bound.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from rcm_control.camera import load_hand_eye
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_bound import LumpedBound
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig

Q_READ = np.array([0.1, -0.1, 0.13, 0.3, 0.2, -0.1])


@pytest.fixture(scope="module")
def setup():
    kin = PsmKinematics.from_config()
    cfg = TrackerConfig.from_yaml().lumped_bound
    return kin, cfg, LumpedBound(kin, cfg)


def _lumped(kin, e, H, q=Q_READ):
    q_true = q.copy()
    q_true[: kin.n_out] += e
    return lumped_transform(kin, q, q_true, H)


def _about_shaft(kin, E, angle, q=Q_READ):
    """``E`` with the tool turned by ``angle`` about the shaft (z of link n_b)."""
    A = kin.nb_pose(q)
    R = np.eye(4)
    R[:3, :3] = pin.exp3(np.array([0.0, 0.0, angle]))
    return E @ A @ R @ inverse(A)


def test_the_residual_jacobian_matches_finite_differences(setup):
    kin, _, bound = setup
    rng = np.random.default_rng(3)
    T_c_b, T_c_bminus = load_hand_eye()
    E = _lumped(kin, np.array([0.1, 0.3, 0.02, 0.5]), inverse(T_c_bminus) @ T_c_b)
    M = pin.SE3(E) * pin.SE3(kin.nb_pose(Q_READ))
    for _ in range(5):
        e = rng.uniform(-0.4, 0.4, kin.n_out)
        _, J, _ = bound.hand_eye_residual(M, Q_READ, e)
        h = 1e-6
        J_fd = np.column_stack(
            [
                (
                    bound.hand_eye_residual(M, Q_READ, e + h * d)[0]
                    - bound.hand_eye_residual(M, Q_READ, e - h * d)[0]
                )
                / (2 * h)
                for d in np.eye(kin.n_out)
            ]
        )
        np.testing.assert_allclose(J, J_fd, atol=1e-4 * np.abs(J_fd).max())


def test_errors_inside_the_bounds_are_plausible_and_explained(setup):
    """Reading errors within 90 % of the box and hand-eye errors within 90 % of the
    ellipsoid: always plausible, and the explanation leaves a hand-eye error in the ellipsoid."""
    kin, cfg, bound = setup
    rng = np.random.default_rng(7)
    e_max = np.array(cfg.joint_error_max)
    semi = np.array([cfg.hand_eye_translation_max] * 3 + [cfg.hand_eye_rotation_max] * 3)
    for _ in range(30):
        e = rng.uniform(-0.9, 0.9, kin.n_out) * e_max
        u = rng.normal(size=6)
        xi = 0.9 * rng.uniform() * semi * u / np.linalg.norm(u)
        q = Q_READ + np.concatenate((rng.uniform(-0.3, 0.3, 4) * [1, 1, 0.1, 1], [0, 0]))
        check = bound.check(_lumped(kin, e, pin.exp6(xi).homogeneous, q), q)
        assert check.plausible, (e, xi, check.violation)
        assert check.violation <= 0.9 + 1e-6
        assert np.all(np.abs(check.joint_error) <= e_max + 1e-12)


def test_a_half_turn_about_the_shaft_is_implausible_and_a_small_turn_is_not(setup):
    kin, _, bound = setup
    T_c_b, T_c_bminus = load_hand_eye()
    H = inverse(T_c_bminus) @ T_c_b  # the bench's hand-eye error: 10 mm, 3 deg
    E = _lumped(kin, np.array([0.0, 0.46, 0.09, math.radians(45.0)]), H)  # the bench's errors
    assert bound.check(E, Q_READ).plausible
    assert bound.check(_about_shaft(kin, E, math.radians(20.0)), Q_READ).plausible
    for turn in (math.pi, -math.pi, math.radians(150.0)):
        check = bound.check(_about_shaft(kin, E, turn), Q_READ)
        assert not check.plausible
        assert check.violation > 3.0, check.violation


def test_the_roll_bound_is_where_the_box_says(setup):
    """Without a hand-eye error, a roll error 0.2 rad inside the bound is plausible and
    0.2 rad beyond it is not (the hand-eye rotation allowance is 0.087 rad)."""
    kin, cfg, bound = setup
    roll_max = cfg.joint_error_max[3]
    for margin, expected in ((-0.2, True), (0.2, False)):
        E = _lumped(kin, np.array([0.0, 0.0, 0.0, roll_max + margin]), np.eye(4))
        assert bound.check(E, Q_READ).plausible is expected, margin


def test_a_bound_of_the_wrong_length_is_refused(setup):
    kin, cfg, _ = setup
    with pytest.raises(ConfigError, match="joint_error_max"):
        LumpedBound(kin, dataclasses.replace(cfg, joint_error_max=(0.1, 0.1, 0.01)))


def test_a_warm_start_finds_the_same_explanation_and_is_kept_in_the_box(setup):
    """Started at the previous solution (as the tracker does frame to frame), or at a start
    outside the box (clipped), the solve ends where the start at zero does."""
    kin, cfg, bound = setup
    H = pin.exp6(np.array([0.004, -0.003, 0.002, 0.01, -0.02, 0.015])).homogeneous
    E = _lumped(kin, np.array([0.0, 0.15, 0.004, 0.4]), H)
    cold = bound.check(E, Q_READ)
    e_max = np.array(cfg.joint_error_max)
    for start in (cold.joint_error + 0.01, 3.0 * e_max, -3.0 * e_max):
        warm = bound.check(E, Q_READ, start)
        assert warm.plausible
        assert warm.violation == pytest.approx(cold.violation, abs=1e-6)
        np.testing.assert_allclose(warm.joint_error, cold.joint_error, atol=1e-5)


def test_a_start_half_a_turn_away_is_retried_from_zero(setup):
    """With the roll unbounded (pi), a half turn of an estimate whose roll error is 45 deg is
    explained by a roll error of 45 - 180 deg; the solve started at the old explanation (45 deg)
    runs to the box's edge at +180 deg, and the check retries from zero and finds it."""
    kin, cfg, _ = setup
    e_max = list(cfg.joint_error_max)
    e_max[3] = math.pi
    bound = LumpedBound(kin, dataclasses.replace(cfg, joint_error_max=tuple(e_max)))
    e = np.array([0.0, 0.2, 0.01, math.radians(45.0)])
    E = _about_shaft(kin, _lumped(kin, e, np.eye(4)), math.pi)
    warm_only = bound._solve(pin.SE3(E) * pin.SE3(kin.nb_pose(Q_READ)), Q_READ, e)
    check = bound.check(E, Q_READ, e)
    assert check.plausible, check.violation
    assert check.joint_error[3] == pytest.approx(math.radians(45.0) - math.pi, abs=0.05)
    assert not warm_only.plausible  # the retry was needed: the warm solve stops at the edge
    assert warm_only.joint_error[3] == pytest.approx(math.pi)
