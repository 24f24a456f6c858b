"""Offline replay throughput: messages/s and multiple of real time on a generated bag.

Run: ``rcm-bench-bags [--duration S] [--keep DIR] [--tracker [--tracker-duration S]] [--json PATH]``.
Settings in ``config/bag_player.yaml`` (section ``rcm_bag_benchmark``). A benchmark, not a test: it
prints figures (and writes them to ``--json PATH``, :mod:`rcm_control.bench.record`).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from rcm_control.bag.reader import BagMessage, image_array
from rcm_control.bag.replay import replay
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.bench.record import write_json
from rcm_control.config import load_yaml

PROG = "rcm-bench-bags"
_NS_PER_S = 1_000_000_000
TOPICS = {
    "/endoscope/left/image_raw": "sensor_msgs/msg/Image",
    "/endoscope/right/image_raw": "sensor_msgs/msg/Image",
    "/PSM1/measured_js": "sensor_msgs/msg/JointState",
    "/PSM1/jaw/measured_js": "sensor_msgs/msg/JointState",
}


def generate(path: Path, s: dict[str, Any]) -> int:
    """Write the benchmark bag; returns its message count."""
    ts = default_typestore()
    T = ts.types
    rng = np.random.default_rng(int(s["seed"]))
    h, w = int(s["image_height"]), int(s["image_width"])
    imgs = [rng.integers(0, 256, h * w * 3, dtype=np.uint8) for _ in range(2)]
    t0 = 1_700_000_000 * _NS_PER_S
    events = []
    dur = float(s["duration_s"])
    for topic, period in (
        ("/PSM1/measured_js", 1.0 / float(s["joint_rate_hz"])),
        ("/PSM1/jaw/measured_js", 1.0 / float(s["joint_rate_hz"])),
        ("/endoscope/left/image_raw", 1.0 / float(s["image_rate_hz"])),
        ("/endoscope/right/image_raw", 1.0 / float(s["image_rate_hz"])),
    ):
        events += [(t0 + round(k * period * _NS_PER_S), topic) for k in range(int(dur / period))]
    events.sort()
    with BagWriter(path, BagWriterConfig.from_yaml(), typestore=ts) as bag:
        for topic, msgtype in TOPICS.items():
            bag.add_topic(topic, msgtype)
        for t, topic in events:
            stamp = T["builtin_interfaces/msg/Time"](sec=t // _NS_PER_S, nanosec=t % _NS_PER_S)
            hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="")
            if TOPICS[topic] == "sensor_msgs/msg/Image":
                eye = 0 if "left" in topic else 1
                msg: Any = T["sensor_msgs/msg/Image"](
                    header=hdr,
                    height=h,
                    width=w,
                    encoding="bgr8",
                    is_bigendian=0,
                    step=3 * w,
                    data=imgs[eye],
                )
            else:
                n = 6 if topic == "/PSM1/measured_js" else 1
                msg = T["sensor_msgs/msg/JointState"](
                    header=hdr,
                    name=[f"j{i}" for i in range(n)],
                    position=rng.normal(size=n),
                    velocity=np.zeros(n),
                    effort=np.zeros(0),
                )
            bag.write(topic, t, ts.serialize_cdr(msg, TOPICS[topic]))
        return bag.message_count


def _use(m: BagMessage) -> None:
    if m.msgtype == "sensor_msgs/msg/Image":
        image_array(m.msg)
    else:
        np.asarray(m.msg.position, dtype=np.float64)


def tracker_pass(settings: dict[str, Any], tmp: Path) -> dict[str, Any]:
    """Render a mock PSM session, track it offline, print and return speed and accuracy."""
    from rcm_control.bag.offline import OfflineSettings, build_tracker, track_bag
    from rcm_control.bag.synthetic import SessionSpec, record_mock_session
    from rcm_control.camera import StereoCamera, load_hand_eye
    from rcm_control.config import from_mapping
    from rcm_control.kinematics import PsmKinematics
    from rcm_control.mock_psm import MockPsm, MockPsmConfig
    from rcm_control.tracking.render import RenderConfig, StereoRenderer

    p = load_yaml("mock_psm", node="mock_psm")
    kin = PsmKinematics.from_config(p["arm"], p["tool"])
    names = {f for f in MockPsmConfig.__dataclass_fields__}
    T_c_b, T_c_bminus = load_hand_eye(p["camera_config"])
    arm = MockPsm(kin, from_mapping(MockPsmConfig, {k: p[k] for k in names}, "mock_psm"), T_c_b)
    cam = StereoCamera.from_config(p["camera_config"])
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml(p["camera_config"]))
    joint_hz = float(settings["joint_rate_hz"])
    spec = SessionSpec(
        start_ns=1_700_000_000 * _NS_PER_S,
        steps=round(float(settings["tracker_duration_s"]) * joint_hz),
        joint_period_ns=round(_NS_PER_S / joint_hz),
        frame_every=max(1, round(joint_hz / float(settings["tracker_camera_rate_hz"]))),
        qdot=tuple(settings["tracker_qdot"]),
    )
    s = OfflineSettings.from_config()
    rng = np.random.default_rng(int(settings["seed"]))
    t = time.perf_counter()
    unc = record_mock_session(tmp / "session", arm, renderer, cam, T_c_bminus, s, spec, rng)
    t_render = time.perf_counter() - t
    print(f"tracker bag: {len(unc)} stereo frames rendered in {t_render:.2f} s")
    kin2, tracker, frame = build_tracker()
    t = time.perf_counter()
    rep = track_bag(tmp / "session", tmp / "tracked", kin2, tracker, s, frame)
    wall = time.perf_counter() - t
    dur = spec.steps * spec.joint_period_ns / _NS_PER_S
    gt = rep.vs_ground_truth
    print(
        f"offline tracking  : {rep.frames / wall:6.1f} frames/s, {dur / wall:5.2f}x real time "
        f"({rep.tracked}/{rep.frames} tracked)"
    )
    if gt is not None:
        print(
            f"  tip error vs truth: median {gt.position_median_m * 1e3:.2f} mm "
            f"(uncorrected {np.median(unc[:, 0]) * 1e3:.2f} mm), "
            f"{np.degrees(gt.rotation_median_rad):.2f} deg "
            f"(uncorrected {np.degrees(np.median(unc[:, 1])):.2f} deg)"
        )
    return {
        "stereo_frames_rendered": len(unc),
        "render_s": t_render,
        "frames_per_s": rep.frames / wall,
        "real_time_x": dur / wall,
        "tracked": rep.tracked,
        "frames": rep.frames,
        "tip_position_median_mm": None if gt is None else gt.position_median_m * 1e3,
        "tip_position_median_uncorrected_mm": float(np.median(unc[:, 0]) * 1e3),
        "tip_rotation_median_deg": None if gt is None else np.degrees(gt.rotation_median_rad),
        "tip_rotation_median_uncorrected_deg": float(np.degrees(np.median(unc[:, 1]))),
    }


def main(argv: list[str] | None = None) -> int:
    settings = dict(load_yaml("bag_player", node="rcm_bag_benchmark"))
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, help="bag time to generate [s]")
    ap.add_argument("--keep", help="write the bag here (kept) instead of a temporary dir")
    ap.add_argument("--tracker", action="store_true", help="also time offline tracking")
    ap.add_argument("--tracker-duration", type=float, help="--tracker: bag time to render [s]")
    ap.add_argument("--json", metavar="PATH", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    for name, value in (
        ("--duration", args.duration),
        ("--tracker-duration", args.tracker_duration),
    ):
        if value is not None and value <= 0.0:
            ap.error(f"{name} must be positive, got {value}")
    if args.duration is not None:
        settings["duration_s"] = args.duration
    if args.tracker_duration is not None:
        settings["tracker_duration_s"] = args.tracker_duration
    figures: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.keep) if args.keep else Path(tmp) / "bench"
        t = time.perf_counter()
        n = generate(path, settings)
        t_gen = time.perf_counter() - t
        size = sum(f.stat().st_size for f in path.glob("*.mcap")) / 2**20
        dur = float(settings["duration_s"])
        print(f"bag: {n} messages, {dur:.1f} s, {size:.0f} MiB (written in {t_gen:.2f} s)")
        figures["bag"] = {"messages": n, "duration_s": dur, "size_mib": size, "write_s": t_gen}
        for key, label, decode in (
            ("raw_cdr", "raw CDR", False),
            ("decoded", "decoded + arrays", True),
        ):
            best = float("inf")
            for _ in range(int(settings["repeats"])):
                t = time.perf_counter()
                stats = replay(
                    path, {}, default=_use if decode else (lambda m: None), decode=decode
                )
                best = min(best, time.perf_counter() - t)
            print(
                f"{label:18s}: {stats.messages / best:9.0f} msg/s, {size / best:7.0f} MiB/s, "
                f"{dur / best:6.1f}x real time"
            )
            figures[key] = {
                "msg_per_s": stats.messages / best,
                "mib_per_s": size / best,
                "real_time_x": dur / best,
            }
        if args.tracker:
            figures["tracker"] = tracker_pass(settings, Path(tmp))
    if args.json:
        write_json(args.json, PROG, argv, {**settings, "tracker": args.tracker}, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
