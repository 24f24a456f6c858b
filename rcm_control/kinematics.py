r"""dVRK PSM kinematics on Pinocchio, built from the arm and tool YAML files in ``config/``.

Frames: ``link0`` is the RCM (the dVRK "local" frame, the paper's base b); ``link<i>`` is attached
after joint i (modified DH, cisst convention); ``tool_tip`` is the dVRK ``measured_cp`` frame
(after the tool's ``tooltip_offset``); ``jaw_tip`` lies ``jaw.length`` further along its z axis.
``T_a_b`` is the pose of frame b in frame a. Jacobians map joint velocities to twists
``[v; w]``; *body* Jacobians are expressed in the moving frame (``pin.LOCAL``, v = velocity of the
frame origin), *spatial* ones are Pinocchio's ``WORLD`` Jacobians in ``link0``.

The chain is split at ``n_out_of_view`` (the paper's n_b = 4): joints 1..n_b (yaw, pitch,
insertion, roll) are out of the camera view and stay wrong; joints n_b+1..n are in view.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from rcm_control.config import load_yaml, require
from rcm_control.exceptions import ConfigError, FrameError, JointLimitError, JointNameError
from rcm_control.validation import as_array, as_vector, require_range

FloatArray = npt.NDArray[np.float64]

#: Values this close to pi/2 multiples are snapped to them, as cisst does for "1.5708".
_SNAP_TOL = 1e-4


def _snap(x: float) -> float:
    k = round(x / (math.pi / 2))
    return k * math.pi / 2 if k != 0 and abs(x - k * math.pi / 2) < _SNAP_TOL else x


@dataclass(frozen=True)
class JointSpec:
    """One modified-DH row with its limits. Angles [rad], lengths [m]."""

    name: str
    type: str  # "revolute" | "prismatic"
    alpha: float
    a: float
    theta: float
    d: float
    offset: float
    lower: float
    upper: float
    max_velocity: float  # [rad/s] or [m/s]
    legacy_names: tuple[str, ...] = ()

    @staticmethod
    def from_dict(data: dict[str, Any], where: str) -> JointSpec:
        """Build and validate a row from its YAML mapping.

        Raises:
            ConfigError: a field is missing or out of range.
        """
        name = str(require(data, "name", where))
        where = f"{where}[{name}]"
        jtype = require(data, "type", where)
        if jtype not in ("revolute", "prismatic"):
            raise ConfigError(f"{where}.type", jtype, "must be 'revolute' or 'prismatic'")
        num = {
            k: require_range(f"{where}.{k}", require(data, k, where))
            for k in ("alpha", "a", "theta", "d", "offset", "lower", "upper")
        }
        if num["lower"] >= num["upper"]:
            raise ConfigError(f"{where}.lower", num["lower"], f"must be < upper={num['upper']}")
        vmax = require_range(
            f"{where}.max_velocity", require(data, "max_velocity", where), 0.0, lo_open=True
        )
        return JointSpec(
            name=name,
            type=jtype,
            alpha=_snap(num["alpha"]),
            a=num["a"],
            theta=_snap(num["theta"]),
            d=num["d"],
            offset=_snap(num["offset"]) if jtype == "revolute" else num["offset"],
            lower=num["lower"],
            upper=num["upper"],
            max_velocity=vmax,
            legacy_names=tuple(data.get("legacy_names") or ()),
        )

    def placement(self) -> FloatArray:
        """Constant part RotX(alpha) TransX(a) RotZ(theta0) TransZ(d0) of the row (joint value 0)."""
        theta = self.theta + (self.offset if self.type == "revolute" else 0.0)
        d = self.d + (self.offset if self.type == "prismatic" else 0.0)
        return mdh_transform(self.alpha, self.a, theta, d)


def mdh_transform(alpha: float, a: float, theta: float, d: float) -> FloatArray:
    """Cisst ``robModifiedDH`` link transform RotX(alpha) TransX(a) RotZ(theta) TransZ(d)."""
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


@dataclass(frozen=True)
class JawSpec:
    """The jaw, a separate 1-DoF JointState on the dVRK."""

    name: str
    lower: float  # [rad]
    upper: float  # [rad]
    max_velocity: float  # [rad/s]
    length: float  # [m] wrist-yaw axis to jaw tip


@dataclass(frozen=True)
class MarkerSpec:
    """A painted marker: 1-based link index (n+1, n+2 are the two jaws) and position [m]."""

    name: str
    link: int
    position: tuple[float, float, float]


@dataclass(frozen=True)
class ShaftSpec:
    """The instrument shaft: a cylinder of ``radius`` [m] along z of ``link``, from start to stop [m]."""

    link: int
    radius: float
    start: float
    stop: float


@dataclass(frozen=True)
class KinematicState:
    """Everything a controller needs at one joint configuration (all frames in ``link0``).

    Attributes:
        q: (n,) joint values.
        T_base_nb: (4, 4) pose of link n_b.
        T_base_tip: (4, 4) pose of the tool tip.
        J_nb: (6, n_b) body Jacobian of link n_b w.r.t. joints 1..n_b.
        J_tip: (6, n) body Jacobian of the tool tip w.r.t. all joints.
        J_in_view: (6, n - n_b) body Jacobian of the tool tip w.r.t. joints n_b+1..n.
    """

    q: FloatArray
    T_base_nb: FloatArray
    T_base_tip: FloatArray
    J_nb: FloatArray
    J_tip: FloatArray
    J_in_view: FloatArray = field(repr=False)


class PsmKinematics:
    """A PSM arm plus tool as a Pinocchio model.

    Build with :meth:`from_config`. All methods validate their inputs and raise typed errors.
    """

    def __init__(
        self,
        arm: list[JointSpec],
        tool: list[JointSpec],
        tooltip_offset: FloatArray,
        *,
        n_out_of_view: int = 4,
        jaw: JawSpec | None = None,
        markers: tuple[MarkerSpec, ...] = (),
        shaft: ShaftSpec | None = None,
        name: str = "psm",
    ) -> None:
        self.joints: tuple[JointSpec, ...] = tuple(arm) + tuple(tool)
        self.n = len(self.joints)
        if not 1 <= n_out_of_view <= self.n:
            raise ConfigError("n_out_of_view", n_out_of_view, f"must be in [1, {self.n}]")
        self.n_out = n_out_of_view
        self.n_in = self.n - n_out_of_view
        self.name = name
        self.jaw, self.markers, self.shaft = jaw, tuple(markers), shaft
        self.tooltip_offset = as_array(tooltip_offset, (4, 4), "tooltip_offset")
        self.joint_names: tuple[str, ...] = tuple(j.name for j in self.joints)
        self.lower = np.array([j.lower for j in self.joints])
        self.upper = np.array([j.upper for j in self.joints])
        self.max_velocity = np.array([j.max_velocity for j in self.joints])
        self.is_prismatic = np.array([j.type == "prismatic" for j in self.joints])
        self._name_index: dict[str, int] = {}
        for i, j in enumerate(self.joints):
            for nm in (j.name, *j.legacy_names):
                self._name_index[nm] = i
        self.model = self._build_model()
        self.data = self.model.createData()
        self.frame_ids = {f.name: i for i, f in enumerate(self.model.frames)}
        self._fid_nb = self.frame_ids[f"link{self.n_out}"]
        self._fid_tip = self.frame_ids["tool_tip"]
        self.shaft_offset = self._compute_shaft_offset()
        for arr in (self.lower, self.upper, self.max_velocity, self.is_prismatic):
            arr.setflags(write=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(
        cls,
        arm: str | os.PathLike[str] | None = None,
        tool: str | os.PathLike[str] | None = None,
        n_out_of_view: int | None = None,
    ) -> PsmKinematics:
        """Load ``config/arm/<arm>.yaml`` and ``config/tool/<tool>.yaml``.

        Missing arguments come from ``config/kinematics.yaml``. Paths to YAML files work too.

        Raises:
            ConfigError: a file is missing or a value is invalid.
        """
        defaults = load_yaml("kinematics")
        arm = arm if arm is not None else require(defaults, "arm", "kinematics")
        tool = tool if tool is not None else require(defaults, "tool", "kinematics")
        nb = (
            n_out_of_view
            if n_out_of_view is not None
            else require(defaults, "n_out_of_view", "kinematics")
        )
        if isinstance(nb, bool) or not isinstance(nb, int):
            raise ConfigError("kinematics.n_out_of_view", nb, "must be an integer")
        arm_d = load_yaml(arm, "arm")
        tool_d = load_yaml(tool, "tool")
        arm_name, tool_name = str(arm_d.get("name", arm)), str(tool_d.get("name", tool))
        arm_j = [
            JointSpec.from_dict(j, f"arm/{arm_name}.joints")
            for j in _as_list(require(arm_d, "joints", arm_name), arm_name)
        ]
        tool_j = [
            JointSpec.from_dict(j, f"tool/{tool_name}.joints")
            for j in _as_list(require(tool_d, "joints", tool_name), tool_name)
        ]
        jaw = None
        if tool_d.get("jaw") is not None:
            jd, w = tool_d["jaw"], f"tool/{tool_name}.jaw"
            jaw = JawSpec(
                name=str(jd.get("name", "jaw")),
                lower=require_range(f"{w}.lower", jd.get("lower")),
                upper=require_range(f"{w}.upper", jd.get("upper")),
                max_velocity=require_range(
                    f"{w}.max_velocity", jd.get("max_velocity"), 0.0, lo_open=True
                ),
                length=require_range(f"{w}.length", jd.get("length"), 0.0),
            )
        n = len(arm_j) + len(tool_j)
        markers = []
        for i, m in enumerate(tool_d.get("markers") or []):
            w = f"tool/{tool_name}.markers[{i}]"
            link = require(m, "link", w)
            if isinstance(link, bool) or not isinstance(link, int) or not 1 <= link <= n + 2:
                raise ConfigError(f"{w}.link", link, f"must be an integer in [1, {n + 2}]")
            pos = as_vector(require(m, "position", w), 3, f"{w}.position")
            markers.append(MarkerSpec(str(m.get("name", i)), link, tuple(float(x) for x in pos)))
        shaft = None
        if tool_d.get("shaft") is not None:
            s, w = tool_d["shaft"], f"tool/{tool_name}.shaft"
            shaft = ShaftSpec(
                link=int(require(s, "link", w)),
                radius=require_range(f"{w}.radius", s.get("radius"), 0.0, lo_open=True),
                start=require_range(f"{w}.start", s.get("start")),
                stop=require_range(f"{w}.stop", s.get("stop")),
            )
        return cls(
            arm_j,
            tool_j,
            np.array(require(tool_d, "tooltip_offset", tool_name), float),
            n_out_of_view=nb,
            jaw=jaw,
            markers=tuple(markers),
            shaft=shaft,
            name=f"{arm_name}+{tool_name}",
        )

    def with_tool(
        self, positions: Any, shaft_radius: float | None = None, name: str | None = None
    ) -> PsmKinematics:
        """A copy with the markers at ``positions`` (M, 3) [m] and the shaft ``shaft_radius`` [m].

        Joints, jaw and tool tip are this one's; ``None`` keeps the shaft radius and the name.
        Used by the mismatch renderer and the tool calibration (built once, never per frame).
        """
        p = as_array(positions, (len(self.markers), 3), "positions")
        markers = tuple(
            MarkerSpec(m.name, m.link, (float(x), float(y), float(z)))
            for m, (x, y, z) in zip(self.markers, p, strict=True)
        )
        shaft = self.shaft
        if shaft is not None and shaft_radius is not None:
            radius = require_range("shaft_radius", shaft_radius, 0.0, lo_open=True)
            shaft = ShaftSpec(shaft.link, radius, shaft.start, shaft.stop)
        return PsmKinematics(
            list(self.joints[: self.n_out]),
            list(self.joints[self.n_out :]),
            self.tooltip_offset,
            n_out_of_view=self.n_out,
            jaw=self.jaw,
            markers=markers,
            shaft=shaft,
            name=self.name if name is None else name,
        )

    def _build_model(self) -> pin.Model:
        model = pin.Model()
        model.name = self.name
        parent = 0
        prev_frame = model.addFrame(
            pin.Frame("link0", 0, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME)
        )
        for i, j in enumerate(self.joints, start=1):
            jm = pin.JointModelRZ() if j.type == "revolute" else pin.JointModelPZ()
            # RotZ(q)/TransZ(q) commute with RotZ(theta0) TransZ(d0): the whole constant row
            # is the joint placement.
            parent = model.addJoint(
                parent,
                jm,
                pin.SE3(j.placement()),
                j.name,
                np.array([1e3]),
                np.array([1e3]),
                np.array([j.lower]),
                np.array([j.upper]),
            )
            model.appendBodyToJoint(parent, pin.Inertia.Zero(), pin.SE3.Identity())
            jf = model.addJointFrame(parent, prev_frame)
            prev_frame = model.addBodyFrame(f"link{i}", parent, pin.SE3.Identity(), jf)
        tip = pin.SE3(self.tooltip_offset)
        model.addFrame(pin.Frame("tool_tip", parent, prev_frame, tip, pin.FrameType.OP_FRAME))
        if self.jaw is not None:
            jaw_tip = tip * pin.SE3(np.eye(3), np.array([0.0, 0.0, self.jaw.length]))
            model.addFrame(
                pin.Frame("jaw_tip", parent, prev_frame, jaw_tip, pin.FrameType.OP_FRAME)
            )
        return model

    def _compute_shaft_offset(self) -> float:
        """Signed RCM-to-link-n_b distance at zero insertion [m] (dvrk.md 2: delta = -0.0156)."""
        T = self.frame_pose(np.zeros(self.n), f"link{self.n_out}")
        return float(T[:3, 3] @ T[:3, 2])

    # ------------------------------------------------------------------ joint vectors
    @property
    def insertion_index(self) -> int:
        """Index of the (first) prismatic joint."""
        idx = np.flatnonzero(self.is_prismatic)
        if idx.size == 0:
            raise ConfigError(f"{self.name}.joints", list(self.joint_names), "no prismatic joint")
        return int(idx[0])

    def check_q(
        self, q: Any, name: str = "q", *, check_limits: bool = False, tol: float = 1e-9
    ) -> FloatArray:
        """Validate a joint vector (shape (n,), finite, optionally inside the limits).

        Raises:
            ShapeError, NonFiniteError, JointLimitError.
        """
        arr = as_vector(q, self.n, name)
        if check_limits:
            bad = np.flatnonzero((arr < self.lower - tol) | (arr > self.upper + tol))
            if bad.size:
                i = int(bad[0])
                raise JointLimitError(
                    self.joint_names[i], float(arr[i]), float(self.lower[i]), float(self.upper[i])
                )
        return arr

    def order_from_names(self, names: list[str] | tuple[str, ...]) -> npt.NDArray[np.intp]:
        """Indices ``idx`` so that ``values[idx]`` is in model order, for a message's joint names.

        Accepts the dVRK >= 2.3 names and the <= 2.2 ``outer_`` names.

        Raises:
            JointNameError: unknown, duplicate or missing names.
        """
        names = list(names)
        if len(names) != self.n:
            raise JointNameError(names, list(self.joint_names), f"expected {self.n} names")
        try:
            model_idx = [self._name_index[nm] for nm in names]
        except KeyError as err:
            raise JointNameError(
                names, list(self.joint_names), f"unknown name {err.args[0]!r}"
            ) from err
        if sorted(model_idx) != list(range(self.n)):
            raise JointNameError(names, list(self.joint_names), "duplicate names")
        return np.argsort(np.array(model_idx))

    def clip(self, q: FloatArray) -> FloatArray:
        """Joint vector clipped into the limits."""
        return np.clip(q, self.lower, self.upper)

    # ------------------------------------------------------------------ kinematics
    def _fk(self, q: FloatArray) -> None:
        pin.framesForwardKinematics(self.model, self.data, q)

    def frame_pose(self, q: Any, frame: str, *, check_limits: bool = False) -> FloatArray:
        """Pose ``T_base_frame`` (4, 4) of a named frame.

        Raises:
            FrameError: unknown frame name. Input errors as :meth:`check_q`.
        """
        fid = self._frame_id(frame)
        self._fk(self.check_q(q, check_limits=check_limits))
        return self.data.oMf[fid].homogeneous.copy()

    def link_poses(self, q: Any) -> FloatArray:
        """Poses of link0..link n (n+1, 4, 4) in the base frame (one FK pass)."""
        self._fk(self.check_q(q))
        return np.array(
            [self.data.oMf[self.frame_ids[f"link{i}"]].homogeneous for i in range(self.n + 1)]
        )

    def tip_pose(self, q: Any) -> FloatArray:
        """Tool-tip pose ``T_base_tip`` (4, 4): the dVRK ``local/measured_cp``."""
        return self.frame_pose(q, "tool_tip")

    def nb_pose(self, q: Any) -> FloatArray:
        """Pose ``T_base_nb`` (4, 4) of link n_b, the end of the out-of-view chain."""
        return self.frame_pose(q, f"link{self.n_out}")

    def body_jacobian(self, q: Any, frame: str) -> FloatArray:
        """Body Jacobian (6, n) of ``frame``: twist ``[v; w]`` expressed in ``frame``."""
        return self._jacobian(q, frame, pin.ReferenceFrame.LOCAL)

    def spatial_jacobian(self, q: Any, frame: str) -> FloatArray:
        """Spatial Jacobian (6, n) of ``frame`` in ``link0`` (Pinocchio ``WORLD``)."""
        return self._jacobian(q, frame, pin.ReferenceFrame.WORLD)

    def _jacobian(self, q: Any, frame: str, ref: pin.ReferenceFrame) -> FloatArray:
        fid = self._frame_id(frame)
        qv = self.check_q(q)
        pin.computeJointJacobians(self.model, self.data, qv)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, fid, ref).copy()

    def evaluate(self, q: Any) -> KinematicState:
        """One pass: poses of link n_b and the tool tip and their body Jacobians."""
        qv = self.check_q(q)
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, qv)
        pin.updateFramePlacements(model, data)
        # getFrameJacobian and .homogeneous return fresh arrays: no copies needed
        J_tip = pin.getFrameJacobian(model, data, self._fid_tip, pin.ReferenceFrame.LOCAL)
        J_nb = pin.getFrameJacobian(model, data, self._fid_nb, pin.ReferenceFrame.LOCAL)
        return KinematicState(
            qv,
            data.oMf[self._fid_nb].homogeneous,
            data.oMf[self._fid_tip].homogeneous,
            J_nb[:, : self.n_out],
            J_tip,
            J_tip[:, self.n_out :],
        )

    # ------------------------------------------------------------------ chain split
    def out_of_view_pose(self, q: Any) -> FloatArray:
        """``T_base_nb``: the out-of-view chain (joints 1..n_b) ends at link n_b."""
        return self.nb_pose(q)

    def out_of_view_jacobian(self, q: Any) -> FloatArray:
        """Body Jacobian (6, n_b) of link n_b w.r.t. joints 1..n_b (the paper's J_nb, eq. 4)."""
        return self.body_jacobian(q, f"link{self.n_out}")[:, : self.n_out]

    def in_view_pose(self, q: Any) -> FloatArray:
        """``T_nb_tip``: the in-view chain from link n_b to the tool tip."""
        self._fk(self.check_q(q))
        return (self.data.oMf[self._fid_nb].inverse() * self.data.oMf[self._fid_tip]).homogeneous

    def in_view_jacobian(self, q: Any) -> FloatArray:
        """Body Jacobian (6, n - n_b) of the tool tip w.r.t. joints n_b+1..n (the paper's J_n^{n_b})."""
        return self.body_jacobian(q, "tool_tip")[:, self.n_out :]

    def jaw_poses(self, q: Any, jaw: float) -> tuple[FloatArray, FloatArray]:
        """Poses of the two jaw frames (links n+1 and n+2): link n rotated by +-jaw/2 about z."""
        T_n = self.frame_pose(q, f"link{self.n}")
        half = 0.5 * float(jaw)
        return (
            T_n @ mdh_transform(0.0, 0.0, half, 0.0),
            T_n @ mdh_transform(0.0, 0.0, -half, 0.0),
        )

    def paper_coordinates(self, q: Any) -> FloatArray:
        """The paper's out-of-view joint vector (n_b,): insertion replaced by RCM-to-link-n_b distance."""
        qv = np.array(as_vector(q, self.n, "q")[: self.n_out])
        ins = self.insertion_index
        if ins < self.n_out:
            qv[ins] += self.shaft_offset
        return qv

    def _frame_id(self, frame: str) -> int:
        fid = self.frame_ids.get(frame)
        if fid is None:
            raise FrameError(frame, sorted(self.frame_ids))
        return fid


def _as_list(value: Any, where: str) -> list[dict[str, Any]]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ConfigError(f"{where}.joints", value, "must be a list of mappings")
    return value
