"""The frozen-camera check: an unchanged image is a fault only while the joints move."""

import dataclasses

import numpy as np
import pytest

from rcm_control.config import from_node_yaml
from rcm_control.exceptions import InputError
from rcm_control.frozen_camera import FrozenCameraConfig, FrozenCameraDetector, FrozenCameraError

CFG = from_node_yaml(FrozenCameraConfig, "tracker_node", "rcm_tracker")
Q0 = np.array([0.1, -0.1, 0.12, 0.2, 0.1, -0.1])
RNG = np.random.default_rng(3)


def image(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (512, 640, 3), dtype=np.uint8)


def test_same_image_with_the_arm_still_is_not_frozen() -> None:
    det = FrozenCameraDetector(CFG, 6)
    img = image(0)
    for k in range(20):
        det.check("left", img, 0.1 * k, Q0 + 1e-4 * k)  # 2e-3 rad in all: below every threshold


def test_same_image_while_a_joint_moves_is_frozen_until_the_image_changes() -> None:
    det = FrozenCameraDetector(CFG, 6)
    img = image(0)
    det.check("left", img, 0.0, Q0)
    det.check("right", image(1), 0.0, Q0)
    roll = Q0.copy()
    for k in range(1, 5):  # roll creeps 0.015 rad per frame: frozen once past 0.05 rad
        roll[3] = Q0[3] + 0.015 * k
        det.check("right", image(1 + k), 0.1 * k, roll)  # the right eye is live
        if 0.015 * k <= CFG.frozen_camera_min_motion[3]:
            det.check("left", img, 0.1 * k, roll)
        else:
            with pytest.raises(FrozenCameraError, match="left camera frozen") as err:
                det.check("left", img, 0.1 * k, roll)
            assert err.value.eye == "left" and err.value.seconds == pytest.approx(0.1 * k)
            assert np.argmax(err.value.motion) == 3
    det.check("left", image(7), 0.6, roll)  # a new image: live again
    det.check("left", image(7), 0.7, roll)


def test_sensor_noise_is_a_live_camera() -> None:
    det = FrozenCameraDetector(CFG, 6)
    base = image(0).astype(np.int16)
    for k in range(10):
        noisy = np.clip(base + RNG.integers(-3, 4, base.shape), 0, 255).astype(np.uint8)
        det.check("left", noisy, 0.1 * k, Q0 + 0.03 * k)


def test_motion_thresholds_must_match_the_joints() -> None:
    bad = dataclasses.replace(CFG, frozen_camera_min_motion=(0.1, 0.1))
    with pytest.raises(InputError, match="2 values for 6 joints"):
        FrozenCameraDetector(bad, 6)
