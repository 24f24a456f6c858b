"""Position command rate limiter: steps become ramps at the limit; bad inputs hold the output."""

import numpy as np
import pytest

from rcm_control.exceptions import ConfigError, NonFiniteError, OutOfOrderError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.rate_limit import RateLimiter


def test_step_becomes_a_ramp_at_the_limit_and_reaches_the_goal():
    kin = PsmKinematics.from_config()
    lim = RateLimiter.for_jaw(kin)
    rate = kin.jaw.max_velocity  # 8 rad/s in the LND file
    lim.reset(0.0, 10.0)
    dt, goal = 0.005, 1.2
    out = [float(lim.update(goal, 10.0 + k * dt)[0]) for k in range(1, 61)]
    steps = np.diff([0.0, *out])
    assert np.all(steps <= rate * dt + 1e-12)  # never faster than the limit
    n_ramp = int(np.ceil(goal / (rate * dt)))  # 30 ticks of 0.04 rad
    np.testing.assert_allclose(steps[: n_ramp - 1], rate * dt, rtol=1e-9)  # at the limit
    np.testing.assert_allclose(
        out[n_ramp - 1 :], goal, atol=1e-12
    )  # then at the goal, no overshoot


def test_each_joint_has_its_own_limit():
    kin = PsmKinematics.from_config()
    lim = RateLimiter.for_joints(kin)
    lim.reset(np.zeros(kin.n), 0.0)
    out = lim.update(np.full(kin.n, 10.0), 0.1)
    np.testing.assert_allclose(out, kin.max_velocity * 0.1)  # insertion 0.2 m/s, yaw 1 rad/s ...
    out = lim.update(np.full(kin.n, -10.0), 0.1)  # same time: no motion
    np.testing.assert_allclose(out, kin.max_velocity * 0.1)


def test_a_pause_is_capped_by_max_dt():
    lim = RateLimiter([8.0], "jaw")
    lim.reset(0.0, 0.0)
    out = lim.update(1.0, 0.5, max_dt_s=0.01)  # 0.5 s late: moves 8 x 0.01, not 1.0
    np.testing.assert_allclose(out, [0.08])
    np.testing.assert_allclose(lim.update(1.0, 0.505, max_dt_s=0.01), [0.12])


def test_non_finite_goal_is_rejected_and_the_last_safe_value_held():
    lim = RateLimiter([2.0], "jaw")
    lim.reset(0.5, 0.0)
    held = lim.update(0.6, 0.01)
    for bad in (np.nan, np.inf):
        with pytest.raises(NonFiniteError) as err:
            lim.update(bad, 0.02)
        assert err.value.name == "jaw.goal"
        np.testing.assert_array_equal(lim.value, held)
    with pytest.raises(NonFiniteError):
        lim.update(0.6, float("nan"))
    with pytest.raises(OutOfOrderError):
        lim.update(0.6, 0.005)
    np.testing.assert_array_equal(lim.value, held)
    assert lim.t_s == 0.01
    np.testing.assert_allclose(held, [0.52], atol=1e-12)  # 2 rad/s x 10 ms
    np.testing.assert_allclose(lim.update(1.0, 0.02), [0.54], atol=1e-12)  # and on from there


def test_bad_configuration_and_use_before_reset():
    with pytest.raises(ConfigError):
        RateLimiter([1.0, 0.0], "x")
    with pytest.raises(ConfigError):
        RateLimiter([np.nan], "x")
    lim = RateLimiter([1.0, 1.0], "x")
    with pytest.raises(RuntimeError, match="before reset"):
        lim.update([0.0, 0.0], 0.0)
    with pytest.raises(ShapeError):
        lim.reset([0.0], 0.0)
    kin = PsmKinematics.from_config(tool="single_wrist_5dof")
    with pytest.raises(ConfigError, match="no jaw"):
        RateLimiter.for_jaw(kin)
