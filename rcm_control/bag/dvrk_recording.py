"""Small dVRK-shaped recordings in ROS 1 ``.bag``, ROS 2 sqlite3 or MCAP (tests, examples).

:func:`write_recording` writes what a real console records of one PSM, as the real PSM2 bags
of ``../shared/data/real-dvrk/`` hold it: ``/<arm>/measured_js`` and ``setpoint_js``
(JointState with position, velocity, effort; dVRK <= 2.2 ``outer_*`` or >= 2.3 joint names),
``/<arm>/measured_cp`` and ``setpoint_cp`` (PoseStamped, ``T_frame_base @ FK(q)`` in frame
``frame_id``), at ``rate_hz``, no images. The files are written with rosbags' own writers (ROS 1
with the Noetic type store, so headers carry ``seq``), independently of the project's writer.
:func:`write_csv` writes the CSV log shape of ``psm_lnd*_fk.csv``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from rcm_control.bag.messages import FloatArray
from rcm_control.exceptions import InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import log3_batch, matrix_to_quat

FORMATS = ("rosbag1", "sqlite3", "mcap")
JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


@dataclass(frozen=True)
class Recording:
    """What :func:`write_recording` wrote: the path, the joints (N, n), the poses (N, 4, 4)."""

    path: Path
    q: FloatArray
    T: FloatArray
    stamps_ns: tuple[int, ...]


def trajectory(kin: PsmKinematics, n: int, seed: int = 0) -> FloatArray:
    """``n`` smooth joint vectors (n, kin.n) well inside the limits (insertion 0.08-0.16 m)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)[:, None]
    mid = 0.5 * (kin.lower + kin.upper)
    half = 0.5 * (kin.upper - kin.lower)
    amp = 0.4 * half * rng.uniform(0.5, 1.0, kin.n)
    phase = rng.uniform(0, 2 * np.pi, kin.n)
    freq = rng.uniform(1.0, 2.5, kin.n)
    q = mid + amp * np.sin(2 * np.pi * freq * t + phase)
    i = kin.insertion_index
    q[:, i] = 0.12 + 0.04 * np.sin(2 * np.pi * freq[i] * t[:, 0] + phase[i])
    return np.asarray(q, dtype=np.float64)


def write_recording(
    path: str | os.PathLike[str],
    kin: PsmKinematics,
    *,
    fmt: str = "rosbag1",
    arm: str = "PSM2",
    legacy_names: bool = True,
    T_frame_base: FloatArray | None = None,
    frame_id: str = "ECM",
    n: int = 200,
    rate_hz: float = 100.0,
    start_ns: int = 1_643_828_013_000_000_000,
    seed: int = 0,
    gap: tuple[int, int] | None = None,
) -> Recording:
    """Write a console recording of one PSM (see the module docstring).

    Args:
        path: ``.bag`` file (rosbag1), or the bag directory (sqlite3, mcap).
        kin: model giving ``measured_cp = T_frame_base @ kin.tip_pose(q)``.
        fmt: one of :data:`FORMATS`.
        arm: namespace of the topics.
        legacy_names: ``outer_yaw, ...`` (dVRK <= 2.2) instead of ``yaw, ...``.
        T_frame_base: constant base transform (default identity).
        frame_id: header frame of the poses.
        n: messages per topic.
        rate_hz: message rate [Hz].
        start_ns: first stamp [ns].
        seed: trajectory seed.
        gap: messages ``[a, b)`` left out of every topic (a stall of the console's stream).

    Raises:
        InputError: unknown format.
    """
    if fmt not in FORMATS:
        raise InputError(f"format {fmt!r} not in {FORMATS}")
    T_fb = np.eye(4) if T_frame_base is None else np.asarray(T_frame_base, dtype=np.float64)
    q = trajectory(kin, n, seed)
    q_sp = q + 1e-4  # the setpoint a little ahead of the reading
    T = np.stack([T_fb @ kin.tip_pose(qi) for qi in q])
    T_sp = np.stack([T_fb @ kin.tip_pose(qi) for qi in q_sp])
    names = [
        (j.legacy_names[0] if legacy_names and j.legacy_names else j.name) for j in kin.joints
    ]
    period = round(1e9 / rate_hz)
    stamps = tuple(start_ns + k * period for k in range(n))
    ros1 = fmt == "rosbag1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)
    Ty = ts.types

    def header(k: int, frame: str) -> Any:
        t = stamps[k]
        stamp = Ty["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        extra = {"seq": k} if ros1 else {}
        return Ty["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def joint_state(k: int, qk: FloatArray) -> Any:
        return Ty[JOINT_STATE](
            header=header(k, ""),
            name=names,
            position=np.asarray(qk, dtype=np.float64),
            velocity=np.zeros(kin.n),
            effort=np.full(kin.n, 0.01),
        )

    def pose(k: int, Tk: FloatArray) -> Any:
        x, y, z, w = matrix_to_quat(Tk[:3, :3])
        p = Tk[:3, 3]
        return Ty[POSE_STAMPED](
            header=header(k, frame_id),
            pose=Ty["geometry_msgs/msg/Pose"](
                position=Ty["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                orientation=Ty["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            ),
        )

    streams = [
        (f"/{arm}/measured_js", JOINT_STATE, [joint_state(k, q[k]) for k in range(n)], 0),
        (f"/{arm}/setpoint_js", JOINT_STATE, [joint_state(k, q_sp[k]) for k in range(n)], 1),
        (f"/{arm}/measured_cp", POSE_STAMPED, [pose(k, T[k]) for k in range(n)], 2),
        (f"/{arm}/setpoint_cp", POSE_STAMPED, [pose(k, T_sp[k]) for k in range(n)], 3),
    ]
    out = Path(path)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    writer: Any = (
        Writer1(out)
        if ros1
        else Writer2(
            out,
            version=9,
            storage_plugin=StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP,
        )
    )
    with writer as w:
        conns = [w.add_connection(topic, mt, typestore=ts) for topic, mt, _, _ in streams]
        for k in range(n):
            if gap is not None and gap[0] <= k < gap[1]:
                continue
            for conn, (_, mt, msgs, lag) in zip(conns, streams, strict=True):
                # log time: a little after the stamp, as a recorder receives it
                w.write(conn, stamps[k] + 100_000 * (1 + lag), ser(msgs[k], mt))
    return Recording(out, q, T, stamps)


def write_csv(path: str | os.PathLike[str], q: FloatArray, T: FloatArray) -> Path:
    """The ``psm_lnd*_fk.csv`` layout: ``traj_index, measured_q1..qN, x, y, z, rx, ry, rz``."""
    n = q.shape[1]
    rv = log3_batch(T[:, :3, :3])
    cols = ["traj_index", *(f"measured_q{i + 1}" for i in range(n))]
    cols += [f"measured_{c}" for c in ("x", "y", "z", "rx", "ry", "rz")]
    data = np.column_stack([np.arange(len(q), dtype=np.float64), q, T[:, :3, 3], rv])
    out = Path(path)
    np.savetxt(out, data, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
    return out
