"""Message <-> ndarray code of the nodes. Decoders validate and raise typed errors naming the bad value.

JointState positions, the jaw and poses are decoded by :mod:`rcm_control.bag.messages` (ROS-free,
shared with bag replay); re-exported here as ``joint_positions``, ``scalar_joint``, ``pose_to_matrix``.
"""

from __future__ import annotations

import array

import cv2
import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped, PoseWithCovarianceStamped, TransformStamped
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header

# The field decoders are ROS-free (they read any object with the message's fields), so the core's
# copy for bag messages serves the nodes too: one implementation of each check.
from rcm_control.bag.messages import joint_positions as joint_positions
from rcm_control.bag.messages import pose_matrix as pose_to_matrix
from rcm_control.bag.messages import scalar_joint as scalar_joint
from rcm_control.exceptions import InputError, JointNameError, NonFiniteError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import matrix_to_quat
from rcm_control.validation import as_transform, as_vector

FloatArray = npt.NDArray[np.float64]
NS_PER_S = 1_000_000_000

#: Image encodings the tracker accepts, with their channel count.
ENCODINGS = {"bgr8": 3, "rgb8": 3, "mono8": 1}


# ---------------------------------------------------------------------- time
def stamp_to_s(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def s_to_stamp(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time."""
    ns = round(t * NS_PER_S)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def source_time_s(info: dict[str, int]) -> float:
    """The DDS source timestamp (the publisher's system clock) of a subscription's message info."""
    return info["source_timestamp"] * 1e-9


def header(t: float, frame_id: str = "") -> Header:
    return Header(stamp=s_to_stamp(t), frame_id=frame_id)


# ---------------------------------------------------------------------- joint states
def joint_velocities(msg: JointState, kin: PsmKinematics, what: str = "servo_jv") -> FloatArray:
    """Velocities of a JointState command in model order (names optional, as for positions)."""
    vel = np.asarray(msg.velocity, dtype=np.float64)
    if msg.name:
        idx = kin.order_from_names(list(msg.name))
        if vel.shape != (kin.n,):
            raise ShapeError(f"{what}.velocity", (kin.n,), vel.shape)
        vel = vel[idx]
    return as_vector(vel, kin.n, f"{what}.velocity")


def joint_state(
    t: float,
    names: tuple[str, ...] | list[str],
    position: FloatArray | None = None,
    velocity: FloatArray | None = None,
    effort: FloatArray | None = None,
) -> JointState:
    msg = JointState(header=header(t), name=list(names))
    if position is not None:
        msg.position = [float(x) for x in position]
    if velocity is not None:
        msg.velocity = [float(x) for x in velocity]
    if effort is not None:
        msg.effort = [float(x) for x in effort]
    return msg


class JointPositionDecoder:
    """:func:`joint_positions` for a stream: the names -> model order mapping is cached.

    A message with the same names as the previous one costs one tuple comparison and one
    fancy index; new names go through :meth:`PsmKinematics.order_from_names` (and its errors).
    """

    def __init__(self, kin: PsmKinematics, what: str = "measured_js") -> None:
        self.kin, self.what = kin, what
        self._names: tuple[str, ...] | None = None
        self._idx: npt.NDArray[np.intp] | None = None

    def __call__(self, msg: JointState, names: tuple[str, ...] | None = None) -> FloatArray:
        """Positions (n,) in model order. Raises JointNameError, ShapeError, NonFiniteError."""
        names = tuple(msg.name) if names is None else names
        pos = np.array(msg.position, dtype=np.float64)
        if not names:
            return as_vector(pos, self.kin.n, f"{self.what}.position")
        if len(names) != pos.shape[0]:
            raise JointNameError(list(names), list(self.kin.joint_names), "names/positions differ")
        if names != self._names:
            self._idx = self.kin.order_from_names(list(names))
            self._names = names
        if pos.shape != (self.kin.n,):
            raise ShapeError(f"{self.what}.position", (self.kin.n,), pos.shape)
        if not np.isfinite(pos).all():
            raise NonFiniteError(f"{self.what}.position", pos.tolist())
        return pos[self._idx]


class JointCommandMessage:
    """One prebuilt JointState for a command stream (names set once; no per-tick validation).

    :meth:`fill` writes the stamp and the arrays in place and returns the message (publish it
    before the next :meth:`fill`; rclpy serialises on publish).
    """

    def __init__(self, names: tuple[str, ...] | list[str]) -> None:
        self.msg = JointState(name=list(names))

    def fill(
        self, t: float, position: FloatArray | None = None, velocity: FloatArray | None = None
    ) -> JointState:
        ns = round(t * NS_PER_S)
        stamp = self.msg.header.stamp
        stamp.sec, stamp.nanosec = ns // NS_PER_S, ns % NS_PER_S
        if position is not None:
            self.msg.position = _doubles(position)
        if velocity is not None:
            self.msg.velocity = _doubles(velocity)
        return self.msg


def _doubles(x: FloatArray) -> array.array[float]:
    """float64 values as array('d'): the JointState field setter takes it without a per-item check."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(x, dtype=np.float64).tobytes())
    return out


def covariance_from_msg(msg: PoseWithCovarianceStamped) -> FloatArray:
    """The 6x6 covariance [m^2, rad^2] (x, y, z, rx, ry, rz) of a PoseWithCovarianceStamped.

    Raises:
        ShapeError: not 36 values. NonFiniteError.
    """
    cov = np.array(msg.pose.covariance, dtype=np.float64)
    if cov.shape != (36,):
        raise ShapeError("lumped_error_covariance.covariance", (36,), cov.shape)
    if not np.isfinite(cov).all():
        raise NonFiniteError("lumped_error_covariance.covariance", cov.tolist())
    return cov.reshape(6, 6)


def corrections_to_msg(
    t: float, kin: PsmKinematics, in_view: FloatArray, jaw: float
) -> JointState:
    """The tracker's in-view corrections as a JointState: names wrist_pitch, wrist_yaw(, jaw)."""
    names = [*kin.joint_names[kin.n_out :], *(["jaw"] if kin.jaw is not None else [])]
    values = [*np.asarray(in_view, dtype=np.float64).tolist(), *([jaw] if kin.jaw else [])]
    return joint_state(t, names, values)


def corrections_from_msg(msg: JointState, kin: PsmKinematics) -> tuple[FloatArray, float]:
    """Inverse of :func:`corrections_to_msg`: (in-view corrections (n_in,), jaw correction).

    Raises:
        JointNameError: names other than the in-view joints (+ jaw). ShapeError, NonFiniteError.
    """
    names = [*kin.joint_names[kin.n_out :], *(["jaw"] if kin.jaw is not None else [])]
    if list(msg.name) != names:
        raise JointNameError(list(msg.name), names, "in-view correction names")
    values = as_vector(msg.position, len(names), "in_view_correction.position")
    return values[: kin.n_in], float(values[kin.n_in]) if kin.jaw is not None else 0.0


# ---------------------------------------------------------------------- poses
def matrix_to_pose(T: FloatArray) -> Pose:
    T = as_transform(T, "T")
    x, y, z, w = matrix_to_quat(T[:3, :3])
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(c) for c in T[:3, 3])
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = x, y, z, w
    return pose


def pose_stamped(t: float, frame_id: str, T: FloatArray) -> PoseStamped:
    return PoseStamped(header=header(t, frame_id), pose=matrix_to_pose(T))


def transform_stamped(t: float, frame_id: str, child: str, T: FloatArray) -> TransformStamped:
    msg = TransformStamped(header=header(t, frame_id), child_frame_id=child)
    pose = matrix_to_pose(T)
    tr = msg.transform
    tr.translation.x, tr.translation.y, tr.translation.z = (
        pose.position.x,
        pose.position.y,
        pose.position.z,
    )
    tr.rotation = pose.orientation
    return msg


def transform_to_matrix(msg: TransformStamped, what: str = "transform") -> FloatArray:
    tr = msg.transform
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (
        tr.translation.x,
        tr.translation.y,
        tr.translation.z,
    )
    pose.orientation = tr.rotation
    return pose_to_matrix(pose, what)


# ---------------------------------------------------------------------- images
def image_to_array(msg: Image, what: str = "image") -> npt.NDArray[np.uint8]:
    """sensor_msgs/Image -> (H, W, 3) BGR uint8 (mono8 is expanded; rgb8 is swapped).

    Raises:
        InputError: unknown encoding, empty image, or a data size that does not match.
    """
    ch = ENCODINGS.get(msg.encoding)
    if ch is None:
        raise InputError(
            f"{what}: unsupported encoding {msg.encoding!r} (known {sorted(ENCODINGS)})"
        )
    if msg.height == 0 or msg.width == 0:
        raise InputError(f"{what}: empty image {msg.width}x{msg.height}")
    data = np.frombuffer(msg.data, dtype=np.uint8)  # a view of the message's array, no copy
    if msg.step != msg.width * ch or data.size != msg.height * msg.step:
        raise InputError(
            f"{what}: {data.size} bytes do not match {msg.width}x{msg.height}x{ch} "
            f"(step {msg.step})"
        )
    img = (
        data.reshape(msg.height, msg.width, ch) if ch == 3 else data.reshape(msg.height, msg.width)
    )
    if msg.encoding == "rgb8":
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)  # 40x faster than a reversed-axis copy
    if ch == 1:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return img.copy()  # the caller owns its pixels (the message's buffer is not writable)


def array_to_image(t: float, frame_id: str, img: npt.NDArray[np.uint8]) -> Image:
    """(H, W, 3) BGR uint8 -> sensor_msgs/Image bgr8."""
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ShapeError("image", (-1, -1, 3), img.shape)
    msg = Image(
        header=header(t, frame_id),
        height=img.shape[0],
        width=img.shape[1],
        encoding="bgr8",
        is_bigendian=0,
        step=img.shape[1] * 3,
    )
    msg.data = img.tobytes()
    return msg


def camera_info(
    t: float,
    frame_id: str,
    width: int,
    height: int,
    K: FloatArray,
    P: FloatArray,
    D: FloatArray | None = None,
    R: FloatArray | None = None,
) -> CameraInfo:
    """A rectified pinhole CameraInfo (plumb_bob, zero distortion unless given)."""
    msg = CameraInfo(
        header=header(t, frame_id),
        width=int(width),
        height=int(height),
        distortion_model="plumb_bob",
    )
    msg.k = [float(x) for x in np.asarray(K, float).reshape(9)]
    msg.p = [float(x) for x in np.asarray(P, float).reshape(12)]
    msg.r = [float(x) for x in (np.eye(3) if R is None else np.asarray(R, float)).reshape(9)]
    msg.d = [float(x) for x in (np.zeros(5) if D is None else np.asarray(D, float)).reshape(-1)]
    return msg
