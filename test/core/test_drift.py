"""Drift model of the lumped transform (rcm_control.tracking.drift)."""

import dataclasses

import numpy as np
import pytest

from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6, position_orientation_error
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.drift import DriftModel


@pytest.fixture(scope="module")
def kin():
    return PsmKinematics.from_config()


@pytest.fixture(scope="module")
def settings():
    return TrackerConfig.from_yaml().drift


def errors(kin):
    """Out-of-view reading errors (yaw, pitch, insertion, roll) of the bench size, padded to n."""
    e = np.zeros(kin.n)
    e[: kin.n_out] = [0.0, 0.46, 0.092, 0.79]
    return e


def trajectory(kin, n, seed=0):
    """Readings moving in yaw, pitch and insertion (n, kin.n) around a mid-workspace pose."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 10.0, n)
    q = np.zeros((n, kin.n))
    q[:, 0] = 0.1 * np.sin(2 * np.pi * t / 11.0)
    q[:, 1] = 0.08 * np.sin(2 * np.pi * t / 8.0 + 1.0)
    q[:, 2] = 0.05 + 0.015 * np.sin(2 * np.pi * t / 13.0 + 2.0)
    q[:, 3] = 0.9 * np.sin(2 * np.pi * t / 9.0)
    q[:, 4:] = rng.uniform(-0.3, 0.3, size=(n, kin.n - 4))
    return t, q


def feed(model, kin, H, e, t, Q, noise=None):
    for tk, qk in zip(t, Q, strict=True):
        E = lumped_transform(kin, qk, qk + e, H)
        if noise is not None:
            E = exp6(noise(tk)) @ E
        model.add(float(tk), qk, E)


def test_inactive_model_predicts_nothing(kin, settings):
    model = DriftModel(kin, settings)
    _, Q = trajectory(kin, 2)
    assert not model.active
    np.testing.assert_allclose(model.increment(Q[0], Q[1]), np.eye(4))
    assert model.noise_scale() == 1.0


def test_fit_recovers_the_joint_errors_from_exact_estimates(kin, settings):
    H = exp6(np.array([0.008, -0.004, 0.006, 0.03, -0.04, 0.02]))
    e = errors(kin)
    t, Q = trajectory(kin, 101)
    model = DriftModel(kin, dataclasses.replace(settings, iterations=8))
    feed(model, kin, H, e, t, Q)
    assert model.active
    # the prior pulls a little; exact data leave the errors well inside 1 %
    np.testing.assert_allclose(model.e_hat[1:], e[1:4], rtol=1e-2)
    assert model.e_hat[0] == 0.0  # yaw not estimated
    dp, dr = position_orientation_error(model.H, H)
    assert dp < 1e-4 and dr < 1e-3
    assert model.noise_scale() < 0.1


def test_increment_carries_the_exact_lumped_transform(kin, settings):
    H = exp6(np.array([0.01, 0.0, -0.005, 0.0, 0.05, 0.0]))
    e = errors(kin)
    t, Q = trajectory(kin, 101)
    model = DriftModel(kin, dataclasses.replace(settings, iterations=8))
    feed(model, kin, H, e, t, Q)
    # far from where it was fitted: E(q1) = E(q0) D within the fit's residual
    q0, q1 = Q[-1].copy(), Q[-1].copy()
    q1[:3] += [0.05, -0.05, 0.01]
    E0 = lumped_transform(kin, q0, q0 + e, H)
    E1 = lumped_transform(kin, q1, q1 + e, H)
    drift_dp, drift_dr = position_orientation_error(E1, E0)
    dp, dr = position_orientation_error(E0 @ model.increment(q0, q1), E1)
    assert drift_dr > 0.01  # the transform does move: 0.6 deg and more
    assert dr < 0.02 * drift_dr and dp < 0.02 * drift_dp + 1e-5


def test_roll_motion_leaves_the_lumped_transform_unchanged(kin, settings):
    """The model's claim behind not drifting with roll: E(q) does not depend on q4."""
    e = errors(kin)
    q = trajectory(kin, 2)[1][0]
    q_r = q.copy()
    q_r[3] += 0.7
    E, E_r = (lumped_transform(kin, x, x + e, np.eye(4)) for x in (q, q_r))
    np.testing.assert_allclose(E_r, E, atol=1e-12)


def test_outlier_sample_does_not_move_the_estimate(kin, settings):
    H = np.eye(4)
    e = errors(kin)
    t, Q = trajectory(kin, 101)
    cfg = dataclasses.replace(settings, iterations=8)
    clean, dirty = DriftModel(kin, cfg), DriftModel(kin, cfg)
    feed(clean, kin, H, e, t, Q)
    jump = np.array([0.02, 0.0, 0.0, 0.0, 0.2, 0.0])  # a 20 mm / 11 deg wrong estimate
    feed(dirty, kin, H, e, t, Q, noise=lambda tk: jump if abs(tk - 5.0) < 0.06 else np.zeros(6))
    np.testing.assert_allclose(dirty.e_hat, clean.e_hat, atol=0.01)


def test_window_and_sample_period(kin, settings):
    cfg = dataclasses.replace(settings, sample_period=0.5, window=2.0)
    model = DriftModel(kin, cfg)
    t, Q = trajectory(kin, 101)  # every 0.1 s
    feed(model, kin, np.eye(4), errors(kin), t, Q)
    assert model.n_samples == 5  # 8.0 ... 10.0 every 0.5 s


def test_clear_forgets_the_estimate(kin, settings):
    model = DriftModel(kin, settings)
    t, Q = trajectory(kin, 50)
    feed(model, kin, np.eye(4), errors(kin), t, Q)
    assert model.active
    model.clear()
    assert not model.active and model.n_samples == 0
    np.testing.assert_array_equal(model.e_hat, np.zeros(kin.n_out))


@pytest.mark.parametrize("bad", [(0.1, 0.1, 0.1), (0.0, -0.1, 0.1, 0.1), (0.0, np.nan, 0.1, 0.1)])
def test_bad_prior_is_a_config_error_naming_it(kin, settings, bad):
    with pytest.raises(ConfigError, match=r"drift\.prior_sigma"):
        DriftModel(kin, dataclasses.replace(settings, prior_sigma=bad))
