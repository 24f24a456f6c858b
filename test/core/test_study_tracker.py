"""Tracker imperfections in the batched rollout: latency, update period, noise (docs/benchmark)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rcm_control.controllers import ControllerConfig
from rcm_control.exceptions import ConfigError, InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.safety import SafetyLimits
from rcm_control.sim.protocol import (
    CableErrors,
    ProtocolConfig,
    TrackerErrors,
    make_episodes,
    rollout,
)
from rcm_control.stability import (
    delayed_estimate_radius,
    latency_limit_steps,
    pure_delay_gain_limit,
)

ALPHA = 1.0 / 6.0


def _setup():
    kin = PsmKinematics.from_config()
    return (
        kin,
        ProtocolConfig.from_yaml(),
        ControllerConfig.from_yaml(),
        SafetyLimits.from_yaml(kin),
    )


def _scalar_delay_run(a: float, d: int, steps: int = 4000) -> float:
    x = [1.0] * (d + 1)
    for _ in range(steps):
        x.append(x[-1] - a * x[-1 - d])
    return abs(x[-1]) + abs(x[-2])


@pytest.mark.parametrize("d", [0, 1, 2, 3, 5, 8, 9])
def test_pure_delay_limit_separates_decay_from_growth(d: int) -> None:
    a = pure_delay_gain_limit(d)
    assert _scalar_delay_run(0.95 * a, d) < 1e-6
    assert _scalar_delay_run(1.05 * a, d) > 1e3


def test_pure_delay_limit_values() -> None:
    assert pure_delay_gain_limit(0) == pytest.approx(2.0)
    assert pure_delay_gain_limit(1) == pytest.approx(1.0)
    # The protocol's alpha = 1/6 tolerates 8 steps of a pure delay, not 9.
    assert pure_delay_gain_limit(8) > ALPHA > pure_delay_gain_limit(9)
    with pytest.raises(InputError):
        pure_delay_gain_limit(-1)


def test_delayed_estimate_radius_limits() -> None:
    # mu = 1 (no reading bias): the late part vanishes, any delay keeps the rate 1 - alpha.
    for d in (0, 3, 20):
        assert delayed_estimate_radius(1.0, ALPHA, d) == pytest.approx(1.0 - ALPHA)
    # mu = 0 (the bound): a unit root whatever the delay.
    assert delayed_estimate_radius(0.0, ALPHA, 5) == pytest.approx(1.0)
    # Without delay the loop is x+ = (1 - alpha mu) x.
    assert delayed_estimate_radius(0.4 + 0.3j, ALPHA, 0) == pytest.approx(
        abs(1 - ALPHA * (0.4 + 0.3j))
    )


def test_tracker_errors_validation_and_schedule() -> None:
    with pytest.raises(ConfigError):
        TrackerErrors(period_steps=0)
    with pytest.raises(ConfigError):
        TrackerErrors(latency_steps=-1)
    t = TrackerErrors(latency_steps=3, period_steps=5)
    assert [t.measured_step(k) for k in range(12)] == [0, 0, 0, 0, 0, 0, 0, 0, 5, 5, 5, 5]
    assert TrackerErrors().exact and not TrackerErrors(period_steps=2).exact


@pytest.mark.slow
def test_latency_is_harmless_without_bias() -> None:
    """mu = 1: the readings carry the whole pose, a 16-step-old estimate changes nothing."""
    kin, proto, ctrl, lim = _setup()
    eps = make_episodes(kin, proto, "out_of_view", [0.0], 8)
    a = rollout(kin, "out_of_view", proto.method("rr"), eps, proto, ctrl, lim)
    b = rollout(
        kin,
        "out_of_view",
        proto.method("rr"),
        eps,
        proto,
        ctrl,
        lim,
        TrackerErrors(latency_steps=16),
    )
    np.testing.assert_array_equal(a.converged, b.converged)
    np.testing.assert_allclose(a.final_pos_mm, b.final_pos_mm, atol=1e-6)


@pytest.mark.slow
def test_latency_beyond_the_predicted_limit_breaks_rr() -> None:
    """Episodes whose predicted limit (eigenvalues of M at the goal) is 0 fail with 2 steps of
    latency; those predicted to tolerate >= 10 steps still converge with 2."""
    kin, proto, ctrl, lim = _setup()
    eps = make_episodes(kin, proto, "out_of_view", [33.3, 66.7, 80.0], 6)
    limits = np.array(
        [
            latency_limit_steps(
                kin.paper_coordinates(eps.q_end[i]),
                kin.paper_coordinates(eps.q_end[i] - eps.bias[i]),
                ALPHA,
                40,
            )
            for i in range(eps.index.size)
        ]
    )
    exact = rollout(kin, "out_of_view", proto.method("rr"), eps, proto, ctrl, lim)
    late = rollout(
        kin,
        "out_of_view",
        proto.method("rr"),
        eps,
        proto,
        ctrl,
        lim,
        TrackerErrors(latency_steps=2),
    )
    unstable = (limits < 1) & exact.converged
    stable = (limits >= 10) & exact.converged
    assert unstable.sum() >= 3 and stable.sum() >= 5
    assert not late.converged[unstable].any()
    assert late.converged[stable].all()


@pytest.mark.slow
def test_noise_sets_the_final_error_floor() -> None:
    """Position noise sigma per axis at mu = 1: x+ = x - alpha (x + n) has the stationary std
    sigma sqrt(alpha / (2 - alpha)) per axis, so |x| has the median 1.54 of that (chi, 3 dof)."""
    kin, proto, ctrl, lim = _setup()
    proto = dataclasses.replace(proto, converged_position_m=1e-9, converged_rotation_rad=1e-9)
    eps = make_episodes(kin, proto, "out_of_view", [0.0], 40)
    sigma_m = 2e-3
    res = rollout(
        kin,
        "out_of_view",
        proto.method("rr"),
        eps,
        proto,
        ctrl,
        lim,
        TrackerErrors(position_noise_m=sigma_m),
    )
    quiet = rollout(kin, "out_of_view", proto.method("rr"), eps, proto, ctrl, lim)
    predicted_mm = 1e3 * 1.538 * sigma_m * math.sqrt(ALPHA / (2.0 - ALPHA))
    assert np.median(quiet.final_pos_mm) < 0.05 * predicted_mm
    # 40 samples: the median's relative spread is about 0.1; 0.7..1.4 is several of those.
    assert 0.7 * predicted_mm < np.median(res.final_pos_mm) < 1.4 * predicted_mm


def test_cable_errors_validation() -> None:
    with pytest.raises(ConfigError):
        CableErrors(hysteresis=(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError):
        CableErrors(drift_per_s=(0.0, -1.0, 0.0, 0.0))
    assert not CableErrors().active and CableErrors(hysteresis=(0.0, 0.0, 0.0, 0.01)).active


@pytest.mark.slow
def test_cable_errors_act_on_the_readings() -> None:
    """Hysteresis without bias is absorbed by the exact estimate (same convergence, other
    numbers); a roll drift that carries |e4| past 90 deg within the episode breaks RR."""
    kin, proto, ctrl, lim = _setup()
    rr = proto.method("rr")
    eps = make_episodes(kin, proto, "out_of_view", [0.0], 6)
    h = CableErrors(hysteresis=(0.01, 0.01, 0.001, 0.02))
    a = rollout(kin, "out_of_view", rr, eps, proto, ctrl, lim)
    b = rollout(kin, "out_of_view", rr, eps, proto, ctrl, lim, cable=h)
    np.testing.assert_array_equal(a.converged, b.converged)
    assert not np.array_equal(a.final_pos_mm, b.final_pos_mm)
    eps = make_episodes(kin, proto, "out_of_view", [66.7], 10)
    drift = CableErrors(drift_per_s=(0.0, 0.0, 0.0, math.radians(2.0)))  # +60 deg in 30 s
    still = rollout(kin, "out_of_view", rr, eps, proto, ctrl, lim)
    drifting = rollout(kin, "out_of_view", rr, eps, proto, ctrl, lim, cable=drift)
    assert still.converged.sum() >= 7
    assert drifting.converged.sum() <= still.converged.sum() - 3
