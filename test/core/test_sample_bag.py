"""The shipped sample bag (bags/sample): content and size as the issue asks, the real tracker
replayed over it offline against its recorded ground truth, replay and generator determinism,
and the compressed-image path (decode errors, raw-topic fallback)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from rcm_control.bag.images import decode_compressed, encode_jpeg
from rcm_control.bag.make_sample import SampleBagConfig, make_sample_bag, mock_psm_settings
from rcm_control.bag.messages import bgr_image, joint_positions, pose_matrix, stamp_ns
from rcm_control.bag.offline import build_tracker, track_bag
from rcm_control.bag.reader import BagReader
from rcm_control.bag.replay import ReplayWindow
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import load_yaml
from rcm_control.exceptions import BagError, ConfigError, ImageEncodingError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import position_orientation_error

SAMPLE = Path(__file__).resolve().parents[2] / "bags" / "sample"
CFG = SampleBagConfig.from_yaml()
RIG = "/endoscope"
IMAGES = [f"{RIG}/left/image_raw/compressed", f"{RIG}/right/image_raw/compressed"]
# Accuracy thresholds of the replayed tracker against the recorded ground truth. The hidden joint
# errors of config/mock_psm.yaml put the uncorrected tool tip ~8.5 mm / ~19 deg away; the tracker
# reaches ~0.6-1.4 mm median, ~1-1.5 deg (first frames included: it starts from the uncorrected
# pose). The bounds leave 2-3x headroom for tracker tuning while a broken pipeline (wrong colour
# order, wrong topics, wrong stamps, a diverging filter) stays far outside them.
MAX_MEDIAN_POSITION_M = 0.0025
MAX_P95_POSITION_M = 0.005
MAX_MEDIAN_ROTATION_RAD = math.radians(3.0)
MAX_SHARE_OF_UNCORRECTED = 0.3  # median errors must also be below 30 % of the uncorrected ones
MIN_TRACKED_SHARE = 0.9


def uncorrected_errors(path: Path) -> np.ndarray:
    """Per ground-truth sample: error of T_c_bminus FK(q_read) (what the arm reports)."""
    p, s = mock_psm_settings(CFG.mock_psm_config)
    kin = PsmKinematics.from_config(p["arm"], p["tool"])
    _, T_c_bminus = load_hand_eye(p["camera_config"])
    q_read, errs = {}, []
    with BagReader(path) as r:
        for m in r.messages([s.measured_js_topic, s.ground_truth_tool_pose_topic]):
            t = stamp_ns(m.msg.header)
            if m.topic == s.measured_js_topic:
                q_read[t] = joint_positions(m.msg, kin)
            elif t in q_read:
                T = T_c_bminus @ kin.tip_pose(q_read[t])
                errs.append(position_orientation_error(T, pose_matrix(m.msg)))
    return np.array(errs)


def test_sample_bag_content():
    size = sum(f.stat().st_size for f in SAMPLE.glob("*.mcap"))
    assert 0 < size <= 20 * 2**20
    p = load_yaml(CFG.mock_psm_config, node="mock_psm")
    cam = StereoCamera.from_config(p["camera_config"])
    with BagReader(SAMPLE) as r:
        assert not r.truncated_files and not r.problems
        assert (r.end_ns - r.start_ns) / 1e9 >= 10.0
        topics = r.topics
        types = {
            p["measured_js_topic"]: "sensor_msgs/msg/JointState",
            p["jaw_measured_js_topic"]: "sensor_msgs/msg/JointState",
            p["servo_jv_topic"]: "sensor_msgs/msg/JointState",
            p["ground_truth_js_topic"]: "sensor_msgs/msg/JointState",
            p["ground_truth_tool_pose_topic"]: "geometry_msgs/msg/PoseStamped",
            IMAGES[0]: "sensor_msgs/msg/CompressedImage",
            IMAGES[1]: "sensor_msgs/msg/CompressedImage",
            f"{RIG}/left/camera_info": "sensor_msgs/msg/CameraInfo",
            f"{RIG}/right/camera_info": "sensor_msgs/msg/CameraInfo",
        }
        assert {t: i.msgtype for t, i in topics.items()} == types
        frames = topics[IMAGES[0]].count
        assert frames == topics[IMAGES[1]].count >= 10 * CFG.camera_rate_hz
        assert topics[p["measured_js_topic"]].count >= 10 * CFG.joint_rate_hz
        first = next(r.messages([IMAGES[1]]))
        assert first.msg.format == "bgr8; jpeg compressed bgr8"
        img = bgr_image(first.msg, IMAGES[1])
        assert img.shape == (cam.height, cam.width, 3) and img.dtype == np.uint8
        info = next(r.messages([f"{RIG}/right/camera_info"])).msg
        np.testing.assert_allclose(np.reshape(info.p, (3, 4)), cam.P("right"))
        assert stamp_ns(info.header) == stamp_ns(first.msg.header)
    custom = yaml.safe_load((SAMPLE / "metadata.yaml").read_text())
    assert custom["rosbag2_bagfile_information"]["custom_data"]["seed"] == str(CFG.seed)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    out = tmp_path_factory.mktemp("sample") / "replay"
    kin, tracker, frame = build_tracker()
    _, settings = mock_psm_settings(CFG.mock_psm_config)
    return track_bag(SAMPLE, out, kin, tracker, settings, frame), out, settings


@pytest.mark.slow
def test_sample_replay_tracker_accuracy(replayed):
    rep, _, _ = replayed
    assert rep.image_topics == IMAGES  # the compressed topics were found from the raw names
    assert rep.errors == 0 and rep.skipped_no_joint_state == 0 and rep.dropped_inputs == 0
    assert rep.frames == round(CFG.duration_s * CFG.camera_rate_hz) + 1
    assert rep.tracked >= MIN_TRACKED_SHARE * rep.frames
    gt = rep.vs_ground_truth
    assert gt.matched == rep.tracked
    unc = uncorrected_errors(SAMPLE)
    assert len(unc) == round(CFG.duration_s * CFG.joint_rate_hz) + 1
    unc_pos, unc_rot = np.median(unc[:, 0]), np.median(unc[:, 1])
    assert gt.position_median_m < min(MAX_MEDIAN_POSITION_M, MAX_SHARE_OF_UNCORRECTED * unc_pos)
    assert gt.position_p95_m < MAX_P95_POSITION_M
    assert gt.rotation_median_rad < min(
        MAX_MEDIAN_ROTATION_RAD, MAX_SHARE_OF_UNCORRECTED * unc_rot
    )


@pytest.mark.slow
def test_sample_replay_is_deterministic(replayed, tmp_path):
    """A second run over the first 2 s gives exactly the first run's outputs there."""
    _, out, settings = replayed
    kin, tracker, frame = build_tracker()
    window = ReplayWindow(0.0, 2.0)
    rep2 = track_bag(SAMPLE, tmp_path / "again", kin, tracker, settings, frame, window=window)
    assert rep2.frames == round(2.0 * CFG.camera_rate_hz)

    def outputs(path, stop_ns=None):
        with BagReader(path) as r:
            return [
                (m.topic, m.t_ns, bytes(m.msg))
                for m in r.raw_messages()
                if stop_ns is None or m.t_ns < stop_ns
            ]

    again = outputs(tmp_path / "again")
    assert len(again) == 3 * rep2.tracked > 0
    assert again == outputs(out, stop_ns=rep2.last_ns + 1)


@pytest.mark.slow
def test_generator_is_deterministic_per_seed(tmp_path):
    cfg = dataclasses.replace(CFG, duration_s=0.2)
    a = make_sample_bag(cfg, tmp_path / "a" / "bag")
    b = make_sample_bag(cfg, tmp_path / "b" / "bag")
    c = make_sample_bag(dataclasses.replace(cfg, seed=cfg.seed + 1), tmp_path / "c" / "bag")
    assert a.frames == 3 and a.duration_s == pytest.approx(0.2)
    data = [(p.path / "bag_0.mcap").read_bytes() for p in (a, b, c)]
    assert data[0] == data[1] and data[0] != data[2]
    with pytest.raises(BagError, match="exists"):
        make_sample_bag(cfg, tmp_path / "a" / "bag")
    with pytest.raises(BagError, match="max_size_mb"):
        make_sample_bag(dataclasses.replace(cfg, max_size_mb=0.1), tmp_path / "d", force=True)
    assert not (tmp_path / "d").exists()


def test_sample_config_validation():
    with pytest.raises(ConfigError, match="camera_rate_hz"):
        dataclasses.replace(CFG, camera_rate_hz=7.0)


class _Compressed:
    def __init__(self, fmt, data):
        self.format, self.data = fmt, data


def test_compressed_image_round_trip_and_errors():
    v, u = np.mgrid[0:48, 0:64]
    img = np.stack([2 * u, 3 * v, u + v + 60], axis=2).astype(np.uint8)  # smooth: JPEG-friendly
    img[:, :32] = (200, 20, 10)  # blue in BGR: a channel swap would show
    jpg = encode_jpeg(img, 95)
    out = decode_compressed(_Compressed("bgr8; jpeg compressed bgr8", jpg))
    assert out.shape == img.shape
    assert np.abs(out.astype(int) - img.astype(int)).mean() < 4.0
    assert out[:, 4:28, 0].mean() > 180 and out[:, 4:28, 2].mean() < 40
    with pytest.raises(ImageEncodingError, match="format"):
        decode_compressed(_Compressed("tiff", jpg), "/cam/compressed")
    with pytest.raises(ImageEncodingError, match="no compressed data"):
        decode_compressed(_Compressed("jpeg", b""))
    with pytest.raises(ImageEncodingError, match="do not decode"):
        decode_compressed(_Compressed("jpeg", jpg[: len(jpg) // 50]))
    with pytest.raises(ConfigError, match="jpeg_quality"):
        encode_jpeg(img, 0)
    with pytest.raises(ImageEncodingError):
        encode_jpeg(img[:, :, 0], 90)


@pytest.mark.slow
def test_corrupt_jpeg_is_reported_and_the_rest_tracked(tmp_path):
    """A frame whose JPEG does not decode counts as an error; every other frame is tracked."""
    small = make_sample_bag(dataclasses.replace(CFG, duration_s=0.5), tmp_path / "small")
    ts = default_typestore()
    bad = tmp_path / "bad"
    with BagReader(small.path) as r, BagWriter(bad, BagWriterConfig.from_yaml()) as w:
        for t in r.topics.values():
            w.add_topic(t.topic, t.msgtype)
        corrupted = False
        for m in r.raw_messages():
            data = m.msg
            if m.topic == IMAGES[0] and m.t_ns > r.start_ns and not corrupted:
                msg = r.decode(m.topic, m.msgtype, m.msg)
                msg.data = msg.data[:100]  # truncated JPEG
                data, corrupted = ts.serialize_cdr(msg, m.msgtype), True
            w.write(m.topic, m.t_ns, data)
    kin, tracker, frame = build_tracker()
    _, settings = mock_psm_settings(CFG.mock_psm_config)
    rep = track_bag(bad, tmp_path / "out", kin, tracker, settings, frame)
    assert corrupted and rep.frames == small.frames
    assert rep.errors == 1 and rep.tracked + rep.lost == small.frames - 1
    assert any("do not decode" in p for p in rep.problems)
