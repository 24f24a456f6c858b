"""The command safety stage: direction-keeping scaling, joint-limit guard, finiteness."""

import numpy as np
import pytest

from rcm_control.exceptions import ConfigError, InputError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.safety import SafetyLimits, SafetyStatus, make_safe, make_safe_batch

DT = 0.01


@pytest.fixture(scope="module")
def kin():
    return PsmKinematics.from_config()


@pytest.fixture(scope="module")
def limits(kin):
    return SafetyLimits.from_yaml(kin)


def mid(limits):
    return 0.5 * (limits.lower + limits.upper)


def test_command_inside_limits_passes_unchanged(limits):
    qd = 0.5 * limits.max_velocity * np.array([1, -1, 1, -1, 1, -1])
    out = make_safe(qd, mid(limits), limits, DT)
    np.testing.assert_array_equal(out.qdot, qd)
    assert out.status == SafetyStatus.OK and out.reason == ""


def test_scaling_keeps_the_direction_and_meets_every_limit(limits):
    rng = np.random.default_rng(0)
    for _ in range(20):
        qd = rng.normal(size=6) * 5.0 * limits.max_velocity
        out = make_safe(qd, mid(limits), limits, DT)
        assert np.all(np.abs(out.qdot) <= limits.max_velocity * (1 + 1e-12))
        assert np.isclose(np.max(np.abs(out.qdot) / limits.max_velocity), 1.0)
        cos = out.qdot @ qd / (np.linalg.norm(out.qdot) * np.linalg.norm(qd))
        assert cos == pytest.approx(1.0, abs=1e-12)
        assert out.status & SafetyStatus.SCALED


def test_joint_limit_guard_stops_motion_out_of_the_limits_within_dt(limits):
    q = mid(limits)
    q[2] = limits.lower[2] + 0.001  # 1 mm above the insertion guard
    qd = np.zeros(6)
    qd[2] = -0.15  # would cross it within dt (1.5 mm)
    qd[0] = 0.05
    out = make_safe(qd, q, limits, DT)
    assert out.status & SafetyStatus.LIMITED
    assert q[2] + out.qdot[2] * DT >= limits.lower[2] - 1e-15
    assert out.qdot[2] == pytest.approx(-0.1)
    assert out.qdot[0] == qd[0]
    # moving away from the limit is untouched
    qd[2] = +0.15
    np.testing.assert_array_equal(make_safe(qd, q, limits, DT).qdot, qd)


def test_joint_outside_its_limit_may_only_move_back(limits):
    q = mid(limits)
    q[1] = limits.upper[1] + 0.01
    out = make_safe(np.r_[0.0, 0.3, 0, 0, 0, 0], q, limits, DT)
    assert out.qdot[1] == 0.0
    out = make_safe(np.r_[0.0, -0.3, 0, 0, 0, 0], q, limits, DT)
    assert out.qdot[1] == pytest.approx(-0.3)


def test_non_finite_command_or_readings_give_zero(limits):
    q = mid(limits)
    for qd, qq in (
        (np.r_[np.nan, 0, 0, 0, 0, 0], q),
        (np.r_[np.inf, 0, 0, 0, 0, 0], q),
        (np.ones(6) * 0.1, np.r_[q[:5], np.nan]),
    ):
        out = make_safe(qd, qq, limits, DT)
        np.testing.assert_array_equal(out.qdot, np.zeros(6))
        assert out.status == SafetyStatus.NON_FINITE and "non-finite" in out.reason


def test_batch_matches_single(limits):
    rng = np.random.default_rng(1)
    qd = rng.normal(size=(10, 6)) * 2.0
    q = rng.uniform(limits.lower, limits.upper, size=(10, 6))
    qd[3, 2] = np.nan
    out, status = make_safe_batch(qd, q, limits, DT)
    for b in range(10):
        single = make_safe(qd[b], q[b], limits, DT)
        np.testing.assert_array_equal(out[b], single.qdot)
        assert status[b] == int(single.status)


def test_bad_inputs_raise(kin, limits):
    q = mid(limits)
    with pytest.raises(ShapeError):
        make_safe(np.zeros(5), q, limits, DT)
    with pytest.raises(ShapeError):
        make_safe(np.zeros(6), q[:4], limits, DT)
    for dt in (0.0, -1.0, float("nan"), "x"):
        with pytest.raises(InputError):
            make_safe(np.zeros(6), q, limits, dt)
    with pytest.raises(ConfigError):
        SafetyLimits.from_kinematics(kin, velocity_scale=0.0)
    with pytest.raises(ConfigError):
        SafetyLimits.from_kinematics(kin, min_insertion_m=0.5)
    with pytest.raises(ConfigError):
        SafetyLimits(np.ones(3), np.zeros(3), np.zeros(3))


def test_limits_come_from_the_model_and_config(kin, limits):
    np.testing.assert_array_equal(limits.upper, kin.upper)
    assert limits.lower[kin.insertion_index] > kin.lower[kin.insertion_index]
    half = SafetyLimits.from_kinematics(kin, velocity_scale=0.5)
    np.testing.assert_allclose(half.max_velocity, 0.5 * kin.max_velocity)


def test_the_single_command_stage_gives_the_batch_stage_bits():
    kin = PsmKinematics.from_config()
    limits = SafetyLimits.from_kinematics(kin, 0.5)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        q = rng.uniform(kin.lower - 0.01, kin.upper + 0.01)
        qd = rng.normal(0.0, 1.0, kin.n) * rng.choice([0.01, 1.0, 10.0])
        dt = float(rng.choice([0.001, 0.005, 0.01]))
        one = make_safe(qd, q, limits, dt)
        batch, status = make_safe_batch(qd[None], q[None], limits, dt)
        assert np.array_equal(one.qdot, batch[0]) and int(one.status) == int(status[0])
