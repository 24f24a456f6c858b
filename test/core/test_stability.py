"""The bound tau from the pitch limits (Sylvester on eq. 21) and the stable-set check."""

import math

import numpy as np
import pytest

from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.stability import (
    M_matrix,
    hessian,
    in_stable_set,
    is_positive_definite,
    roll_error_bound,
    tau_for,
)


@pytest.fixture(scope="module")
def kin():
    return PsmKinematics.from_config()


def test_tau_about_75_deg_for_classic_limits(kin):
    tau = tau_for(kin)
    assert math.degrees(tau) == pytest.approx(75.0, abs=1.0)  # the paper's figure, rounded
    # the closed form with the Classic pitch limit of 53 deg: tan tau = 2 sqrt(r) / (1 - r),
    # r = cos 53 deg = 0.60182 -> tau = 75.606 deg
    assert math.degrees(tau) == pytest.approx(75.606, abs=1e-3)


def test_tau_matches_brute_force_search_over_H():
    """Numerically search the worst (q2, q2~) pair with the Hessian itself, not the closed form.

    The pitch grid includes both limits (where the closed form puts the worst pair). Along e_4
    in [60, 90] deg the leading minors 2a cos e_4 and 4ac cos^2 e_4 - (c - a)^2 sin^2 e_4 only
    fall, and from 90 deg on 2a cos e_4 <= 0: each pair's first unstable e_4 in [60, 91] deg is
    found by bisection (to 31 / 2^14 = 0.002 deg).
    """
    lo, hi = -0.925025, 0.925025
    grid = np.linspace(lo, hi, 31)
    worst = math.pi
    for q2 in grid:
        for q2r in grid:

            def stable(e, q2=q2, q2r=q2r):
                return in_stable_set([0, q2, 0.1, e], [0, q2r, 0.12, 0.0])

            a, b = math.radians(60), math.radians(91)
            assert stable(a) and not stable(b)
            for _ in range(14):
                a, b = (0.5 * (a + b), b) if stable(0.5 * (a + b)) else (a, 0.5 * (a + b))
            worst = min(worst, b)
    bound = math.degrees(roll_error_bound(lo, hi))
    assert math.degrees(worst) == pytest.approx(bound, abs=0.005)


def test_positive_definite_below_tau_and_not_above_at_sampled_pairs(kin):
    tau = tau_for(kin)
    rng = np.random.default_rng(0)
    p_lo, p_hi = kin.lower[1], kin.upper[1]
    for _ in range(2000):
        q2, q2r = rng.uniform(p_lo, p_hi, 2)
        q3, q3r = rng.uniform(0.04, 0.22, 2)
        e4 = rng.uniform(-1, 1) * tau * 0.999
        assert in_stable_set([0.0, q2, q3, e4], [0.0, q2r, q3r, 0.0])
    # just above tau, the extreme pitch pair fails, for either sign of e4
    for sign in (1, -1):
        assert not in_stable_set([0.0, p_hi, 0.1, sign * tau * 1.01], [0.0, 0.0, 0.1, 0.0])
    # beyond 90 deg nothing is stable, whatever the pitch
    assert not in_stable_set([0.0, 0.0, 0.1, math.radians(91)], [0.0, 0.0, 0.1, 0.0])


def test_hessian_is_M_plus_M_transpose():
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = [0.0, *rng.uniform(-0.9, 0.9, 1), *rng.uniform(0.05, 0.2, 1), *rng.uniform(-3, 3, 1)]
        qr = [0.0, *rng.uniform(-0.9, 0.9, 1), *rng.uniform(0.05, 0.2, 1), *rng.uniform(-3, 3, 1)]
        M = M_matrix(q, qr)
        np.testing.assert_allclose(hessian(q, qr), M + M.T, atol=1e-12)
        # x^T M x > 0 for all x  <=>  H positive definite
        assert is_positive_definite(M + M.T) == bool(np.all(np.linalg.eigvalsh(M + M.T) > 0))


def test_bad_limits_raise():
    with pytest.raises(ConfigError, match="pitch limits"):
        roll_error_bound(0.5, -0.5)
    with pytest.raises(ConfigError):
        roll_error_bound(-2.0, 2.0)
