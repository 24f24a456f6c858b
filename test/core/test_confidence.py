"""Tracker confidence: the particle cloud's covariance about the estimate, stds, converged flag."""

from types import SimpleNamespace

import numpy as np
import pytest

from rcm_control.exceptions import InputError
from rcm_control.linalg import exp3, exp6, make_transform
from rcm_control.tracking.confidence import (
    ConvergenceThresholds,
    confidence_from,
    particle_covariance,
    tracker_confidence,
)

T_EST = make_transform(exp3(np.array([0.2, -0.1, 0.4])), np.array([0.01, -0.02, 0.005]))
SIGMA = np.array([0.002, 0.001, 0.0005, 0.02, 0.01, 0.005])  # [m, m, m, rad, rad, rad]
TH = ConvergenceThresholds(converged_position_std_m=0.003, converged_rotation_std_rad=0.03)


def cloud(n, sigma=SIGMA, seed=0):
    xi = np.random.default_rng(seed).normal(size=(n, 6)) * sigma
    return np.stack([T_EST @ exp6(x) for x in xi])


def test_covariance_recovers_the_spread_in_the_estimate_tangent_space():
    E = cloud(4000)
    C = particle_covariance(T_EST, E, np.ones(len(E)))
    assert C.shape == (6, 6)
    np.testing.assert_allclose(np.sqrt(np.diag(C)), SIGMA, rtol=0.06)
    off = C / np.sqrt(np.outer(np.diag(C), np.diag(C))) - np.eye(6)
    assert np.abs(off).max() < 0.06  # independent axes: no correlation
    np.testing.assert_allclose(C, C.T)


def test_weights_count_and_an_unweighted_outlier_does_not():
    E = cloud(500)
    far = T_EST @ exp6(np.array([0.05, 0, 0, 0, 0, 0]))
    w = np.ones(501)
    w[-1] = 0.0
    C = particle_covariance(T_EST, np.concatenate((E, far[None])), w)
    np.testing.assert_allclose(C, particle_covariance(T_EST, E, np.ones(500)), atol=1e-15)
    w[-1] = 500.0  # half the weight on 50 mm: x std ~ 35 mm
    C = particle_covariance(T_EST, np.concatenate((E, far[None])), w)
    assert np.sqrt(C[0, 0]) == pytest.approx(0.05 / np.sqrt(2), rel=0.02)


def test_stds_and_converged_flag():
    E = cloud(2000)
    c = confidence_from(T_EST, E, np.ones(len(E)), False, TH)
    assert c.position_std_m == pytest.approx(SIGMA[0], rel=0.06)  # the largest position axis
    assert c.rotation_std_rad == pytest.approx(SIGMA[3], rel=0.06)
    assert c.converged
    assert not confidence_from(T_EST, E, np.ones(len(E)), True, TH).converged  # lost
    wide = cloud(2000, SIGMA * [3, 1, 1, 1, 1, 1])  # 6 mm > 3 mm
    assert not confidence_from(T_EST, wide, np.ones(2000), False, TH).converged
    twisted = cloud(2000, SIGMA * [1, 1, 1, 2, 1, 1])  # 0.04 rad > 0.03 rad
    assert not confidence_from(T_EST, twisted, np.ones(2000), False, TH).converged


def test_tracker_confidence_reads_the_public_inspection_api():
    E = cloud(300)
    w = np.full(300, 1 / 300)
    last = SimpleNamespace(estimate=SimpleNamespace(T_bminus_bplus=T_EST), lost=False)
    tracker = SimpleNamespace(last=last, particles=(E, np.zeros((300, 3)), w))
    c = tracker_confidence(tracker, TH)
    np.testing.assert_allclose(c.covariance, particle_covariance(T_EST, E, w))
    assert tracker_confidence(SimpleNamespace(last=None), TH) is None


def test_bad_particles_are_refused():
    with pytest.raises(InputError):
        particle_covariance(T_EST, cloud(3), np.ones(4))
    with pytest.raises(InputError):
        particle_covariance(T_EST, cloud(3), np.zeros(3))
    E = cloud(3)
    E[0, 0, 3] = np.nan
    with pytest.raises(InputError):
        particle_covariance(T_EST, E, np.ones(3))
