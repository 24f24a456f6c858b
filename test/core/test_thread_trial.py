"""Thread-grasp trial goals: reachable by construction, visible, scored from ground truth."""

import json

import numpy as np
import pytest

from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.demo.thread_trial import (
    GoalResult,
    ThreadTrialConfig,
    TrialReport,
    grasp_error,
    make_goals,
)
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse

KIN = PsmKinematics.from_config()
CFG = ThreadTrialConfig.from_yaml()


@pytest.fixture(scope="module")
def goals():
    T_c_b, _ = load_hand_eye()
    cam = StereoCamera.from_config()
    return T_c_b, make_goals(KIN, T_c_b, CFG, np.random.default_rng(CFG.seed), cam)


def test_goals_are_reachable_inside_limits_and_in_view(goals):
    T_c_b, gs = goals
    cam = StereoCamera.from_config()
    assert len(gs) == CFG.n_goals
    for g in gs:
        q = g.q_true_grasp
        assert np.all(q >= KIN.lower) and np.all(q <= KIN.upper)
        jaw_tip_c = T_c_b @ KIN.frame_pose(q, "jaw_tip")
        assert grasp_error(jaw_tip_c, g.point_c) < 1e-9
        np.testing.assert_allclose(T_c_b @ KIN.tip_pose(q), g.T_c_grasp, atol=1e-12)
        # the approach pose backs off along the tool axis by approach_offset
        d = inverse(g.T_c_grasp) @ g.T_c_approach
        np.testing.assert_allclose(d[:3, 3], [0, 0, -CFG.approach_offset], atol=1e-12)
        pts = np.stack([g.T_c_grasp[:3, 3], g.T_c_approach[:3, 3]])
        uv_l, uv_r = cam.project(pts)
        assert cam.in_image(uv_l, CFG.image_margin_px).all()
        assert cam.in_image(uv_r, CFG.image_margin_px).all()


def test_unreachable_visibility_raises():
    import dataclasses

    from rcm_control.exceptions import ConfigError

    T_c_b, _ = load_hand_eye()
    far = dataclasses.replace(CFG, thread_center=(0.2, 0.2, -0.05), max_draws=50)
    with pytest.raises(ConfigError, match="visible goals"):
        make_goals(KIN, T_c_b, far, np.random.default_rng(0), StereoCamera.from_config())


def test_goals_are_deterministic_per_seed():
    T_c_b, _ = load_hand_eye()
    a = make_goals(KIN, T_c_b, CFG, np.random.default_rng(5))
    b = make_goals(KIN, T_c_b, CFG, np.random.default_rng(5))
    c = make_goals(KIN, T_c_b, CFG, np.random.default_rng(6))
    assert all(np.array_equal(x.T_c_grasp, y.T_c_grasp) for x, y in zip(a, b, strict=True))
    assert not np.allclose(a[0].point_c, c[0].point_c)


def test_report_round_trip(tmp_path):
    rep = TrialReport()
    rep.results = [
        GoalResult("rr", 0, True, 0.8, True, True, 1.2, "goal_reached"),
        GoalResult("rr", 1, False, 3.0, True, False, 4.0, "ok"),
        GoalResult("baseline", 0, False, 9.0, True, True, 1.0, "goal_reached"),
    ]
    rep.write(tmp_path, ("baseline", "rr"), 0.00177)
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["summary"] == {
        "baseline": {"successes": 0, "goals": 1},
        "rr": {"successes": 1, "goals": 2},
    }
    md = (tmp_path / "report.md").read_text()
    assert "| Success rate | 0/1 | 1/2 |" in md
