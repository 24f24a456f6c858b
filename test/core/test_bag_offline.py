"""Offline tracking plumbing with a deterministic stand-in tracker: stereo pairing, joint-state
gating and ordering, output bag, accuracy report against ground truth and recorded outputs."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from rcm_control.bag.messages import OutputMessages, joint_positions, pose_matrix
from rcm_control.bag.offline import REPORT_FILE, OfflineSettings, track_bag
from rcm_control.bag.reader import BagReader, read_messages
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.exceptions import BagError, JointNameError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3, make_transform, position_orientation_error
from rcm_control.lumped_error import LumpedEstimate

TS = default_typestore()
T = TS.types
T0 = 1_700_000_000 * 10**9
MS = 1_000_000
KIN = PsmKinematics.from_config()
SETTINGS = OfflineSettings.from_mapping(
    {
        "left_image_topic": "/l",
        "right_image_topic": "/r",
        "measured_js_topic": "/js",
        "jaw_measured_js_topic": "/jaw",
        "lumped_error_topic": "/out/lumped",
        "in_view_correction_topic": "/out/corr",
        "tool_pose_topic": "/out/pose",
        "base_minus_frame_id": "bm",
        "base_plus_frame_id": "bp",
        "sync_slop_s": 0.005,
        "joint_state_timeout_s": 0.1,
        "pair_buffer": 4,
        "ground_truth_tool_pose_topic": "/gt",
        "match_slop_s": 0.005,
        "unrelated_key": 1,
    },
    "test",
)


def q_of(t_ns: int) -> np.ndarray:
    s = (t_ns - T0) / 1e9
    return np.array([0.1 * s, -0.1, 0.1 + 0.01 * s, 0.2, 0.1, -0.1])


def pose_of(q: np.ndarray) -> np.ndarray:
    return make_transform(exp3(np.array([0.0, 0.0, q[0]])), np.array([q[0], q[2], 0.1]))


class FakeTracker:
    """Tool pose = pose_of(q) exactly; lost when the left image is all zero; records calls."""

    def __init__(self):
        self.calls = []

    def step(self, left, right, q_read, jaw_read, t):
        self.calls.append((t, left.shape, right.shape, q_read.copy(), jaw_read, not left.any()))
        est = LumpedEstimate(
            make_transform(np.eye(3), np.array([t - T0 / 1e9, 0, 0])),
            np.array([0.01, -0.02]),
            0.03,
        )
        return SimpleNamespace(estimate=est, T_c_tip=pose_of(q_read), lost=not left.any())


def header(t):
    stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="")


def image(t, value, enc="bgr8"):
    ch = 1 if enc == "mono8" else 3
    m = T["sensor_msgs/msg/Image"](
        header=header(t),
        height=4,
        width=6,
        encoding=enc,
        is_bigendian=0,
        step=6 * ch,
        data=np.full(24 * ch, value, np.uint8),
    )
    return TS.serialize_cdr(m, m.__msgtype__)


def joint_state(t, names, pos):
    m = T["sensor_msgs/msg/JointState"](
        header=header(t),
        name=list(names),
        position=np.asarray(pos, float),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    return TS.serialize_cdr(m, m.__msgtype__)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """1 s: measured_js at 200 Hz (shuffled joint order) with a 0.3 s hole, stereo at 20 Hz."""
    path = tmp_path_factory.mktemp("offline") / "in"
    out = OutputMessages(TS)
    order = [3, 0, 5, 1, 4, 2]
    names = [KIN.joint_names[i] for i in order]
    with BagWriter(path, BagWriterConfig.from_yaml()) as w:
        for topic, typ in (
            ("/js", "JointState"),
            ("/jaw", "JointState"),
            ("/l", "Image"),
            ("/r", "Image"),
            ("/gt", "PoseStamped"),
            ("/out/pose", "PoseStamped"),
        ):
            w.add_topic(
                topic, f"{'sensor' if typ != 'PoseStamped' else 'geometry'}_msgs/msg/{typ}"
            )
        for i in range(200):
            t = T0 + i * 5 * MS
            if not 400 <= i * 5 < 700:  # no joint states from 0.4 s to 0.7 s
                w.write("/js", t, joint_state(t, names, q_of(t)[order]))
            w.write("/jaw", t, joint_state(t, ["jaw"], [0.5]))
            w.write("/gt", t, out.pose_stamped(t, "cam", pose_of(q_of(t))))
        for k in range(20):
            t = T0 + k * 50 * MS + 2 * MS
            # pair 3: right eye 20 ms late -> never paired; pair 5: lost (black left image)
            w.write("/l", t, image(t, 0 if k == 5 else 100, "mono8" if k == 7 else "bgr8"))
            t_r = t + (20 * MS if k == 3 else 1 * MS)
            w.write("/r", t_r, image(t_r, 90))
            shifted = pose_of(q_of(t)) @ make_transform(np.eye(3), np.array([0.001, 0, 0]))
            w.write("/out/pose", t, out.pose_stamped(t, "cam", shifted))
    return path


def test_offline_tracking_pairs_gates_and_reports(bag, tmp_path):
    tracker = FakeTracker()
    rep = track_bag(bag, tmp_path / "out", KIN, tracker, SETTINGS, "cam")
    # 20 left images, one never paired; pairs from 0.4 to 0.7 s (+0.1 s timeout) lack joint states
    assert rep.frames == 19
    no_js = [k for k in range(20) if k != 3 and 0.5 < (k * 50 + 2) / 1000 <= 0.7 + 0.001]
    assert rep.skipped_no_joint_state == len(no_js)
    assert rep.lost == 1 and rep.tracked == 19 - len(no_js) - 1
    assert len(tracker.calls) == rep.tracked + rep.lost
    for t, ls, rs, q, jaw, _ in tracker.calls:  # joints reordered into the model order, fresh
        assert ls == rs == (4, 6, 3) and jaw == 0.5
        js_ms = [i * 5 for i in range(200) if not 400 <= i * 5 < 700]
        t_js = T0 + max(ms for ms in js_ms if T0 + ms * MS <= round(t * 1e9)) * MS
        np.testing.assert_allclose(q, q_of(t_js), atol=1e-12)
    gt, rec = rep.vs_ground_truth, rep.vs_recorded
    errs = []  # readings up to the timeout old, against the ground truth nearest in time
    for t, _, _, q, _, lost in tracker.calls:
        if not lost:
            t_gt = T0 + round((round(t * 1e9) - T0) / (5 * MS)) * 5 * MS
            errs.append(position_orientation_error(pose_of(q), pose_of(q_of(t_gt))))
    errs = np.array(errs)
    assert gt.matched == rep.tracked == len(errs)
    assert gt.position_max_m == pytest.approx(errs[:, 0].max(), abs=1e-12)
    assert gt.rotation_mean_rad == pytest.approx(errs[:, 1].mean(), abs=1e-12)
    assert rec.matched == rep.tracked
    assert rec.position_median_m == pytest.approx(0.001, abs=5e-4)
    saved = yaml.safe_load((tmp_path / "out" / REPORT_FILE).read_text())
    assert saved["tracked"] == rep.tracked and saved["vs_recorded"]["matched"] == rec.matched
    msgs = list(read_messages(tmp_path / "out"))
    by = {t: [m for m in msgs if m.topic == t] for t in ("/out/lumped", "/out/corr", "/out/pose")}
    assert all(len(v) == rep.tracked for v in by.values())
    for m_pose, m_corr, m_lump in zip(
        by["/out/pose"],
        by["/out/corr"],
        by["/out/lumped"],
        strict=False,
    ):
        assert m_pose.msg.header.frame_id == "cam" and m_lump.msg.child_frame_id == "bp"
        assert list(m_corr.msg.name) == ["wrist_pitch", "wrist_yaw", "jaw"]
        np.testing.assert_allclose(m_corr.msg.position, [0.01, -0.02, 0.03])
    np.testing.assert_allclose(
        pose_matrix(by["/out/pose"][0].msg), pose_of(tracker.calls[0][3]), atol=1e-12
    )


def test_offline_tracking_is_deterministic(bag, tmp_path):
    def run(name):
        track_bag(bag, tmp_path / name, KIN, FakeTracker(), SETTINGS, "cam")
        return [
            (m.topic, m.t_ns, bytes(m.msg))
            for m in BagReader(tmp_path / name).open().raw_messages()
        ]

    assert run("a") == run("b")


def test_offline_tracking_errors(bag, tmp_path):
    bad = dataclasses.replace(SETTINGS, left_image_topic="/nope")
    with pytest.raises(BagError, match="/nope"):
        track_bag(bag, tmp_path / "x", KIN, FakeTracker(), bad, "cam")
    with pytest.raises(BagError, match="exists"):
        track_bag(bag, bag, KIN, FakeTracker(), SETTINGS, "cam")
    m = SimpleNamespace(name=["yaw", "pitch"], position=[0.0, 0.0])
    with pytest.raises(JointNameError):
        joint_positions(m, KIN)
