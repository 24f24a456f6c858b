"""Offline tracking with the real tracker on a synthetic recording (mock PSM + renderer): it
beats the uncorrected kinematics against the ground truth, and the same bag gives the same
outputs twice."""

from __future__ import annotations

import numpy as np
import pytest

from rcm_control.bag.offline import OfflineSettings, build_tracker, track_bag
from rcm_control.bag.reader import BagReader
from rcm_control.bag.synthetic import SessionSpec, record_mock_session
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import from_mapping, load_yaml
from rcm_control.kinematics import PsmKinematics
from rcm_control.mock_psm import MockPsm, MockPsmConfig
from rcm_control.tracking.render import RenderConfig, StereoRenderer

# 2 s at 100 Hz joints and 20 Hz stereo, slow yaw and roll [rad/s]
SPEC = SessionSpec(
    start_ns=1_700_000_000 * 10**9,
    steps=200,
    joint_period_ns=10_000_000,
    frame_every=5,
    qdot=(0.05, 0.0, 0.0, 0.2, 0.0, 0.0),
)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    kin = PsmKinematics.from_config()
    p = load_yaml("mock_psm", node="mock_psm")
    keys = ("initial_q", "initial_jaw", "reading_error", "jaw_reading_error", "command_timeout_s")
    T_c_b, T_c_bminus = load_hand_eye(p["camera_config"])
    arm = MockPsm(kin, from_mapping(MockPsmConfig, {k: p[k] for k in keys}, "mock_psm"), T_c_b)
    cam = StereoCamera.from_config(p["camera_config"])
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml(p["camera_config"]))
    s = OfflineSettings.from_config()
    path = tmp_path_factory.mktemp("offline_tracker") / "rec"
    rng = np.random.default_rng(int(p["seed"]))
    uncorrected = record_mock_session(path, arm, renderer, cam, T_c_bminus, s, SPEC, rng)
    return path, uncorrected, s


def run(recording, out):
    path, _, s = recording
    kin, tracker, frame = build_tracker()
    return track_bag(path, out, kin, tracker, s, frame)


def test_offline_tracker_beats_uncorrected_kinematics(recording, tmp_path):
    rep = run(recording, tmp_path / "out")
    _, uncorrected, _ = recording
    assert rep.frames == SPEC.steps // SPEC.frame_every == len(uncorrected)
    assert rep.errors == 0 and rep.tracked >= 0.8 * rep.frames
    gt = rep.vs_ground_truth
    assert gt.matched == rep.tracked
    # the hidden joint errors put the uncorrected tip mm away; tracking must remove most of it
    assert gt.position_median_m < 0.5 * np.median(uncorrected[:, 0])
    assert gt.rotation_median_rad < 0.5 * np.median(uncorrected[:, 1])


def test_offline_tracker_is_deterministic(recording, tmp_path):
    def outputs(name):
        run(recording, tmp_path / name)
        with BagReader(tmp_path / name) as r:
            return [(m.topic, m.t_ns, m.msg) for m in r.messages()]

    first, second = outputs("a"), outputs("b")
    assert len(first) > 0 and len(first) == len(second)
    for (ta, ka, ma), (tb, kb, mb) in zip(first, second, strict=True):
        assert (ta, ka) == (tb, kb)
        if hasattr(ma, "pose"):
            p, q = ma.pose.position, mb.pose.position
            assert (p.x, p.y, p.z) == (q.x, q.y, q.z)
        elif hasattr(ma, "position"):
            np.testing.assert_array_equal(ma.position, mb.position)
        else:
            a, b = ma.transform.rotation, mb.transform.rotation
            assert (a.x, a.y, a.z, a.w) == (b.x, b.y, b.z, b.w)
