"""Test helper process: publishes stereo bgr8 images and JointState at fixed rates, prints counts.

Usage: python stereo_publisher.py DURATION_S IMAGE_HZ JS_HZ WIDTH HEIGHT [--forever]
Waits until every publisher has a subscriber (exit 3 after 60 s), publishes for DURATION_S
(or until SIGINT with --forever), waits for all acks, then prints a JSON dict topic -> count.
"""

import json
import sys
import time

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState

LEFT, RIGHT, JS = "/endoscope/left/image_raw", "/endoscope/right/image_raw", "/PSM1/measured_js"


def main() -> int:
    duration, img_hz, js_hz = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    width, height = int(sys.argv[4]), int(sys.argv[5])
    forever = "--forever" in sys.argv
    rclpy.init()
    node = rclpy.create_node("stereo_publisher")
    # Deep writer histories: a sample lost on the wire under load is repaired by a reliable
    # resend only while the writer still holds it (Fast DDS heartbeats come every few seconds).
    img_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    js_qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {
        LEFT: node.create_publisher(Image, LEFT, img_qos),
        RIGHT: node.create_publisher(Image, RIGHT, img_qos),
        JS: node.create_publisher(JointState, JS, js_qos),
    }
    counts = dict.fromkeys(pubs, 0)
    rng = np.random.default_rng(0)
    images = {}
    for topic in (LEFT, RIGHT):
        m = Image(height=height, width=width, encoding="bgr8", step=3 * width)
        m.header.frame_id = topic.split("/")[2]
        m.data = rng.integers(0, 256, height * width * 3, dtype=np.uint8).tobytes()
        images[topic] = m
    try:
        deadline = time.monotonic() + 60.0
        while any(p.get_subscription_count() == 0 for p in pubs.values()):
            if time.monotonic() > deadline:
                return 3
            time.sleep(0.01)
        t0 = time.monotonic()
        next_img, next_js = t0, t0
        while forever or time.monotonic() - t0 < duration:
            now = time.monotonic()
            if now >= next_js:
                js = JointState(name=["yaw", "pitch", "insertion"])
                js.header.stamp = node.get_clock().now().to_msg()
                js.position = [0.1 * counts[JS], 0.2, 0.05]
                pubs[JS].publish(js)
                counts[JS] += 1
                next_js += 1.0 / js_hz
            if now >= next_img:
                for topic in (LEFT, RIGHT):
                    images[topic].header.stamp = node.get_clock().now().to_msg()
                    pubs[topic].publish(images[topic])
                    counts[topic] += 1
                next_img += 1.0 / img_hz
            time.sleep(max(0.0, min(next_js, next_img) - time.monotonic()))
        for p in pubs.values():
            p.wait_for_all_acked(Duration(seconds=10.0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(json.dumps(counts), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
