"""Tool calibration (rcm_control.tracking.tool_calibration) on a recording of a mismatched tool."""

import dataclasses

import numpy as np
import pytest
import yaml

from rcm_control.bench.tracker import BenchConfig, reading_errors, true_joints
from rcm_control.camera import MarkerGeometry, StereoCamera, load_hand_eye
from rcm_control.config import resolve
from rcm_control.exceptions import ConfigError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.features import Observation
from rcm_control.tracking.projection import ToolProjection, perturb, shaft_lines
from rcm_control.tracking.render import ToolMismatch
from rcm_control.tracking.tool_calibration import (
    CalibrationConfig,
    Recording,
    calibrate,
    fitted_kinematics,
    write_tool_yaml,
)


def _projection(kin, cam, T_c_bminus):
    lik = TrackerConfig.from_yaml().likelihood
    return ToolProjection(
        kin, cam, T_c_bminus, MarkerGeometry.from_config(), lik.image_margin, 0.0
    )


@pytest.fixture(scope="module")
def recording():
    """Features the drawn (mismatched) tool shows at 12 bench times; the states slightly off."""
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    drawn, _radii, _aspect = ToolMismatch.from_yaml().tool(kin)
    truth = _projection(drawn, cam, T_c_bminus)
    bench = BenchConfig.from_yaml()
    e = reading_errors(bench, kin)
    rng = np.random.default_rng(5)
    obs, qs, jaws, Es, cs = [], [], [], [], []
    for t in np.linspace(1.0, 19.0, 12):
        q_true, jaw_true = true_joints(bench, float(t))
        q, jaw = q_true - e, jaw_true - bench.jaw_error
        E = lumped_transform(kin, q, q_true, inverse(T_c_bminus) @ T_c_b)
        c = np.concatenate((e[kin.n_out :], [bench.jaw_error]))
        view = truth.view(E[None], c[None], q, jaw)
        per_eye = []
        for offset in (0.0, cam.baseline):
            uv, vis, _ = truth.visible(view, offset)
            lines, _ok = shaft_lines(view.T_c_nb, drawn.shaft.radius, cam, offset)
            per_eye.append((uv[0][vis[0]] + rng.normal(0.0, 0.1, (int(vis.sum()), 2)), lines[0]))
        obs.append(Observation(per_eye[0][0], per_eye[1][0], per_eye[0][1], per_eye[1][1]))
        xi = rng.normal(size=6) * np.array([3e-4] * 3 + [5e-3] * 3)  # the tracker's error
        Es.append(perturb(E[None], kin.nb_pose(q), xi[None])[0])
        qs.append(q), jaws.append(jaw), cs.append(c + rng.normal(0.0, 0.01, len(c)))
    rec = Recording(tuple(obs), np.array(qs), np.array(jaws), np.array(Es), np.array(cs))
    return kin, drawn, _projection(kin, cam, T_c_bminus), rec


@pytest.mark.slow
def test_the_fit_explains_the_recording_and_moves_the_tool_towards_the_drawn_one(recording):
    kin, drawn, proj, rec = recording
    res = calibrate(proj, rec, CalibrationConfig.from_yaml())
    assert res.pairs > 50
    assert res.rms_after_px < 0.5 * res.rms_before_px, (res.rms_before_px, res.rms_after_px)
    assert res.line_rms_after_px < res.line_rms_before_px
    true_r, model_r = drawn.shaft.radius, kin.shaft.radius
    assert abs(res.shaft_radius - true_r) < 0.5 * abs(model_r - true_r), res.shaft_radius
    p_true = np.array([m.position for m in drawn.markers])
    p_model = np.array([m.position for m in kin.markers])
    before = np.linalg.norm(p_model - p_true, axis=1)
    after = np.linalg.norm(res.markers - p_true, axis=1)
    assert after.mean() < 0.7 * before.mean(), (before * 1e3, after * 1e3)
    fitted = fitted_kinematics(kin, res)
    assert fitted.shaft.radius == res.shaft_radius
    np.testing.assert_allclose([m.position for m in fitted.markers], res.markers)


def test_the_fitted_tool_file_loads_as_the_fitted_tool(recording, tmp_path):
    kin, _drawn, proj, rec = recording
    cfg = dataclasses.replace(CalibrationConfig.from_yaml(), max_nfev=3)
    res = calibrate(proj, rec, cfg)
    out = tmp_path / "fitted.yaml"
    write_tool_yaml(resolve("lnd_400006", "tool"), res, out)
    assert "fitted" in out.read_text().splitlines()[0]
    loaded = PsmKinematics.from_config(tool=out)
    np.testing.assert_allclose([m.position for m in loaded.markers], res.markers, atol=1e-6)
    assert loaded.shaft.radius == pytest.approx(res.shaft_radius, abs=1e-6)
    assert yaml.safe_load(out.read_text())["name"] == "lnd_400006"
    q = np.array([0.1, -0.1, 0.12, 0.3, 0.2, -0.2])
    np.testing.assert_allclose(loaded.tip_pose(q), kin.tip_pose(q), atol=1e-12)


def test_with_tool_refuses_positions_of_another_tool_and_a_bad_radius():
    kin = PsmKinematics.from_config()
    p = np.array([m.position for m in kin.markers])
    with pytest.raises(ShapeError) as err:
        kin.with_tool(p[:-1])
    assert err.value.got == (len(p) - 1, 3)
    with pytest.raises(ConfigError) as err:
        kin.with_tool(p, -0.004)
    assert err.value.value == -0.004
    same = kin.with_tool(p)
    assert same.shaft == kin.shaft and same.name == kin.name
