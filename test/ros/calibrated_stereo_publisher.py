"""Test helper process: a static tool seen by a calibrated-style stereo rig, as dvrk_video publishes.

Usage: python calibrated_stereo_publisher.py MODE DURATION_S [--skew-ms S] [--rate-hz R]
MODE:
  rect        rendered (rectified) bgr8 images on /endoscope/{eye}/image_rect_color;
  compressed  the same as JPEG on .../image_rect_color/compressed (right eye PNG);
  raw         the rendered images distorted with OpenCV on .../image_raw (rectify: true undoes it);
  bayer       as rect, as bayer_rggb8 mosaics over best-effort QoS;
  bad_baseline  as rect, but the right P[0,3] has the wrong sign.
camera_info is calibrated-style in every mode: raw K != P, D != 0, R != I; P is the rendered
pair's. The right stamp is the left one plus the skew. measured_js and jaw/measured_js (100 Hz)
carry the mock's erroneous readings; /ground_truth/PSM1/tool_pose the true tip pose. Waits for
subscribers on the images (exit 3 after 60 s), publishes for DURATION_S, then prints the count.
"""

import argparse
import json
import time

import cv2
import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, JointState

from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import load_yaml
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3
from rcm_control.nodes import conversions as cv
from rcm_control.tracking.render import RenderConfig, StereoRenderer

MOCK = load_yaml("mock_psm", node="mock_psm")
# raw intrinsics and distortion of a calibrated-style rig (differ from the rectified P)
K_RAW = {
    "left": np.array([[868.0, 0.0, 314.0], [0.0, 871.0, 259.0], [0.0, 0.0, 1.0]]),
    "right": np.array([[874.0, 0.0, 327.0], [0.0, 876.0, 252.0], [0.0, 0.0, 1.0]]),
}
D_RAW = {
    "left": np.array([-0.11, 0.06, 0.0008, -0.0006, 0.0]),
    "right": np.array([-0.09, 0.04, -0.0005, 0.0007, 0.0]),
}
R_RECT = {
    "left": exp3(np.array([0.003, -0.004, 0.002])),
    "right": exp3(np.array([-0.002, 0.005, 0.001])),
}


def distortion_maps(eye: str, P: np.ndarray, w: int, h: int):
    """Maps raw pixel -> rectified pixel, for cv2.remap(rectified) = raw."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack((u.ravel(), v.ravel()), axis=1).reshape(-1, 1, 2)
    rect = cv2.undistortPoints(pts, K_RAW[eye], D_RAW[eye], R=R_RECT[eye], P=P[:, :3])
    rect = rect.reshape(h, w, 2).astype(np.float32)
    return rect[..., 0], rect[..., 1]


def bayer_rggb(t: float, frame: str, bgr: np.ndarray):
    """A bayer_rggb8 sensor_msgs/Image of a BGR image (R G / G B cells)."""
    h, w = bgr.shape[:2]
    m = np.empty((h, w), np.uint8)
    m[0::2, 0::2] = bgr[0::2, 0::2, 2]
    m[0::2, 1::2] = bgr[0::2, 1::2, 1]
    m[1::2, 0::2] = bgr[1::2, 0::2, 1]
    m[1::2, 1::2] = bgr[1::2, 1::2, 0]
    msg = cv.array_to_image(t, frame, bgr)
    msg.encoding, msg.step = "bayer_rggb8", w
    msg.data = m.tobytes()
    return msg


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=("rect", "compressed", "raw", "bayer", "bad_baseline"))
    ap.add_argument("duration", type=float)
    ap.add_argument("--skew-ms", type=float, default=4.0)
    ap.add_argument("--rate-hz", type=float, default=10.0)
    a = ap.parse_args()
    kin = PsmKinematics.from_config(MOCK["arm"], MOCK["tool"])
    cam = StereoCamera.from_config("camera")
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml("camera"))
    T_c_b, _ = load_hand_eye("camera")
    q_read = np.array(MOCK["initial_q"], float)
    q_true = q_read + np.array(MOCK["reading_error"], float)
    jaw_read = float(MOCK["initial_jaw"])
    jaw_true = jaw_read + float(MOCK["jaw_reading_error"])
    rng = np.random.default_rng(0)
    left, right = renderer.render(q_true, jaw_true, T_c_b, rng)
    P = {e: cam.P(e) for e in ("left", "right")}
    if a.mode == "raw":
        for eye in ("left", "right"):
            mx, my = distortion_maps(eye, P[eye], cam.width, cam.height)
            img = left if eye == "left" else right
            img = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            left, right = (img, right) if eye == "left" else (left, img)
    images = {"left": left, "right": right}
    P_pub = {e: P[e].copy() for e in P}
    if a.mode == "bad_baseline":
        P_pub["right"][0, 3] = -P_pub["right"][0, 3]
    name = "image_raw" if a.mode == "raw" else "image_rect_color"

    rclpy.init()
    node = rclpy.create_node("calibrated_stereo_publisher")
    reliability = (
        ReliabilityPolicy.BEST_EFFORT if a.mode == "bayer" else ReliabilityPolicy.RELIABLE
    )
    qos = QoSProfile(depth=10, reliability=reliability)
    img_pubs, info_pubs = {}, {}
    for eye in ("left", "right"):
        topic = f"/endoscope/{eye}/{name}"
        if a.mode == "compressed":
            img_pubs[eye] = node.create_publisher(CompressedImage, topic + "/compressed", qos)
        else:
            img_pubs[eye] = node.create_publisher(
                type(cv.array_to_image(0.0, "", left)), topic, qos
            )
        info_pubs[eye] = node.create_publisher(CameraInfo, f"/endoscope/{eye}/camera_info", qos)
    pub_js = node.create_publisher(JointState, "/PSM1/measured_js", 100)
    pub_jaw = node.create_publisher(JointState, "/PSM1/jaw/measured_js", 100)
    pub_gt = node.create_publisher(PoseStamped, "/ground_truth/PSM1/tool_pose", 10)
    encoded = {}
    if a.mode == "compressed":
        encoded["left"] = ("jpeg", cv2.imencode(".jpg", left, [cv2.IMWRITE_JPEG_QUALITY, 95])[1])
        encoded["right"] = ("png", cv2.imencode(".png", right)[1])
    T_c_tip = T_c_b @ kin.tip_pose(q_true)
    count = 0
    try:
        deadline = time.monotonic() + 60.0
        while any(p.get_subscription_count() == 0 for p in img_pubs.values()):
            if time.monotonic() > deadline:
                return 3
            time.sleep(0.01)
        t0 = time.monotonic()
        next_img = t0
        while time.monotonic() - t0 < a.duration:
            t = node.get_clock().now().nanoseconds * 1e-9
            pub_js.publish(cv.joint_state(t, kin.joint_names, q_read))
            pub_jaw.publish(cv.joint_state(t, ["jaw"], [jaw_read]))
            if time.monotonic() >= next_img:
                next_img += 1.0 / a.rate_hz
                for eye, dt in (("left", 0.0), ("right", a.skew_ms * 1e-3)):
                    frame = f"/endoscope/{eye}_frame"
                    info = cv.camera_info(
                        t + dt,
                        frame,
                        cam.width,
                        cam.height,
                        K_RAW[eye],
                        P_pub[eye],
                        D_RAW[eye],
                        R_RECT[eye],
                    )
                    info_pubs[eye].publish(info)
                    if a.mode == "compressed":
                        fmt, buf = encoded[eye]
                        msg = CompressedImage(header=cv.header(t + dt, frame), format=fmt)
                        msg.data = buf.tobytes()
                    elif a.mode == "bayer":
                        msg = bayer_rggb(t + dt, frame, images[eye])
                    else:
                        msg = cv.array_to_image(t + dt, frame, images[eye])
                    img_pubs[eye].publish(msg)
                pub_gt.publish(cv.pose_stamped(t, "/endoscope/left_frame", T_c_tip))
                count += 1
            time.sleep(0.01)
    except KeyboardInterrupt:
        pass
    finally:
        print(json.dumps({"frames": count}), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
