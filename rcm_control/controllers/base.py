"""Controller protocol, configuration and outputs shared by every controller of paper Section IV.

Every controller is written for a batch of B independent episodes (the simulator steps thousands
at once); the single-robot API (:meth:`Controller.reset`, :meth:`Controller.step`) validates its
inputs and runs the batch code with B = 1. Gain convention: ``qdot = -(alpha / dt) (...)``, so one
step of length ``dt`` moves the fraction ``alpha`` of the estimated error (the paper's
"alpha = 1/6 per iteration").
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from rcm_control.config import load_yaml, require
from rcm_control.controllers.chain import BatchChain, ChainFrames
from rcm_control.exceptions import ConfigError, FrameError, InputError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.validation import as_transform, require_range

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

CHAINS = ("full", "out_of_view")
IK_FAILURE_POLICIES = ("best_fit", "hold")


@dataclass(frozen=True)
class IkConfig:
    """Levenberg-Marquardt settings of the IK controller (see ``config/controllers.yaml``)."""

    max_iterations: int
    position_tolerance_m: float
    rotation_tolerance_rad: float
    rotation_weight_m_per_rad: float
    damping_initial: float
    damping_min: float
    damping_max: float
    damping_factor: float
    step_tolerance: float
    stationarity_tolerance: float
    on_failure: str
    warm_start: bool

    def __post_init__(self) -> None:
        it = self.max_iterations
        if isinstance(it, bool) or not isinstance(it, int) or it < 1:
            raise ConfigError("ik.max_iterations", it, "must be an integer >= 1")
        for key in (
            "position_tolerance_m",
            "rotation_tolerance_rad",
            "rotation_weight_m_per_rad",
            "damping_initial",
            "damping_min",
            "damping_max",
            "step_tolerance",
            "stationarity_tolerance",
        ):
            require_range(f"ik.{key}", getattr(self, key), 0.0, lo_open=True)
        require_range("ik.damping_factor", self.damping_factor, 1.0, lo_open=True)
        if not self.damping_min <= self.damping_initial <= self.damping_max:
            raise ConfigError(
                "ik.damping_initial",
                self.damping_initial,
                "must lie in [damping_min, damping_max]",
            )
        if self.on_failure not in IK_FAILURE_POLICIES:
            raise ConfigError(
                "ik.on_failure", self.on_failure, f"must be one of {IK_FAILURE_POLICIES}"
            )
        if not isinstance(self.warm_start, bool):
            raise ConfigError("ik.warm_start", self.warm_start, "must be true or false")


@dataclass(frozen=True)
class ControllerConfig:
    """Settings shared by all controllers (``config/controllers.yaml``, section ``controller``).

    Attributes:
        alpha: fraction of the error removed per step (0, 1].
        chain: ``"full"`` (tool tip, all joints) or ``"out_of_view"`` (link n_b, joints 1..n_b).
        min_lever_m: [m] W entries below this count as singular in ``W^+``.
        pinv_rcond: relative singular-value cut-off of the bilevel least squares.
        ik: the IK controller's solver settings.
    """

    alpha: float
    chain: str
    min_lever_m: float
    pinv_rcond: float
    ik: IkConfig

    def __post_init__(self) -> None:
        require_range("controller.alpha", self.alpha, 0.0, 1.0, lo_open=True)
        if self.chain not in CHAINS:
            raise ConfigError("controller.chain", self.chain, f"must be one of {CHAINS}")
        require_range("controller.min_lever_m", self.min_lever_m, 0.0, lo_open=True)
        require_range("controller.pinv_rcond", self.pinv_rcond, 0.0, 1.0, lo_open=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ControllerConfig:
        """Build from a mapping with ``controller`` and ``ik`` sections (unknown keys rejected).

        Raises:
            ConfigError: a key is missing, unknown or out of range.
        """
        ctrl = dict(require(dict(data), "controller", "controllers"))
        ik = dict(require(dict(data), "ik", "controllers"))
        _reject_unknown(ctrl, cls, "controller", skip=("ik",))
        _reject_unknown(ik, IkConfig, "ik")
        for key in ("alpha", "min_lever_m", "pinv_rcond"):
            if key in ctrl:
                ctrl[key] = require_range(f"controller.{key}", ctrl[key])
        return cls(**ctrl, ik=IkConfig(**ik))

    @classmethod
    def from_yaml(cls, name: str = "controllers") -> ControllerConfig:
        """Load ``config/<name>.yaml`` (default ``config/controllers.yaml``)."""
        return cls.from_dict(load_yaml(name))

    def with_chain(self, chain: str) -> ControllerConfig:
        """Copy with another controlled chain (``"full"`` or ``"out_of_view"``)."""
        return dataclasses.replace(self, chain=chain)


def _reject_unknown(
    data: dict[str, Any], cls: type, where: str, skip: tuple[str, ...] = ()
) -> None:
    known = {f.name for f in dataclasses.fields(cls)} - set(skip)
    for key in data:
        if key not in known:
            raise ConfigError(f"{where}.{key}", data[key], f"unknown key (known: {sorted(known)})")
    for key in sorted(known - set(data)):  # the YAML is the one home of every value
        raise ConfigError(f"{where}.{key}", None, "missing")


@dataclass(frozen=True)
class ControlOutput:
    """One command of one controller.

    Attributes:
        qdot: (n,) joint velocities [rad/s, m/s]; out-of-view-only laws leave in-view joints 0.
        error_pos_m: current estimated position error of the controlled frame [m].
        error_rot_rad: current estimated orientation error of the controlled frame [rad].
        ik_converged: whether the IK met its tolerance this step (None for non-IK controllers).
    """

    qdot: FloatArray
    error_pos_m: float
    error_rot_rad: float
    ik_converged: bool | None = None


@dataclass(frozen=True)
class BatchOutput:
    """:class:`ControlOutput` for a batch: qdot (B, n), errors (B,), ik_converged (B,) or None."""

    qdot: FloatArray
    error_pos_m: FloatArray
    error_rot_rad: FloatArray
    ik_converged: BoolArray | None = None


@dataclass(frozen=True)
class ImaginaryChain:
    """The imaginary chain of eq. 3 for a batch (readings, lumped transform, in-view corrections).

    Attributes:
        q: (B, n) readings with the in-view corrections applied.
        frames: FK of ``q`` in frame b+.
        T_c_bplus: (B, 4, 4) imaginary base in the camera frame.
    """

    q: FloatArray
    frames: ChainFrames
    T_c_bplus: FloatArray


class Controller(ABC):
    """Base of every controller: validation, the imaginary chain, the batch protocol.

    Args:
        kin: the kinematic model (read chain).
        config: shared settings (``chain`` selects the controlled frame).
        T_c_bminus: (4, 4) calibrated base-to-camera transform.
    """

    name: ClassVar[str] = "controller"

    def __init__(
        self, kin: PsmKinematics, config: ControllerConfig, T_c_bminus: FloatArray
    ) -> None:
        if not isinstance(config, ControllerConfig):
            raise ConfigError("controller", config, "must be a ControllerConfig")
        self.kin, self.config = kin, config
        self.chain = BatchChain(kin)
        self.T_c_bminus = as_transform(T_c_bminus, "T_c_bminus")
        self._batch: int | None = None

    @property
    def out_of_view(self) -> bool:
        """Whether the controlled frame is link n_b (joints 1..n_b only)."""
        return self.config.chain == "out_of_view"

    # ------------------------------------------------------------------ single robot
    def reset(self, q_read: Any, estimate: LumpedEstimate) -> None:
        """Start an episode or a new goal (the baseline freezes its calibration here).

        Raises:
            ShapeError, NonFiniteError, InputError: malformed readings or estimate.
        """
        q, est = self._check_state(q_read, estimate)
        self.reset_batch(q[None], est.T_bminus_bplus[None], est.in_view_correction[None])

    def step(
        self, q_read: Any, estimate: LumpedEstimate, T_c_goal: Any, dt: float
    ) -> ControlOutput:
        """One command for goal ``T_c_goal`` (4, 4) in the camera frame; ``dt`` [s] > 0.

        Calls :meth:`reset` first if the controller was never reset.

        Raises:
            ShapeError, NonFiniteError, InputError: malformed input.
        """
        q, est = self._check_state(q_read, estimate)
        goal = as_transform(T_c_goal, "T_c_goal")
        dt = check_dt(dt)
        if self._batch != 1:
            self.reset_batch(q[None], est.T_bminus_bplus[None], est.in_view_correction[None])
        out = self.step_batch(
            q[None], est.T_bminus_bplus[None], est.in_view_correction[None], goal[None], dt
        )
        conv = None if out.ik_converged is None else bool(out.ik_converged[0])
        return ControlOutput(
            out.qdot[0], float(out.error_pos_m[0]), float(out.error_rot_rad[0]), conv
        )

    def step_valid(
        self, q: FloatArray, estimate: LumpedEstimate, T_c_goal: FloatArray, dt: float
    ) -> ControlOutput:
        """:meth:`step` for inputs validated by the caller (the supervisor checks each once).

        Same arithmetic as :meth:`step` (bit-identical results), without re-validating ``q``
        (n,), ``estimate``, ``T_c_goal`` (4, 4) and ``dt`` > 0 on every tick.
        """
        if self._batch != 1:
            self.reset_batch(
                q[None], estimate.T_bminus_bplus[None], estimate.in_view_correction[None]
            )
        out = self.step_batch(
            q[None],
            estimate.T_bminus_bplus[None],
            estimate.in_view_correction[None],
            T_c_goal[None],
            dt,
        )
        conv = None if out.ik_converged is None else bool(out.ik_converged[0])
        return ControlOutput(
            out.qdot[0], float(out.error_pos_m[0]), float(out.error_rot_rad[0]), conv
        )

    def _check_state(
        self, q_read: Any, estimate: LumpedEstimate
    ) -> tuple[FloatArray, LumpedEstimate]:
        if not isinstance(estimate, LumpedEstimate):
            raise InputError(f"estimate must be a LumpedEstimate, got {type(estimate).__name__}")
        return self.kin.check_q(q_read, "q_read"), estimate.check(self.kin)

    # ------------------------------------------------------------------ batch
    def reset_batch(
        self, q_read: FloatArray, T_bminus_bplus: FloatArray, in_view_correction: FloatArray
    ) -> None:
        """Start B episodes: q_read (B, n), T_bminus_bplus (B, 4, 4), in_view_correction (B, n_in)."""
        self._batch = self._check_batch(q_read, T_bminus_bplus, in_view_correction)

    @abstractmethod
    def step_batch(
        self,
        q_read: FloatArray,
        T_bminus_bplus: FloatArray,
        in_view_correction: FloatArray,
        T_c_goal: FloatArray,
        dt: float,
    ) -> BatchOutput:
        """One command per episode; T_c_goal (B, 4, 4). Shapes as :meth:`reset_batch`."""

    def select(self, keep: npt.NDArray[np.intp]) -> None:
        """Keep only the episodes ``keep`` (indices into the current batch) in the internal state."""
        self._batch = len(keep)

    def _check_batch(
        self, q_read: FloatArray, T_bminus_bplus: FloatArray, in_view_correction: FloatArray
    ) -> int:
        q = self.chain.check_batch(q_read, "q_read")
        B = q.shape[0]
        if np.shape(T_bminus_bplus) != (B, 4, 4):
            raise ShapeError("T_bminus_bplus", (B, 4, 4), np.shape(T_bminus_bplus))
        if np.shape(in_view_correction) != (B, self.kin.n_in):
            raise ShapeError(
                "in_view_correction", (B, self.kin.n_in), np.shape(in_view_correction)
            )
        return B

    def imaginary_chain(
        self, q_read: FloatArray, T_bminus_bplus: FloatArray, in_view_correction: FloatArray
    ) -> ImaginaryChain:
        """Eq. 3 for the batch: corrected readings, their FK in b+, and ``T_c_bplus``.

        Raises:
            ShapeError: inconsistent batch shapes.
        """
        self._check_batch(q_read, T_bminus_bplus, in_view_correction)
        q = np.array(q_read, dtype=np.float64)
        q[:, self.kin.n_out :] += in_view_correction
        upto = self.kin.n_out if self.out_of_view else self.kin.n
        return ImaginaryChain(q, self.chain.forward(q, upto), self.T_c_bminus @ T_bminus_bplus)

    def controlled_pose(self, chain: ImaginaryChain) -> FloatArray:
        """``T_bplus_frame`` (B, 4, 4) of the controlled frame (link n_b or the tool tip)."""
        return chain.frames.link(self.kin.n_out) if self.out_of_view else chain.frames.tip


def check_dt(dt: Any) -> float:
    """Validate a step length [s] (finite, > 0).

    Raises:
        InputError: not a positive finite number.
    """
    try:
        x = float(dt)
    except (TypeError, ValueError) as err:
        raise InputError(f"dt must be a number of seconds, got {dt!r}") from err
    if not np.isfinite(x) or x <= 0.0:
        raise InputError(f"dt must be finite and > 0 s, got {dt!r}")
    return x


def goal_in_camera(
    T_frame_goal: Any, frame_id: str, known_frames: Mapping[str, FloatArray]
) -> FloatArray:
    """Express a goal pose given in frame ``frame_id`` in the camera frame.

    Args:
        T_frame_goal: (4, 4) goal pose in ``frame_id``.
        frame_id: the frame the goal is expressed in (e.g. a message header's frame_id).
        known_frames: ``T_c_frame`` (4, 4) for every frame the caller can resolve (include the
            camera frame itself with the identity).

    Returns:
        ``T_c_goal`` (4, 4).

    Raises:
        FrameError: ``frame_id`` is not in ``known_frames``.
        ShapeError, NonFiniteError, InputError: malformed pose.
    """
    if frame_id not in known_frames:
        raise FrameError(str(frame_id), sorted(known_frames))
    T_c_frame = as_transform(known_frames[frame_id], f"known_frames[{frame_id!r}]")
    return T_c_frame @ as_transform(T_frame_goal, "T_frame_goal")
