"""The simulation protocol of paper Section V-A: episode sampling, batched rollout, metrics.

Two studies: ``out_of_view`` (goal = link n_b pose, joints 1..n_b controlled) and ``full`` (goal
= tool-tip pose, all joints). Per episode, true start and end configurations give the start and
end poses by FK of the true chain, so the goals are reachable; the out-of-view readings carry a
constant bias ``e = +-level * e_max`` (a seeded random sign per joint), and both the true and the
read joints of the start and end configurations lie inside the (sampling) joint limits. During
``steps`` control steps the goal moves from the start to the end pose (position linear,
orientation slerp) over the first ``goal_steps`` and then holds; an episode ends early once the
true pose is within the convergence tolerances of the final goal.

Step k (k = 0..steps-1): goal ``s = min((k + 1) / goal_steps, 1)``; the oracle gives the exact
lumped transform of the current joints; the controller's command passes the safety stage; the
plant integrates it for ``dt``; the tracking error is the true pose against the step's goal.
Metrics: final errors (at convergence or at the last step), RMS tracking errors over the steps
run, converged flag, steps used.

Every episode's sample depends only on (seed, study, level, episode), so any split of the work
over processes gives the same results.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.config import load_yaml, require
from rcm_control.controllers import ControllerConfig, make_controller
from rcm_control.controllers.chain import BatchChain, ChainFrames
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import (
    exp6_batch,
    interpolate_batch,
    inverse_batch,
    position_orientation_error_batch,
)
from rcm_control.safety import SafetyLimits, make_safe_batch
from rcm_control.sim.plant import integrate_joints
from rcm_control.validation import require_range

FloatArray = npt.NDArray[np.float64]

STUDIES = ("out_of_view", "full")
#: Integer key of a level in the seed: level percent * this.
_LEVEL_KEY_SCALE = 1000
#: Levels [%] closer than this are the same level; sampling intervals may be empty by this much [rad, m].
_LEVEL_TOL, _BOUND_TOL = 1e-9, 1e-12
#: Last word of the seed of an episode's estimate noise (keeps the episode sampling unchanged).
_NOISE_KEY = 1


@dataclass(frozen=True)
class Method:
    """A compared method: a controller name plus IK overrides, and its label in the tables."""

    name: str
    controller: str
    label: str
    ik_overrides: tuple[tuple[str, Any], ...] = ()

    def config(self, base: ControllerConfig, study: str) -> ControllerConfig:
        """Controller settings of this method in ``study``."""
        ik = (
            dataclasses.replace(base.ik, **dict(self.ik_overrides))
            if self.ik_overrides
            else base.ik
        )
        return dataclasses.replace(base, chain=study, ik=ik)


@dataclass(frozen=True)
class ProtocolConfig:
    """Every number of the protocol (``config/benchmark.yaml``; units in the field names)."""

    episodes: int
    levels: int
    table_levels_percent: tuple[float, ...]
    add_table_levels: bool
    threshold_percent: float
    e_max: tuple[float, ...]  # (n_b,) [rad, rad, m, rad]
    steps: int
    goal_steps: int
    dt_s: float
    converged_position_m: float
    converged_rotation_rad: float
    seed: int
    converged_median_mm: float
    converged_median_deg: float
    insertion_lower_m: float
    roll_range_rad: tuple[float, float]
    in_view_range_fraction: float
    T_c_b: FloatArray
    methods: tuple[Method, ...]
    paper: dict[str, Any]

    @classmethod
    def from_yaml(cls, name: str = "benchmark") -> ProtocolConfig:
        """Load and validate ``config/<name>.yaml``.

        Raises:
            ConfigError: a value is missing or out of range.
        """
        data = load_yaml(name)
        p = require(data, "protocol", name)
        s = require(data, "sampling", name)
        cam = require(data, "camera", name)
        em = require(p, "e_max", "protocol")

        def integer(key: str, lo: int) -> int:
            v = require(p, key, "protocol")
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"protocol.{key}", v, f"must be an integer >= {lo}")
            return v

        def num(
            d: dict[str, Any], where: str, key: str, lo: float | None = None, **kw: Any
        ) -> float:
            return require_range(f"{where}.{key}", require(d, key, where), lo, **kw)

        e_max = (
            math.radians(num(em, "protocol.e_max", "yaw_deg", 0.0)),
            math.radians(num(em, "protocol.e_max", "pitch_deg", 0.0)),
            num(em, "protocol.e_max", "insertion_m", 0.0),
            math.radians(num(em, "protocol.e_max", "roll_deg", 0.0)),
        )
        roll = tuple(float(x) for x in require(s, "roll_range_rad", "sampling"))
        if len(roll) != 2 or roll[0] >= roll[1]:
            raise ConfigError(
                "sampling.roll_range_rad", roll, "must be [lower, upper], lower < upper"
            )
        pos = np.array(require(cam, "position_m", "camera"), dtype=np.float64)
        rpy = np.array(require(cam, "rpy_rad", "camera"), dtype=np.float64)
        if pos.shape != (3,) or rpy.shape != (3,) or not np.isfinite([*pos, *rpy]).all():
            raise ConfigError("camera", cam, "position_m and rpy_rad must be 3 finite numbers")
        methods = []
        for mname, m in require(data, "methods", name).items():
            m = dict(m)
            ctrl = str(require(m, "controller", f"methods.{mname}"))
            label = str(m.pop("label", mname))
            m.pop("controller")
            methods.append(Method(str(mname), ctrl, label, tuple(sorted(m.items()))))
        steps, goal_steps = integer("steps", 1), integer("goal_steps", 1)
        if goal_steps > steps:
            raise ConfigError("protocol.goal_steps", goal_steps, f"must be <= steps={steps}")
        add = require(p, "add_table_levels", "protocol")
        if not isinstance(add, bool):
            raise ConfigError("protocol.add_table_levels", add, "must be true or false")
        return cls(
            episodes=integer("episodes", 1),
            levels=integer("levels", 2),
            table_levels_percent=tuple(
                require_range("protocol.table_levels_percent", x, 0.0, 100.0)
                for x in require(p, "table_levels_percent", "protocol")
            ),
            add_table_levels=add,
            threshold_percent=num(p, "protocol", "threshold_percent", 0.0),
            e_max=e_max,
            steps=steps,
            goal_steps=goal_steps,
            dt_s=num(p, "protocol", "dt_s", 0.0, lo_open=True),
            converged_position_m=1e-3
            * num(p, "protocol", "converged_position_mm", 0.0, lo_open=True),
            converged_rotation_rad=math.radians(
                num(p, "protocol", "converged_rotation_deg", 0.0, lo_open=True)
            ),
            seed=integer("seed", 0),
            converged_median_mm=num(p, "protocol", "converged_median_mm", 0.0, lo_open=True),
            converged_median_deg=num(p, "protocol", "converged_median_deg", 0.0, lo_open=True),
            insertion_lower_m=num(s, "sampling", "insertion_lower_m", 0.0),
            roll_range_rad=(roll[0], roll[1]),
            in_view_range_fraction=num(s, "sampling", "in_view_range_fraction", 0.0, hi=1.0),
            T_c_b=_pose_from_rpy(pos, rpy),
            methods=tuple(methods),
            paper=dict(data.get("paper") or {}),
        )

    def grid_levels_percent(self) -> tuple[float, ...]:
        """The protocol's levels [%]: 100 (i - 1) / (levels - 1), plus the table levels if asked."""
        grid = [100.0 * i / (self.levels - 1) for i in range(self.levels)]
        if self.add_table_levels:
            grid += [
                x for x in self.table_levels_percent if min(abs(x - g) for g in grid) > _LEVEL_TOL
            ]
        return tuple(sorted(grid))

    def method(self, name: str) -> Method:
        """The method called ``name``.

        Raises:
            ConfigError: unknown method.
        """
        for m in self.methods:
            if m.name == name:
                return m
        raise ConfigError(
            "methods", name, f"unknown method (known: {[m.name for m in self.methods]})"
        )


def _pose_from_rpy(p: FloatArray, rpy: FloatArray) -> FloatArray:
    r, pi, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(pi),
        math.sin(pi),
        math.cos(y),
        math.sin(y),
    )
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = p
    return T


@dataclass(frozen=True)
class Episodes:
    """A batch of E episodes of one study.

    Attributes:
        level_percent: (E,) error level [%].
        index: (E,) episode number within its level.
        q_start, q_end: (E, n) true start and end joints.
        bias: (E, n) reading bias (``q_read = q_true - bias``; zero on in-view joints).
    """

    level_percent: FloatArray
    index: npt.NDArray[np.intp]
    q_start: FloatArray
    q_end: FloatArray
    bias: FloatArray


def sampling_bounds(
    kin: PsmKinematics, proto: ProtocolConfig, study: str
) -> tuple[FloatArray, FloatArray]:
    """Per-joint sampling bounds (n,) [rad, m] before the error-dependent intersection."""
    lo, hi = np.array(kin.lower, dtype=np.float64), np.array(kin.upper, dtype=np.float64)
    lo[kin.insertion_index] = max(lo[kin.insertion_index], proto.insertion_lower_m)
    roll = kin.n_out - 1
    lo[roll], hi[roll] = (
        max(lo[roll], proto.roll_range_rad[0]),
        min(hi[roll], proto.roll_range_rad[1]),
    )
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    f = proto.in_view_range_fraction
    lo[kin.n_out :] = mid[kin.n_out :] - f * half[kin.n_out :]
    hi[kin.n_out :] = mid[kin.n_out :] + f * half[kin.n_out :]
    if study == "out_of_view":
        lo[kin.n_out :] = hi[kin.n_out :] = 0.0
    return lo, hi


def make_episodes(
    kin: PsmKinematics,
    proto: ProtocolConfig,
    study: str,
    levels_percent: list[float] | tuple[float, ...],
    episodes: int | None = None,
) -> Episodes:
    """Sample the episodes of ``study`` at the given levels [%] (seeded per level and episode).

    Raises:
        ConfigError: unknown study, or no joint value keeps both true and read inside the limits.
    """
    if study not in STUDIES:
        raise ConfigError("study", study, f"must be one of {STUDIES}")
    n_ep = proto.episodes if episodes is None else episodes
    lo, hi = sampling_bounds(kin, proto, study)
    e_max = np.array(proto.e_max)
    rows: dict[str, list[Any]] = {k: [] for k in ("level", "index", "q0", "q1", "bias")}
    for level in levels_percent:
        lvl = require_range("level_percent", level, 0.0, 100.0)
        for ep in range(n_ep):
            ss = np.random.SeedSequence(
                [proto.seed, STUDIES.index(study), round(lvl * _LEVEL_KEY_SCALE), ep]
            )
            rng = np.random.default_rng(ss)
            e = rng.choice([-1.0, 1.0], size=kin.n_out) * (lvl / 100.0) * e_max
            a, b = lo.copy(), hi.copy()
            # read = true - e inside [lo, hi]  <=>  true inside [lo + e, hi + e]
            a[: kin.n_out] = np.maximum(lo[: kin.n_out], lo[: kin.n_out] + e)
            b[: kin.n_out] = np.minimum(hi[: kin.n_out], hi[: kin.n_out] + e)
            if np.any(a > b + _BOUND_TOL):
                j = int(np.flatnonzero(a > b + _BOUND_TOL)[0])
                raise ConfigError(
                    "protocol.e_max",
                    proto.e_max,
                    f"joint {kin.joint_names[j]} has no valid value at {lvl}%",
                )
            b = np.maximum(a, b)
            bias = np.zeros(kin.n)
            bias[: kin.n_out] = e
            rows["level"].append(lvl)
            rows["index"].append(ep)
            rows["q0"].append(rng.uniform(a, b))
            rows["q1"].append(rng.uniform(a, b))
            rows["bias"].append(bias)
    return Episodes(
        np.array(rows["level"], dtype=np.float64),
        np.array(rows["index"], dtype=np.intp),
        np.array(rows["q0"]).reshape(-1, kin.n),
        np.array(rows["q1"]).reshape(-1, kin.n),
        np.array(rows["bias"]).reshape(-1, kin.n),
    )


@dataclass(frozen=True)
class TrackerErrors:
    """Imperfections of the lumped-error estimate in the batched rollout (all zero: exact).

    Attributes:
        position_noise_m: std of the translation noise of T_bminus_bplus (per axis) [m].
        rotation_noise_rad: std of the rotation noise of T_bminus_bplus (per axis) [rad].
        latency_steps: the estimate used at step k is measured at step k - latency_steps
            (the first measurement until then) [control steps].
        period_steps: a measurement is taken every period_steps control steps and held in
            between [control steps] (1: every step).

    The noise is that of the tracked link-n_b pose: ``FK_nb(q_true) exp6([n_p; n_r])`` enters
    eq. 3 in place of the true pose, so the controller sees its pose off by a body-frame twist
    with per-axis stds ``position_noise_m`` and ``rotation_noise_rad`` (the tracker bench's
    figures are of that pose). The twists are drawn per episode from (seed, study, level,
    episode) alone.

    Raises:
        ConfigError: a value is negative, or period_steps < 1.
    """

    position_noise_m: float = 0.0
    rotation_noise_rad: float = 0.0
    latency_steps: int = 0
    period_steps: int = 1

    def __post_init__(self) -> None:
        require_range("tracker.position_noise_m", self.position_noise_m, 0.0)
        require_range("tracker.rotation_noise_rad", self.rotation_noise_rad, 0.0)
        for key, lo in (("latency_steps", 0), ("period_steps", 1)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"tracker.{key}", v, f"must be an integer >= {lo}")

    @property
    def noisy(self) -> bool:
        """Whether the estimate carries noise."""
        return self.position_noise_m > 0.0 or self.rotation_noise_rad > 0.0

    @property
    def exact(self) -> bool:
        """No noise, no latency, a measurement every step."""
        return not self.noisy and self.latency_steps == 0 and self.period_steps == 1

    def measured_step(self, k: int) -> int:
        """The step whose measurement is used at step k (the newest one at least latency old)."""
        j = k - self.latency_steps
        return 0 if j <= 0 else (j // self.period_steps) * self.period_steps


@dataclass(frozen=True)
class CableErrors:
    """Reading errors of the out-of-view joints that are not constant (all zero: none).

    ``q_read = q_true - bias - h * s_k - r * t * sign(bias)``: ``s_k`` (+-1, 0 until the joint
    first moves) is the direction of the joint's last motion (hysteresis: the reading lags the
    motion by ``h``), ``r`` a drift rate that grows the error magnitude (sign +1 where the bias is
    0) and ``t = k dt``. Per out-of-view joint (yaw, pitch, insertion, roll).

    Attributes:
        hysteresis: (n_b,) half-widths ``h`` [rad, rad, m, rad].
        drift_per_s: (n_b,) drift rates ``r`` [rad/s, rad/s, m/s, rad/s].

    Raises:
        ConfigError: a value is negative or not finite, or the lengths differ from 4.
    """

    hysteresis: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    drift_per_s: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for key in ("hysteresis", "drift_per_s"):
            v = getattr(self, key)
            if len(v) != 4:
                raise ConfigError(
                    f"cable.{key}", v, "needs 4 values (yaw, pitch, insertion, roll)"
                )
            for x in v:
                require_range(f"cable.{key}", x, 0.0)

    @property
    def active(self) -> bool:
        """Whether any error is non-zero."""
        return any(self.hysteresis) or any(self.drift_per_s)


def estimate_noise(
    proto: ProtocolConfig, study: str, episodes: Episodes, tracker: TrackerErrors, steps: int
) -> FloatArray:
    """Per-episode twists (E, steps, 6) ``[n_p; n_r]`` of the estimate noise, seeded per episode."""
    out = np.empty((episodes.index.size, steps, 6))
    for i, (lvl, ep) in enumerate(zip(episodes.level_percent, episodes.index, strict=True)):
        ss = np.random.SeedSequence(
            [proto.seed, STUDIES.index(study), round(lvl * _LEVEL_KEY_SCALE), int(ep), _NOISE_KEY]
        )
        rng = np.random.default_rng(ss)
        out[i, :, :3] = rng.normal(0.0, tracker.position_noise_m, (steps, 3))
        out[i, :, 3:] = rng.normal(0.0, tracker.rotation_noise_rad, (steps, 3))
    return out


@dataclass(frozen=True)
class RolloutResult:
    """Per-episode metrics (E,) of one batch rollout, and the controller steps it ran."""

    final_pos_mm: FloatArray
    final_ori_deg: FloatArray
    track_pos_mm: FloatArray
    track_ori_deg: FloatArray
    converged: npt.NDArray[np.bool_]
    steps: npt.NDArray[np.intp]
    controller_steps: int


def rollout(
    kin: PsmKinematics,
    study: str,
    method: Method,
    episodes: Episodes,
    proto: ProtocolConfig,
    ctrl_config: ControllerConfig,
    limits: SafetyLimits,
    tracker: TrackerErrors | None = None,
    cable: CableErrors | None = None,
) -> RolloutResult:
    """Run all ``episodes`` of ``study`` with ``method`` at once (see the module docstring).

    The FK of the true joints after a step serves both the step's metrics and the next step's
    estimate, and the second pose error is skipped once the goal holds; both give the same
    numbers as computing them again. ``tracker`` degrades the estimate (default: exact).
    """
    tracker = tracker or TrackerErrors()
    cable = cable or CableErrors()
    chain = BatchChain(kin)
    nb, E, dt = kin.n_out, episodes.q_start.shape[0], proto.dt_s
    upto = nb if study == "out_of_view" else kin.n

    def frame_pose(f: ChainFrames) -> FloatArray:
        return proto.T_c_b @ (f.link(nb) if study == "out_of_view" else f.tip)

    ctrl = make_controller(method.controller, kin, method.config(ctrl_config, study), proto.T_c_b)
    T_start = frame_pose(chain.forward(episodes.q_start, upto))
    T_end = frame_pose(chain.forward(episodes.q_end, upto))
    q, bias = episodes.q_start.copy(), episodes.bias.copy()
    noise = estimate_noise(proto, study, episodes, tracker, proto.steps) if tracker.noisy else None
    hyst = np.zeros(kin.n)
    hyst[:nb] = cable.hysteresis
    drift = np.zeros((E, kin.n))
    drift[:, :nb] = np.where(bias[:, :nb] < 0.0, -1.0, 1.0) * np.array(cable.drift_per_s)
    direction = np.zeros((E, kin.n))

    def read(q_true: FloatArray, k: int) -> FloatArray:
        if not cable.active:
            return q_true - bias
        return q_true - bias - hyst * direction - drift * (k * dt)

    idx = np.arange(E)

    def measure(
        f_true: ChainFrames, q_true: FloatArray, q_read: FloatArray, k: int
    ) -> tuple[FloatArray, FloatArray]:
        """Exact lumped transform (eq. 3 with T_bminus_b = I) from the true FK, plus noise."""
        T_b_nb = f_true.link(nb)
        if noise is not None:  # the tracked link-n_b pose is off by a body-frame twist
            T_b_nb = T_b_nb @ exp6_batch(noise[idx, k])
        T = T_b_nb @ inverse_batch(chain.forward(q_read, nb).link(nb))
        return T, q_true[:, nb:] - q_read[:, nb:]

    # Measurements by step, on the full episode axis (rows of finished episodes go stale).
    history: dict[int, tuple[FloatArray, FloatArray]] = {}

    def estimate(
        f_true: ChainFrames, q_true: FloatArray, q_read: FloatArray, k: int
    ) -> tuple[FloatArray, FloatArray]:
        if tracker.exact:
            return measure(f_true, q_true, q_read, k)
        if k % tracker.period_steps == 0:
            T, c = measure(f_true, q_true, q_read, k)
            full_T, full_c = np.empty((E, 4, 4)), np.empty((E, kin.n - nb))
            full_T[idx], full_c[idx] = T, c
            history[k] = (full_T, full_c)
        j = tracker.measured_step(k)
        for old in [s for s in history if s < j]:
            del history[old]
        T, c = history[j]
        return T[idx], c[idx]

    q_read = read(q, 0)
    f_true = chain.forward(q, upto)
    ctrl.reset_batch(q_read, *estimate(f_true, q, q_read, 0))
    sum_p, sum_r = np.zeros(E), np.zeros(E)
    out_p, out_r = np.zeros(E), np.zeros(E)
    conv, steps = np.zeros(E, dtype=bool), np.zeros(E, dtype=np.intp)
    total = 0
    for k in range(proto.steps):
        s = min((k + 1) / proto.goal_steps, 1.0)
        holds = s >= 1.0
        goal = T_end if holds else interpolate_batch(T_start, T_end, s)
        q_read = read(q, k)
        out = ctrl.step_batch(q_read, *estimate(f_true, q, q_read, k), goal, dt)
        qdot, _ = make_safe_batch(out.qdot, q_read, limits, dt)
        q_new = integrate_joints(q, qdot, dt, kin.lower, kin.upper)
        if cable.active:
            dq = q_new - q
            direction = np.where(np.abs(dq) > 0.0, np.sign(dq), direction)
        q = q_new
        total += idx.size
        f_true = chain.forward(q, upto)
        T_true = frame_pose(f_true)
        ep, er = position_orientation_error_batch(T_true, goal)
        sum_p[idx] += ep**2
        sum_r[idx] += er**2
        fp, fr = (ep, er) if holds else position_orientation_error_batch(T_true, T_end)
        done = (fp < proto.converged_position_m) & (fr < proto.converged_rotation_rad)
        last = k == proto.steps - 1
        rec = np.ones_like(done) if last else done
        g = idx[rec]
        out_p[g], out_r[g], conv[g], steps[g] = fp[rec], fr[rec], done[rec], k + 1
        if last:
            break
        if done.any():
            keep = np.flatnonzero(~done)
            if keep.size == 0:
                break
            idx, q, bias = idx[keep], q[keep], bias[keep]
            drift, direction = drift[keep], direction[keep]
            T_start, T_end = T_start[keep], T_end[keep]
            f_true = f_true.select(keep)
            ctrl.select(keep)
    n_steps = np.maximum(steps, 1)
    return RolloutResult(
        1e3 * out_p,
        np.degrees(out_r),
        1e3 * np.sqrt(sum_p / n_steps),
        np.degrees(np.sqrt(sum_r / n_steps)),
        conv,
        steps,
        total,
    )
