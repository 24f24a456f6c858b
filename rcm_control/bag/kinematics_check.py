"""Kinematic consistency check: the project's forward kinematics against the console's own poses.

The dVRK publishes ``measured_cp = T_frame_base @ FK(measured_js)`` with one constant
``T_frame_base`` (identity, a base frame from the system file, or the SUJ/ECM chain to the
camera: frame ``ECM``). For every time-matched ``measured_js`` / ``measured_cp`` pair of a
recording, :func:`check_poses` computes ``FK(q)`` with :class:`rcm_control.kinematics.PsmKinematics`
(Pinocchio), fits ``T_frame_base`` by least squares over the whole recording (Kabsch on the
tool-tip positions: rotation and translation in closed form) and reports the position and
rotation residuals. With the right arm and tool files the residuals are the console's rounding;
a wrong tool (the LND 400006 model on a recording of the 420006, whose shaft is 50.8 mm longer)
leaves millimetres that no constant transform absorbs. :func:`best_models` then tries the
shipped arm and tool files and names the one that fits best.

Sources: a bag (``measured_js`` + ``measured_cp`` of one arm, any format the reader reads) or a
CSV of joint readings and poses in the base frame (columns ``measured_q1..qN``,
``measured_x, y, z`` [m], ``measured_rx, ry, rz`` rotation vector [rad]).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rcm_control.bag.arm import find_arm
from rcm_control.bag.messages import FloatArray, joint_positions, pose_matrix, stamp_ns
from rcm_control.bag.reader import BagReader
from rcm_control.config import config_dir, from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError, InputError, RcmError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3_batch, log3_batch, make_transform

#: CSV column names (``{prefix}q{i}`` for joint i, 1-based).
CSV_PREFIX = "measured_"
CSV_POSITION = ("x", "y", "z")
CSV_ROTATION = ("rx", "ry", "rz")


@dataclass(frozen=True)
class KinematicsCheckConfig:
    """``kinematics_check`` of ``config/bag_tools.yaml``."""

    measured_js: str = param("topic under /<arm>/ of the joint readings")
    measured_cp: str = param("topic under /<arm>/ of the console's pose")
    setpoint_js: str = param("topic under /<arm>/ of the joint setpoints")
    setpoint_cp: str = param("topic under /<arm>/ of the console's setpoint pose")
    match_slop_s: float = param("max stamp difference of a reading and its pose [s]", 0.0, 1.0)
    min_pairs: int = param("fewest matched pairs accepted [-]", 3, 10**9)
    large_position_m: float = param("median position residual called wrong [m]", 0.0, 1.0)
    large_rotation_rad: float = param("median rotation residual called wrong [rad]", 0.0, 3.2)
    max_lag_s: float = param("largest lag of measured_js behind setpoint_js searched [s]", 0, 5)
    lag_step_s: float = param("lag search step [s]", 1e-5, 1.0)
    arms: tuple[str, ...] = param("candidate arm files (empty = all shipped)")
    tools: tuple[str, ...] = param("candidate tool files (empty = all shipped)")

    @classmethod
    def from_yaml(cls, name: str = "bag_tools") -> KinematicsCheckConfig:
        """Read the ``kinematics_check`` section of ``config/<name>.yaml``.

        Raises:
            ConfigError: a missing or invalid value.
        """
        data = load_yaml(name)
        section = data.get("kinematics_check")
        if not isinstance(section, dict):
            raise ConfigError(f"{name}.kinematics_check", section, "missing section")
        return from_mapping(cls, section, f"{name}.kinematics_check")  # type: ignore[no-any-return]


@dataclass(frozen=True)
class Residuals:
    """Median / p95 / max of the position [m] and rotation [rad] residuals over ``n`` pairs."""

    n: int
    position_median_m: float
    position_p95_m: float
    position_max_m: float
    rotation_median_rad: float
    rotation_p95_rad: float
    rotation_max_rad: float

    @classmethod
    def of(cls, pos: FloatArray, rot: FloatArray) -> Residuals:
        def stats(x: FloatArray) -> tuple[float, float, float]:
            return float(np.median(x)), float(np.percentile(x, 95.0)), float(np.max(x))

        return cls(int(pos.size), *stats(pos), *stats(rot))

    def large(self, cfg: KinematicsCheckConfig) -> bool:
        """Whether the medians exceed the configured thresholds."""
        return (
            self.position_median_m > cfg.large_position_m
            or self.rotation_median_rad > cfg.large_rotation_rad
        )


@dataclass(frozen=True)
class PoseFit:
    """The fitted constant transform and the residuals left.

    Attributes:
        model: ``"<arm> + <tool>"`` of the kinematics used.
        T_frame_base: 4x4, the console's frame <- the RCM (base of the DH chain).
        residuals: what the fit leaves.
    """

    model: str
    T_frame_base: FloatArray
    residuals: Residuals

    def as_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "T_frame_base": np.round(self.T_frame_base, 9).tolist(),
            **dataclasses.asdict(self.residuals),
        }


def fit_rigid(p_src: FloatArray, p_dst: FloatArray) -> FloatArray:
    """Least-squares rigid transform ``T`` with ``p_dst ~ R p_src + t`` (Kabsch), (4, 4).

    Raises:
        InputError: shapes differ, fewer than 3 points, or the points are collinear.
    """
    a, b = np.asarray(p_src, dtype=np.float64), np.asarray(p_dst, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 3:
        raise InputError(f"fit_rigid needs two (N>=3, 3) point sets, got {a.shape} and {b.shape}")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, S, Vt = np.linalg.svd(H)
    if S[1] <= 1e-12 * max(S[0], 1e-300):
        raise InputError(f"fit_rigid: the points are collinear (singular values {S.tolist()})")
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0)])
    R = Vt.T @ D @ U.T
    return make_transform(R, cb - R @ ca)


def residuals(T_frame_base: FloatArray, T_fk: FloatArray, T_meas: FloatArray) -> Residuals:
    """Residuals of ``T_meas ~ T_frame_base @ T_fk`` over (N, 4, 4) stacks."""
    pred = T_frame_base @ T_fk
    pos = np.linalg.norm(pred[:, :3, 3] - T_meas[:, :3, 3], axis=1)
    R_err = np.swapaxes(pred[:, :3, :3], 1, 2) @ T_meas[:, :3, :3]
    rot = np.linalg.norm(log3_batch(R_err), axis=1)
    return Residuals.of(pos, rot)


def check_poses(kin: PsmKinematics, q: FloatArray, T_meas: FloatArray, model: str = "") -> PoseFit:
    """Fit the constant base transform of ``T_meas ~ T @ FK(q)`` and return the residuals.

    Args:
        kin: kinematic model (its tool-tip frame is the dVRK ``measured_cp`` frame).
        q: (N, n) joint values in model order.
        T_meas: (N, 4, 4) the console's poses of the same readings.
        model: label of the model.

    Raises:
        InputError: shapes, or points that do not define a rotation.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != kin.n or len(q) != len(T_meas):
        raise InputError(
            f"{model}: q {q.shape} and poses {np.shape(T_meas)} do not match n={kin.n}"
        )
    T_fk = np.stack([kin.tip_pose(qi) for qi in q])
    T = fit_rigid(T_fk[:, :3, 3], T_meas[:, :3, 3])
    return PoseFit(model or kin.name, T, residuals(T, T_fk, T_meas))


def _shipped(kind: str) -> list[str]:
    return sorted(p.stem for p in (config_dir() / kind).glob("*.yaml"))


def best_models(
    q: FloatArray,
    T_meas: FloatArray,
    arms: Sequence[str] = (),
    tools: Sequence[str] = (),
) -> list[PoseFit]:
    """Fit every candidate arm x tool (default: the shipped files), best median position first.

    Candidates whose joint count differs from the data's are left out.
    """
    fits = []
    for arm in arms or _shipped("arm"):
        for tool in tools or _shipped("tool"):
            try:
                kin = PsmKinematics.from_config(arm, tool)
                if kin.n != q.shape[1]:
                    continue
                fits.append(check_poses(kin, q, T_meas, f"{arm} + {tool}"))
            except RcmError:
                continue
    return sorted(fits, key=lambda f: f.residuals.position_median_m)


@dataclass
class PoseSamples:
    """Matched joint readings and poses of one recording.

    Attributes:
        q: (N, n) joints, model order; T: (N, 4, 4) poses; frame_id: the poses' frame.
        unmatched: joint readings with no pose within the slop; dropped: undecodable readings.
    """

    q: FloatArray
    T: FloatArray
    frame_id: str
    unmatched: int = 0
    dropped: int = 0


def match_stamps(
    js: list[tuple[int, FloatArray]], cp: list[tuple[int, FloatArray]], slop_ns: int
) -> tuple[list[int], list[int]]:
    """Indices ``(i_js, i_cp)`` of each joint reading and the pose nearest in stamp (within slop)."""
    if not js or not cp:
        return [], []
    t_cp = np.array([t for t, _ in cp], dtype=np.int64)
    order = np.argsort(t_cp, kind="stable")
    t_sorted = t_cp[order]
    ii, jj = [], []
    for i, (t, _) in enumerate(js):
        k = int(np.searchsorted(t_sorted, t))
        cands = [c for c in (k - 1, k) if 0 <= c < t_sorted.size]
        c = min(cands, key=lambda c: abs(int(t_sorted[c]) - t))
        if abs(int(t_sorted[c]) - t) <= slop_ns:
            ii.append(i)
            jj.append(int(order[c]))
    return ii, jj


def bag_samples(
    reader: BagReader,
    kin: PsmKinematics,
    js_topic: str,
    cp_topic: str,
    slop_s: float,
) -> PoseSamples:
    """Matched (``js_topic``, ``cp_topic``) pairs of an open reader, by header stamp."""
    js: list[tuple[int, FloatArray]] = []
    cp: list[tuple[int, FloatArray]] = []
    frame, dropped = "", 0
    for m in reader.messages([js_topic, cp_topic]):
        try:
            if m.topic == js_topic:
                js.append((stamp_ns(m.msg.header), joint_positions(m.msg, kin, js_topic)))
            else:
                cp.append((stamp_ns(m.msg.header), pose_matrix(m.msg, cp_topic)))
                frame = frame or str(m.msg.header.frame_id)
        except InputError:
            dropped += 1
    ii, jj = match_stamps(js, cp, round(slop_s * 1e9))
    q = np.array([js[i][1] for i in ii]).reshape(-1, kin.n)
    T = np.array([cp[j][1] for j in jj]).reshape(-1, 4, 4)
    return PoseSamples(q, T, frame, len(js) - len(ii), dropped)


def csv_samples(path: str | os.PathLike[str], n: int) -> PoseSamples:
    """Joint readings and poses of a CSV log (see the module docstring).

    Raises:
        InputError: unreadable file, missing columns, or non-finite values.
    """
    p = Path(path)
    try:
        with p.open() as f:
            header = f.readline().strip().split(",")
        data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as err:
        raise InputError(f"{p}: not a readable CSV ({err})") from err
    cols = {name: i for i, name in enumerate(header)}
    want = [f"{CSV_PREFIX}q{i + 1}" for i in range(n)]
    want += [CSV_PREFIX + c for c in CSV_POSITION + CSV_ROTATION]
    missing = [c for c in want if c not in cols]
    if missing:
        raise InputError(f"{p}: missing columns {missing} (has {header})")
    block = data[:, [cols[c] for c in want]]
    if not np.isfinite(block).all():
        raise InputError(f"{p}: non-finite values in columns {want}")
    T = np.tile(np.eye(4), (len(block), 1, 1))
    T[:, :3, :3] = exp3_batch(block[:, n + 3 :])
    T[:, :3, 3] = block[:, n : n + 3]
    return PoseSamples(block[:, :n], T, "base")


@dataclass(frozen=True)
class TrackingQuality:
    """How ``measured_js`` follows ``setpoint_js``.

    Attributes:
        joints: joint names (model order); prismatic: which are prismatic [m] (else [rad]).
        lag_s: the delay ``L`` minimising the deviation of ``measured(t)`` from
            ``setpoint(t - L)`` (each joint scaled by its range), searched on a grid [s].
        deviation_median, deviation_max: ``|measured(t) - setpoint(t)|`` per joint, at zero lag
            [rad or m].
        deviation_max_lagged: the same maxima with the setpoint delayed by ``lag_s``.
    """

    joints: tuple[str, ...]
    prismatic: tuple[bool, ...]
    lag_s: float
    deviation_median: tuple[float, ...]
    deviation_max: tuple[float, ...]
    deviation_max_lagged: tuple[float, ...]


def tracking_quality(
    kin: PsmKinematics,
    measured: list[tuple[int, FloatArray]],
    setpoint: list[tuple[int, FloatArray]],
    max_lag_s: float,
    lag_step_s: float,
) -> TrackingQuality | None:
    """Lag and deviation of the readings behind the setpoints (setpoints interpolated in time).

    Returns None with fewer than 2 messages in either stream.
    """
    if len(measured) < 2 or len(setpoint) < 2:
        return None
    tm = np.array([t for t, _ in measured], dtype=np.int64)
    qm = np.array([q for _, q in measured])
    order = np.argsort([t for t, _ in setpoint], kind="stable")
    ts = np.array([setpoint[i][0] for i in order], dtype=np.int64)
    qs = np.array([setpoint[i][1] for i in order])
    scale = kin.upper - kin.lower

    def deviation(lag_ns: int) -> FloatArray:
        t = tm - lag_ns
        inside = (t >= ts[0]) & (t <= ts[-1])
        d = [qm[inside, j] - np.interp(t[inside], ts, qs[:, j]) for j in range(kin.n)]
        return np.abs(np.array(d).T)

    lags = np.arange(0.0, max_lag_s + 0.5 * lag_step_s, lag_step_s)
    costs = [float(np.mean((deviation(round(L * 1e9)) / scale) ** 2)) for L in lags]
    best = float(lags[int(np.argmin(costs))])
    d0, dl = deviation(0), deviation(round(best * 1e9))
    return TrackingQuality(
        tuple(kin.joint_names),
        tuple(bool(b) for b in kin.is_prismatic),
        best,
        tuple(float(x) for x in np.median(d0, axis=0)),
        tuple(float(x) for x in d0.max(axis=0)),
        tuple(float(x) for x in dl.max(axis=0)),
    )


def joint_stream(
    reader: BagReader, kin: PsmKinematics, topic: str
) -> list[tuple[int, FloatArray]]:
    """``(header stamp [ns], q)`` of every decodable message of a JointState topic."""
    out = []
    for m in reader.messages([topic]):
        try:
            out.append((stamp_ns(m.msg.header), joint_positions(m.msg, kin, topic)))
        except InputError:
            continue
    return out


@dataclass
class KinematicsReport:
    """What ``rcm-bag kinematics`` found.

    Attributes:
        source: bag or CSV; arm: PSM namespace (bags); frame_id: frame of the poses.
        model: the model checked; measured: its fit on measured_js / measured_cp;
        setpoint: the same on setpoint_js / setpoint_cp (bags with both); wrong_model: the
        medians exceed the thresholds; candidates: the shipped models, best first (only when
        wrong); unmatched, dropped: see :class:`PoseSamples`; tracking: lag and deviation of
        measured_js behind setpoint_js (bags with both).
    """

    source: str
    arm: str
    frame_id: str
    model: str
    measured: PoseFit
    setpoint: PoseFit | None
    wrong_model: bool
    candidates: list[PoseFit]
    unmatched: int
    dropped: int
    tracking: TrackingQuality | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "tracking": dataclasses.asdict(self.tracking) if self.tracking else None,
            "source": self.source,
            "arm": self.arm,
            "frame_id": self.frame_id,
            "model": self.model,
            "measured": self.measured.as_dict(),
            "setpoint": self.setpoint.as_dict() if self.setpoint else None,
            "wrong_model": self.wrong_model,
            "candidates": [c.as_dict() for c in self.candidates],
            "unmatched": self.unmatched,
            "dropped": self.dropped,
        }


def run_check(
    source: str | os.PathLike[str],
    *,
    arm: str | None = None,
    arm_file: str | None = None,
    tool: str | None = None,
    cfg: KinematicsCheckConfig | None = None,
    strict: bool = True,
) -> KinematicsReport:
    """``rcm-bag kinematics``: check a bag (or a ``.csv``) against the model ``arm_file + tool``.

    Args:
        source: bag (directory, ``.mcap``, ``.db3``, ``.bag``) or ``.csv`` file.
        arm: PSM namespace (default: the only one in the bag).
        arm_file: ``config/arm`` name (default: ``config/kinematics.yaml``).
        tool: ``config/tool`` name (default: ``config/kinematics.yaml``).
        cfg: thresholds (default ``config/bag_tools.yaml``).
        strict: see :class:`BagReader`.

    Raises:
        BagError: unreadable bag, no or ambiguous arm, missing topics.
        InputError: too few matched pairs, bad CSV.
        ConfigError: unknown arm or tool file.
    """
    cfg = cfg or KinematicsCheckConfig.from_yaml()
    kin = PsmKinematics.from_config(arm_file, tool)
    defaults = load_yaml("kinematics")
    model = f"{arm_file or defaults['arm']} + {tool or defaults['tool']}"
    src = Path(source)
    setpoint: PoseFit | None = None
    tracking: TrackingQuality | None = None
    if src.suffix == ".csv":
        name = "csv"
        samples = csv_samples(src, kin.n)
    else:
        with BagReader(src, strict=strict) as reader:
            name = find_arm(reader.topics, arm, str(src))
            topics = reader.topics
            js, cp = f"/{name}/{cfg.measured_js}", f"/{name}/{cfg.measured_cp}"
            samples = bag_samples(reader, kin, js, cp, cfg.match_slop_s)
            sjs, scp = f"/{name}/{cfg.setpoint_js}", f"/{name}/{cfg.setpoint_cp}"
            if sjs in topics and scp in topics:
                sp = bag_samples(reader, kin, sjs, scp, cfg.match_slop_s)
                if len(sp.q) >= cfg.min_pairs:
                    setpoint = check_poses(kin, sp.q, sp.T, model)
            if sjs in topics:
                tracking = tracking_quality(
                    kin,
                    joint_stream(reader, kin, js),
                    joint_stream(reader, kin, sjs),
                    cfg.max_lag_s,
                    cfg.lag_step_s,
                )
    if len(samples.q) < cfg.min_pairs:
        raise InputError(
            f"{src}: {len(samples.q)} matched joint/pose pairs, fewer than min_pairs "
            f"{cfg.min_pairs} (slop {cfg.match_slop_s} s)"
        )
    fit = check_poses(kin, samples.q, samples.T, model)
    wrong = fit.residuals.large(cfg)
    candidates = best_models(samples.q, samples.T, cfg.arms, cfg.tools) if wrong else []
    return KinematicsReport(
        str(src),
        name,
        samples.frame_id,
        model,
        fit,
        setpoint,
        wrong,
        candidates,
        samples.unmatched,
        samples.dropped,
        tracking,
    )


def _fmt_residuals(r: Residuals) -> str:
    return (
        f"position median {r.position_median_m * 1e3:.4f} mm, p95 {r.position_p95_m * 1e3:.4f} mm, "
        f"max {r.position_max_m * 1e3:.4f} mm; rotation median "
        f"{np.degrees(r.rotation_median_rad):.4f} deg, p95 {np.degrees(r.rotation_p95_rad):.4f} "
        f"deg, max {np.degrees(r.rotation_max_rad):.4f} deg"
    )


def format_report(rep: KinematicsReport) -> list[str]:
    """The lines ``rcm-bag kinematics`` prints."""
    f = rep.measured
    T = f.T_frame_base
    rv = np.degrees(np.linalg.norm(log3_batch(T[None, :3, :3])[0]))
    lines = [
        f"source:   {rep.source}" + (f"   arm: {rep.arm}" if rep.arm != "csv" else ""),
        f"model:    {rep.model}",
        f"pairs:    {f.residuals.n} matched (unmatched {rep.unmatched}, dropped {rep.dropped})",
        f"base transform T_{rep.frame_id or 'frame'}_rcm (least squares over all pairs; "
        f"rotation {rv:.3f} deg, translation [m]):",
        *(f"  [{' '.join(f'{v:+.6f}' for v in row)}]" for row in T),
        f"measured: {_fmt_residuals(f.residuals)}",
    ]
    if rep.setpoint is not None:
        lines.append(f"setpoint: {_fmt_residuals(rep.setpoint.residuals)}")
    tq = rep.tracking
    if tq is not None:
        units = ["mm" if p else "deg" for p in tq.prismatic]

        def fmt(values: tuple[float, ...]) -> str:
            conv = [
                v * 1e3 if u == "mm" else float(np.degrees(v))
                for v, u in zip(values, units, strict=True)
            ]
            return " ".join(f"{v:.3f} {u}" for v, u in zip(conv, units, strict=True))

        lines += [
            f"tracking: measured_js lags setpoint_js by {tq.lag_s * 1e3:.1f} ms (best fit); "
            f"|measured - setpoint| per joint ({', '.join(tq.joints)}):",
            f"  median  {fmt(tq.deviation_median)}",
            f"  max     {fmt(tq.deviation_max)}",
            f"  max with the setpoint delayed by the lag: {fmt(tq.deviation_max_lagged)}",
        ]
    if rep.wrong_model:
        lines.append(f"the residuals are large for {rep.model}; shipped models, best first:")
        for c in rep.candidates:
            lines.append(
                f"  {c.model:32s} median {c.residuals.position_median_m * 1e3:8.4f} mm, "
                f"max {c.residuals.position_max_m * 1e3:8.3f} mm, rotation median "
                f"{np.degrees(c.residuals.rotation_median_rad):.4f} deg"
            )
        if rep.candidates:
            r = rep.candidates[0].residuals
            lines.append(
                f"best fit: {rep.candidates[0].model} (median {r.position_median_m * 1e3:.4f} mm, "
                f"max {r.position_max_m * 1e3:.3f} mm)"
            )
    else:
        lines.append(f"consistent: {rep.model} reproduces the console's poses")
    return lines
