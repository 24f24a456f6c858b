"""Bag-side message <-> array helpers for rosbags-decoded messages (the core cannot use rclpy's).

They mirror :mod:`rcm_control.nodes.conversions` (same field conventions, same joint ordering
through :meth:`PsmKinematics.order_from_names`, same in-view correction names) for messages read
with :mod:`rcm_control.bag.reader`, and build the tracker's output messages for
:class:`rcm_control.bag.writer.BagWriter` through a rosbags type store.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.bag.images import decode_compressed
from rcm_control.bag.reader import image_array
from rcm_control.exceptions import ImageEncodingError, InputError, JointNameError
from rcm_control.interfaces import __file__ as _interfaces_init
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import make_transform, matrix_to_quat, quat_to_matrix
from rcm_control.mock_psm import STATES as OPERATING_STATES
from rcm_control.validation import as_transform, as_vector

FloatArray = npt.NDArray[np.float64]
NS_PER_S = 1_000_000_000
#: Allowed deviation of a recorded quaternion's norm from 1 (as the nodes' conversions).
QUATERNION_TOL = 1e-3


#: The CRTK message types of the console's arm state, defined in rcm_control/interfaces/crtk_msgs.
CRTK_TYPES = ("crtk_msgs/msg/OperatingState", "crtk_msgs/msg/StringStamped")
_CRTK_MSG_DIR = Path(_interfaces_init).resolve().parent / "crtk_msgs" / "msg"


def crtk_definitions() -> dict[str, str]:
    """``pkg/msg/Name`` -> ros2msg text of the CRTK types, from the project's own .msg files."""
    return {t: (_CRTK_MSG_DIR / f"{t.rsplit('/', 1)[1]}.msg").read_text() for t in CRTK_TYPES}


def with_crtk_types(typestore: Any) -> Any:
    """The rosbags type store with the CRTK types registered (bags that record the console)."""
    from rosbags.typesys import get_types_from_msg

    for msgtype, text in crtk_definitions().items():
        if msgtype not in typestore.fielddefs:
            typestore.register(get_types_from_msg(text, msgtype))
    return typestore


def operating_state(msg: Any, what: str = "operating_state") -> tuple[str, bool, bool]:
    """``crtk_msgs/OperatingState`` -> (state, is_homed, is_busy).

    Raises:
        InputError: a state other than DISABLED, ENABLED, PAUSED, FAULT.
    """
    state = str(msg.state)
    if state not in OPERATING_STATES:
        raise InputError(f"{what}.state {state!r} is not one of {OPERATING_STATES}")
    return state, bool(msg.is_homed), bool(msg.is_busy)


def stamp_ns(header: Any) -> int:
    """``std_msgs/Header`` stamp in nanoseconds."""
    return int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)


def joint_positions(msg: Any, kin: PsmKinematics, what: str = "measured_js") -> FloatArray:
    """JointState positions in model order (n,).

    Raises:
        JointNameError, ShapeError, NonFiniteError.
    """
    pos = np.asarray(msg.position, dtype=np.float64)
    if len(msg.name):
        if pos.shape != (len(msg.name),):
            raise JointNameError(list(msg.name), list(kin.joint_names), "names/positions differ")
        pos = pos[kin.order_from_names(list(msg.name))]
    return as_vector(pos, kin.n, f"{what}.position")


def scalar_joint(msg: Any, name: str, what: str = "jaw") -> float:
    """The single position of a one-joint JointState (the dVRK jaw)."""
    if len(msg.name) and list(msg.name) != [name]:
        raise JointNameError(list(msg.name), [name], f"{what} expects exactly one joint")
    return float(as_vector(np.asarray(msg.position, dtype=np.float64), 1, what)[0])


def pose_matrix(msg: Any, what: str = "pose") -> FloatArray:
    """``geometry_msgs/PoseStamped`` (or Pose) -> (4, 4).

    Raises:
        NonFiniteError, InputError: non-finite values or a non-unit quaternion.
    """
    pose = getattr(msg, "pose", msg)
    p, o = pose.position, pose.orientation
    v = as_vector([p.x, p.y, p.z, o.x, o.y, o.z, o.w], 7, what)
    qn = float(np.linalg.norm(v[3:]))
    if abs(qn - 1.0) > QUATERNION_TOL:
        raise InputError(f"{what}: quaternion norm {qn:.6g} is not 1 ({v[3:].tolist()})")
    return make_transform(quat_to_matrix(v[3:] / qn), v[:3])


def bgr_image(msg: Any, topic: str = "") -> npt.NDArray[np.uint8]:
    """``sensor_msgs/Image`` or ``CompressedImage`` -> (H, W, 3) BGR uint8.

    Raw images: mono8 expanded, rgb8 swapped; compressed ones are decoded
    (:func:`rcm_control.bag.images.decode_compressed`).

    Raises:
        ImageEncodingError: any other encoding or format, an inconsistent size, bad data.
    """
    if hasattr(msg, "format") and not hasattr(msg, "encoding"):
        return decode_compressed(msg, topic)
    img = image_array(msg, topic=topic)
    enc = str(msg.encoding)
    if enc == "bgr8":
        return img
    if enc == "rgb8":
        return np.ascontiguousarray(img[:, :, ::-1])
    if enc == "mono8":
        return np.repeat(img[:, :, None], 3, axis=2)
    raise ImageEncodingError("", topic, enc, "the tracker needs bgr8, rgb8 or mono8")


class OutputMessages:
    """Builds the tracker's output messages (CDR bytes) with a rosbags type store."""

    JOINT_STATE = "sensor_msgs/msg/JointState"
    POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
    TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"

    def __init__(self, typestore: Any) -> None:
        self.ts = typestore
        self.T = typestore.types

    def _header(self, t_ns: int, frame_id: str) -> Any:
        stamp = self.T["builtin_interfaces/msg/Time"](
            sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S
        )
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def _pose(self, T: FloatArray) -> tuple[Any, Any]:
        T = as_transform(T, "T")
        x, y, z, w = matrix_to_quat(T[:3, :3])
        q = self.T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)
        return T[:3, 3], q

    def corrections(self, t_ns: int, kin: PsmKinematics, in_view: Any, jaw: float) -> memoryview:
        """In-view corrections as JointState (names as ``conversions.corrections_to_msg``)."""
        names = [*kin.joint_names[kin.n_out :], *(["jaw"] if kin.jaw is not None else [])]
        values = [*np.asarray(in_view, dtype=np.float64).tolist(), *([jaw] if kin.jaw else [])]
        msg = self.T[self.JOINT_STATE](
            header=self._header(t_ns, ""),
            name=names,
            position=np.asarray(values, dtype=np.float64),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        return self.ts.serialize_cdr(msg, self.JOINT_STATE)

    def pose_stamped(self, t_ns: int, frame_id: str, T: FloatArray) -> memoryview:
        p, q = self._pose(T)
        point = self.T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2]))
        pose = self.T["geometry_msgs/msg/Pose"](position=point, orientation=q)
        msg = self.T[self.POSE_STAMPED](header=self._header(t_ns, frame_id), pose=pose)
        return self.ts.serialize_cdr(msg, self.POSE_STAMPED)

    def transform_stamped(self, t_ns: int, frame_id: str, child: str, T: FloatArray) -> memoryview:
        p, q = self._pose(T)
        v = self.T["geometry_msgs/msg/Vector3"](x=float(p[0]), y=float(p[1]), z=float(p[2]))
        tr = self.T["geometry_msgs/msg/Transform"](translation=v, rotation=q)
        msg = self.T[self.TRANSFORM_STAMPED](
            header=self._header(t_ns, frame_id), child_frame_id=child, transform=tr
        )
        return self.ts.serialize_cdr(msg, self.TRANSFORM_STAMPED)
