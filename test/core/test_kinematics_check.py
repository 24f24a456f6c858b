"""rcm-bag kinematics: FK against the console's poses through a least-squares base transform."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rcm_control.bag import cli
from rcm_control.bag.dvrk_recording import write_csv, write_recording
from rcm_control.bag.kinematics_check import (
    KinematicsCheckConfig,
    check_poses,
    csv_samples,
    fit_rigid,
    run_check,
    tracking_quality,
)
from rcm_control.exceptions import BagError, ConfigError, InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3, make_transform

#: An ECM-like base transform: 150 deg about x, 0.2 m along x (as on the real PSM2 bags).
T_ECM_BASE = make_transform(exp3(np.array([np.radians(150.0), 0.0, 0.0])), np.array([0.2, 0, 0]))


@pytest.fixture(scope="module")
def kin() -> PsmKinematics:
    return PsmKinematics.from_config("psm_classic", "lnd_400006")


@pytest.fixture(scope="module")
def kin_si_tool() -> PsmKinematics:
    return PsmKinematics.from_config("psm_classic", "lnd_420006")


def test_fit_rigid_recovers_a_transform_and_refuses_degenerate_points():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(50, 3))
    T = make_transform(exp3(np.array([0.3, -1.2, 2.0])), np.array([0.1, -0.4, 0.7]))
    q = p @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(fit_rigid(p, q), T, atol=1e-12)
    line = np.outer(np.arange(10.0), [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="collinear"):
        fit_rigid(line, line)
    with pytest.raises(InputError, match="point sets"):
        fit_rigid(p[:2], q[:2])


def test_check_poses_shape_errors(kin):
    with pytest.raises(InputError, match="do not match"):
        check_poses(kin, np.zeros((5, 5)), np.tile(np.eye(4), (5, 1, 1)))


@pytest.mark.parametrize(("fmt", "legacy"), [("rosbag1", True), ("sqlite3", False)])
def test_right_model_recovers_the_base_transform(tmp_path, kin, fmt, legacy):
    path = tmp_path / ("r.bag" if fmt == "rosbag1" else "r")
    write_recording(path, kin, fmt=fmt, legacy_names=legacy, T_frame_base=T_ECM_BASE, n=120)
    rep = run_check(path, arm_file="psm_classic", tool="lnd_400006")
    assert rep.arm == "PSM2" and rep.frame_id == "ECM"
    assert rep.measured.residuals.n == 120
    np.testing.assert_allclose(rep.measured.T_frame_base, T_ECM_BASE, atol=1e-9)
    assert rep.measured.residuals.position_max_m < 1e-9
    assert rep.measured.residuals.rotation_max_rad < 1e-7
    assert rep.setpoint is not None and rep.setpoint.residuals.position_max_m < 1e-9
    assert not rep.wrong_model and rep.candidates == []


@pytest.mark.slow
def test_wrong_tool_is_caught_and_the_right_one_named(tmp_path, kin_si_tool, capsys):
    path = tmp_path / "si.bag"
    write_recording(path, kin_si_tool, T_frame_base=T_ECM_BASE, n=150)
    rep = run_check(path, arm_file="psm_classic", tool="lnd_400006")
    cfg = KinematicsCheckConfig.from_yaml()
    # 50.8 mm of shaft that no constant transform absorbs
    assert rep.measured.residuals.position_median_m > 10 * cfg.large_position_m
    assert rep.wrong_model
    best = rep.candidates[0]
    assert best.model == "psm_classic + lnd_420006"
    assert best.residuals.position_max_m < 1e-9
    assert [c.residuals.position_median_m for c in rep.candidates] == sorted(
        c.residuals.position_median_m for c in rep.candidates
    )
    assert cli.main(["kinematics", str(path), "--tool", "lnd_400006"]) == 0
    assert "best fit: psm_classic + lnd_420006" in capsys.readouterr().out


def test_csv_mode(tmp_path, kin, kin_si_tool, capsys):
    rec = write_recording(tmp_path / "x.bag", kin_si_tool, n=100)
    csv = write_csv(tmp_path / "psm_fk.csv", rec.q, rec.T)
    s = csv_samples(csv, 6)
    np.testing.assert_allclose(s.T, rec.T, atol=1e-12)
    rep = run_check(csv, tool="lnd_420006")
    assert not rep.wrong_model
    np.testing.assert_allclose(rep.measured.T_frame_base, np.eye(4), atol=1e-9)
    assert cli.main(["kinematics", str(csv)]) == 0  # default tool: lnd_400006, the wrong one
    out = capsys.readouterr().out
    assert "residuals are large" in out and "best fit: psm_classic + lnd_420006" in out
    bad = tmp_path / "bad.csv"
    bad.write_text("measured_q1,measured_x\n0.1,0.2\n")
    with pytest.raises(InputError, match="missing columns"):
        csv_samples(bad, 6)


def test_arm_pairs_and_config_are_checked(tmp_path, kin):
    path = tmp_path / "a.bag"
    write_recording(path, kin, arm="PSM3", n=30)
    assert run_check(path).arm == "PSM3"
    with pytest.raises(BagError, match="no /PSM1/ topics"):
        run_check(path, arm="PSM1")
    cfg = dataclasses.replace(KinematicsCheckConfig.from_yaml(), min_pairs=31)
    with pytest.raises(InputError, match="fewer than min_pairs"):
        run_check(path, cfg=cfg)
    with pytest.raises(ConfigError, match="tool file"):
        run_check(path, tool="no_such_tool")


def test_tracking_quality_finds_a_known_lag(kin):
    # setpoints at 100 Hz; readings follow them 30 ms late, sampled between the setpoints
    t_sp = np.arange(0, 400) * 10_000_000
    t_js = t_sp[10:-10] + 3_000_000

    def traj(t_ns):
        t = np.asarray(t_ns) / 1e9
        return np.column_stack([0.3 * np.sin(2 * np.pi * 0.5 * t + k) for k in range(6)])

    sp = list(zip(t_sp.tolist(), traj(t_sp), strict=True))
    js = list(zip(t_js.tolist(), traj(t_js - 30_000_000), strict=True))
    tq = tracking_quality(kin, js, sp, max_lag_s=0.1, lag_step_s=0.0005)
    assert tq is not None and tq.prismatic == (False, False, True, False, False, False)
    assert tq.lag_s == pytest.approx(0.030, abs=0.0005)
    # at zero lag the readings trail by up to 0.3 * 2 pi * 0.5 Hz * 30 ms = 0.028 rad
    assert min(tq.deviation_max) > 0.02
    assert max(tq.deviation_max_lagged) < 0.1 * min(tq.deviation_max)
    assert tracking_quality(kin, js[:1], sp, 0.1, 0.001) is None


def test_bag_reports_tracking_of_the_setpoints(tmp_path, kin):
    path = tmp_path / "t.bag"
    write_recording(path, kin, n=80)  # setpoint = reading + 1e-4 on every joint, no lag
    tq = run_check(path).tracking
    assert tq is not None and tq.lag_s == 0.0
    np.testing.assert_allclose(tq.deviation_median, 1e-4, rtol=1e-6)
