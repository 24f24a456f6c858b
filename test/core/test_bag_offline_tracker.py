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
    keys = (
        "initial_q", "initial_jaw", "reading_error", "jaw_reading_error", "command_timeout_s",
        "max_step_s",
    )  # fmt: skip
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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_open_loop_controller_on_recorded_goal(tmp_path):
    from rcm_control.bag.messages import OutputMessages
    from rcm_control.bag.open_loop import build_open_loop
    from rcm_control.bag.writer import default_typestore
    from rcm_control.linalg import make_transform

    kin = PsmKinematics.from_config()
    p = load_yaml("mock_psm", node="mock_psm")
    keys = (
        "initial_q", "initial_jaw", "reading_error", "jaw_reading_error", "command_timeout_s",
        "max_step_s",
    )  # fmt: skip
    T_c_b, T_c_bminus = load_hand_eye(p["camera_config"])
    arm = MockPsm(kin, from_mapping(MockPsmConfig, {k: p[k] for k in keys}, "mock_psm"), T_c_b)
    cam = StereoCamera.from_config(p["camera_config"])
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml(p["camera_config"]))
    ctl = build_open_loop(kin)
    ts = default_typestore()
    out = OutputMessages(ts)
    t_goal = SPEC.start_ns + 500_000_000
    # goal: 5 mm beside the true tip at the start; recorded commands: all zero (10 ms grid)
    T_goal = make_transform(np.eye(3), np.array([0.005, 0.0, 0.0])) @ arm.T_c_tip_true()
    zero = ts.types["sensor_msgs/msg/JointState"]
    extra = [
        (
            ctl.s.goal_topic,
            "geometry_msgs/msg/PoseStamped",
            t_goal,
            out.pose_stamped(t_goal, ctl.s.camera_frame_id, T_goal),
        )
    ]
    for i in range(SPEC.steps):
        t = SPEC.start_ns + i * SPEC.joint_period_ns
        stamp = ts.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        m = zero(
            header=ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
            name=list(kin.joint_names),
            position=np.zeros(0),
            velocity=np.zeros(6),
            effort=np.zeros(0),
        )
        extra.append(
            (ctl.s.servo_jv_topic, zero.__msgtype__, t, ts.serialize_cdr(m, m.__msgtype__))
        )
    q_true = {}  # bag time -> true joints, to check the direction of each command
    step = arm.step

    def step_and_log(t, dt):
        step(t, dt)
        q_true[round(t * 1e9)] = arm.q_true.copy()

    arm.step = step_and_log
    s = OfflineSettings.from_config()
    bag = tmp_path / "goal"
    record_mock_session(
        bag, arm, renderer, cam, T_c_bminus, s, SPEC, np.random.default_rng(1), extra=extra
    )
    kin2, tracker, frame = build_tracker()
    rep = track_bag(bag, tmp_path / "out", kin2, tracker, s, frame, controller=ctl)
    span_ns = (SPEC.steps - 1) * SPEC.joint_period_ns
    assert rep.commands == span_ns // ctl.period_ns + 1  # one tick per period of bag time
    st = rep.command_status
    assert st.get("no_goal", 0) > 0 and st.get("ok", 0) + st.get("goal_reached", 0) > 0
    cmds = np.array([v for _, v in ctl.commands])
    assert np.isfinite(cmds).all()
    moving = [i for i, (t, _) in enumerate(ctl.commands) if t >= t_goal]
    assert np.abs(cmds[moving]).max() > 0.0 and np.abs(cmds[: moving[0]]).max() == 0.0
    # applied to the true arm, every command after the goal would move the tip towards it
    stamps = np.array(sorted(q_true))
    toward = []
    for t, v in ctl.commands:
        if t > t_goal:
            q = q_true[int(stamps[np.searchsorted(stamps, t, side="right") - 1])]
            d0, d1 = (
                np.linalg.norm((T_c_b @ kin.tip_pose(q + v * h))[:3, 3] - T_goal[:3, 3])
                for h in (0.0, 1e-3)
            )
            toward.append(d1 < d0)
    assert len(toward) > 100 and np.mean(toward) >= 0.95
    # against all-zero recorded commands (every tick within the slop of one) the difference is
    # the command itself
    vs = rep.vs_recorded_commands
    assert vs.matched == rep.commands
    assert vs.rms == pytest.approx(float(np.sqrt(np.mean(cmds**2))), rel=1e-12)
    assert vs.max == pytest.approx(float(np.abs(cmds).max()), rel=1e-12)
    with BagReader(tmp_path / "out") as r:
        assert r.topics[ctl.s.servo_jv_topic].count == rep.commands
