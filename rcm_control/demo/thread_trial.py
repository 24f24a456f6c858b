r"""Simulated suture-thread grasp trial (paper Section V-B, Table III): goals, scoring, report.

Thread points are drawn on a curve in the true PSM base frame. Each grasp goal is made reachable
by construction: yaw and pitch aim the shaft at the point, the insertion puts the jaw tip on it
(wrist angles and roll drawn at random), and the goal is the true tool-tip pose
``T_c_b_true FK(q*)`` in the camera frame. The approach pose backs off along the tool axis.
Success: the TRUE jaw tip ends within ``success_tolerance_m`` of the thread point.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.camera import StereoCamera
from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import make_transform

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ThreadTrialConfig:
    """``config/demo.yaml``; see the comments there for units."""

    controllers: tuple[str, ...] = param("controllers, in trial order")
    n_goals: int = param("thread points [-]", 1, 1000)
    seed: int = param("seed [-]", 0, 2**31 - 1)
    thread_center: tuple[float, ...] = param("curve centre in the base frame [m]", -0.3, 0.3)
    thread_span: tuple[float, ...] = param("curve extent [m]", 0.0, 0.2)
    roll_range: float = param("roll half-range [rad]", 0.0, math.pi)
    wrist_range: float = param("wrist half-range [rad]", 0.0, 1.3)
    approach_offset: float = param("approach back-off [m]", 0.0, 0.05)
    jaw_opening: float = param("jaw opening while approaching [rad]", 0.0, 1.4)
    jaw_closed: float = param("jaw goal when grasping [rad]", -0.7, 1.4)
    approach_timeout_s: float = param("approach timeout [s]", 0.1, 60.0)
    reach_timeout_s: float = param("reach timeout [s]", 0.1, 60.0)
    settle_s: float = param("goal_reached hold time [s]", 0.0, 5.0)
    startup_timeout_s: float = param("node start-up timeout [s]", 1.0, 300.0)
    success_tolerance_m: float = param("grasp tolerance on the true jaw tip [m]", 0.0, 0.02)
    target_rr_ik: int = param("paper target successes for RR and IK [-]", 0, 1000)
    camera_rate_hz: float = param("mock endoscope rate in the demo [Hz]", 1.0, 120.0)
    controller_rate_hz: float = param("controller rate in the demo [Hz]", 1.0, 2000.0)
    image_margin_px: float = param(
        "goal tool points at least this far inside the images [px]", 0.0, 200.0
    )
    max_draws: int = param(
        "thread-point draws allowed to find n_goals visible goals [-]", 1, 100000
    )

    @staticmethod
    def from_yaml(name: str = "demo") -> ThreadTrialConfig:
        return from_mapping(ThreadTrialConfig, load_yaml(name)["demo"], "demo")


@dataclass(frozen=True)
class GraspGoal:
    """One thread point and the two tool-tip goals that grasp it (camera frame)."""

    index: int
    point_c: FloatArray  # (3,) thread point [m]
    T_c_approach: FloatArray  # (4, 4) tool-tip approach pose
    T_c_grasp: FloatArray  # (4, 4) tool-tip grasp pose
    q_true_grasp: FloatArray  # (n,) the true joints that reach it


def thread_points(
    cfg: ThreadTrialConfig, rng: np.random.Generator, n: int | None = None
) -> FloatArray:
    """``n`` (default ``n_goals``) random points (N, 3) on the thread curve, in the base frame."""
    s = rng.uniform(0.0, 1.0, cfg.n_goals if n is None else n)
    c, span = np.asarray(cfg.thread_center), np.asarray(cfg.thread_span)
    return c + np.stack(
        [span[0] * (s - 0.5), span[1] * np.sin(math.pi * s), span[2] * np.cos(2 * math.pi * s)],
        axis=1,
    )


def grasp_joints(
    kin: PsmKinematics, p_base: FloatArray, roll: float, wrist: FloatArray
) -> FloatArray:
    """True joints whose jaw tip is at ``p_base`` (3,): aim the shaft, then set the insertion."""
    r = float(np.linalg.norm(p_base))
    u = p_base / r
    q = np.zeros(kin.n)
    # link-n_b origin direction p4 ~ [sin q1 cos q2, -sin q2, -cos q1 cos q2] (dvrk.md 1.3)
    q[1] = -math.asin(float(u[1]))
    q[0] = math.atan2(float(u[0]), -float(u[2]))
    q[3] = roll
    q[kin.n_out :] = wrist
    ins = kin.insertion_index
    for _ in range(3):  # the tip moves with the insertion; Newton on the distance along the aim
        tip = kin.frame_pose(q, "jaw_tip")[:3, 3]
        q[ins] += r - float(tip @ u)
    # the wrist swings the tip off the aim: a few Gauss-Newton steps on yaw/pitch/insertion
    for _ in range(20):
        err = kin.frame_pose(q, "jaw_tip")[:3, 3] - p_base
        if np.linalg.norm(err) < 1e-9:
            break
        # velocity of the jaw-tip point in the base frame: R_base_tip times the body linear part
        T = kin.frame_pose(q, "jaw_tip")
        Jp = T[:3, :3] @ kin.body_jacobian(q, "jaw_tip")[:3, :3]
        q[:3] -= np.linalg.lstsq(Jp, err, rcond=None)[0]
    return q


def make_goals(
    kin: PsmKinematics,
    T_c_b_true: FloatArray,
    cfg: ThreadTrialConfig,
    rng: np.random.Generator,
    cam: StereoCamera | None = None,
) -> list[GraspGoal]:
    """The trial's goals (see the module docstring).

    With ``cam``, a thread point is redrawn (up to ``max_draws`` times) until the tool tip at the
    grasp and approach poses and the wrist (link n_b, backed off by the approach) project into
    both images ``image_margin_px`` from the border, so the tracker keeps seeing the markers.

    Raises:
        ConfigError: no visible point after ``max_draws`` draws.
    """
    goals: list[GraspGoal] = []
    back = make_transform(np.eye(3), np.array([0.0, 0.0, -cfg.approach_offset]))
    for _ in range(cfg.max_draws):
        if len(goals) == cfg.n_goals:
            break
        p = thread_points(cfg, rng, 1)[0]
        roll = float(rng.uniform(-cfg.roll_range, cfg.roll_range))
        wrist = rng.uniform(-cfg.wrist_range, cfg.wrist_range, kin.n_in)
        q = kin.clip(grasp_joints(kin, p, roll, wrist))
        T_c_tip = T_c_b_true @ kin.tip_pose(q)
        T_c_approach = T_c_tip @ back
        T_c_nb = T_c_b_true @ kin.nb_pose(q)
        wrist_back = T_c_nb[:3, 3] - T_c_nb[:3, 2] * cfg.approach_offset
        if cam is not None:
            pts = np.stack([T_c_tip[:3, 3], T_c_approach[:3, 3], T_c_nb[:3, 3], wrist_back])
            uv_l, uv_r = cam.project(pts)
            if not (
                cam.in_image(uv_l, cfg.image_margin_px).all()
                and cam.in_image(uv_r, cfg.image_margin_px).all()
            ):
                continue
        point_c = (T_c_b_true @ np.append(kin.frame_pose(q, "jaw_tip")[:3, 3], 1.0))[:3]
        goals.append(GraspGoal(len(goals), point_c, T_c_approach, T_c_tip, q))
    if len(goals) < cfg.n_goals:
        raise ConfigError(
            "demo.thread_center",
            cfg.thread_center,
            f"only {len(goals)} of {cfg.n_goals} visible goals in {cfg.max_draws} draws",
        )
    return goals


def grasp_error(T_c_jaw_tip_true: FloatArray, point_c: FloatArray) -> float:
    """Distance [m] between the true jaw tip and the thread point."""
    return float(np.linalg.norm(T_c_jaw_tip_true[:3, 3] - point_c))


@dataclass
class GoalResult:
    """Outcome of one grasp."""

    controller: str
    index: int
    success: bool
    grasp_error_mm: float
    approach_reached: bool
    grasp_reached: bool
    time_s: float
    final_status: str


@dataclass
class TrialReport:
    """All grasps of all controllers, with the summary table."""

    results: list[GoalResult] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: controller -> real-time figures of its trial (rcm_control.demo.timing; None = not measured)
    timing: dict[str, dict[str, Any]] = field(default_factory=dict)

    def successes(self, controller: str) -> tuple[int, int]:
        rs = [r for r in self.results if r.controller == controller]
        return sum(r.success for r in rs), len(rs)

    def table_markdown(self, controllers: tuple[str, ...]) -> str:
        head = "| | " + " | ".join(controllers) + " |\n|---|" + "---|" * len(controllers) + "\n"
        row = (
            "| Success rate | "
            + " | ".join("{}/{}".format(*self.successes(c)) for c in controllers)
            + " |\n"
        )
        med = (
            "| Median grasp error [mm] | "
            + " | ".join(
                f"{np.median([r.grasp_error_mm for r in self.results if r.controller == c]):.2f}"
                if self.successes(c)[1]
                else "-"
                for c in controllers
            )
            + " |\n"
        )
        return head + row + med

    def timing_markdown(self, controllers: tuple[str, ...]) -> list[str]:
        """The real-time table (one column per controller's trial), or nothing if not measured."""
        if not any(self.timing.get(c) for c in controllers):
            return []
        rows = (
            ("Tracker processed frames [Hz]", "tracker", "rate_hz", "{:.1f}"),
            ("Tracker frames dropped", "tracker", "frames_dropped", "{:.0f}"),
            ("Camera frames published", "tracker", "camera_frames", "{:.0f}"),
            ("measured_js gap p50 [ms]", "measured_js", "gap_p50_ms", "{:.1f}"),
            ("measured_js gap p99 [ms]", "measured_js", "gap_p99_ms", "{:.1f}"),
            ("measured_js gap max [ms]", "measured_js", "gap_max_ms", "{:.1f}"),
            ("measured_js -> servo_jv p50 [ms]", "controller", "latency_p50_ms", "{:.2f}"),
            ("measured_js -> servo_jv p99 [ms]", "controller", "latency_p99_ms", "{:.2f}"),
        )

        def cell(c: str, group: str, key: str, fmt: str) -> str:
            v = self.timing.get(c, {}).get(group, {}).get(key)
            return "-" if v is None else fmt.format(v)

        lines = [
            "## Real time",
            "",
            "Tracker over the goals (its /diagnostics; dropped = camera frames it did not "
            "process); measured_js gaps and latency from the recorded header stamps (each "
            "servo_jv's stamp minus the newest earlier measured_js stamp).",
            "",
            "| | " + " | ".join(controllers) + " |",
            "|---|" + "---|" * len(controllers),
        ]
        lines += [
            f"| {label} | " + " | ".join(cell(c, g, k, f) for c in controllers) + " |"
            for label, g, k, f in rows
        ]
        return [*lines, ""]

    def write(self, out_dir: Path, controllers: tuple[str, ...], tolerance_m: float) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "report.json").write_text(
            json.dumps(
                {
                    "results": [asdict(r) for r in self.results],
                    "summary": {
                        c: dict(zip(("successes", "goals"), self.successes(c), strict=True))
                        for c in controllers
                    },
                    "success_tolerance_mm": tolerance_m * 1e3,
                    "timing": self.timing,
                    "notes": self.notes,
                },
                indent=2,
            )
        )
        lines = [
            "# Thread-grasp trial (mock PSM, real nodes over DDS)",
            "",
            f"Success: true jaw tip within {tolerance_m * 1e3:.2f} mm of the thread point.",
            "",
            self.table_markdown(controllers),
            *self.timing_markdown(controllers),
            "## Per goal",
            "",
            "| controller | goal | success | grasp error [mm] | approach reached | "
            "grasp reached | time [s] | final status |",
            "|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r.controller} | {r.index} | {'yes' if r.success else 'no'} | "
            f"{r.grasp_error_mm:.2f} | {r.approach_reached} | {r.grasp_reached} | "
            f"{r.time_s:.2f} | {r.final_status} |"
            for r in self.results
        ]
        if self.notes:
            lines += ["", "## Notes", "", *[f"- {n}" for n in self.notes]]
        (out_dir / "report.md").write_text("\n".join(lines) + "\n")
