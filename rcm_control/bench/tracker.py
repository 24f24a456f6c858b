"""``rcm-bench-tracker``: the tracker on a synthetic 20 s stereo sequence; prints and writes figures.

The tool follows sinusoids on its TRUE joints; the readings carry out-of-view errors of
``error_fraction * e_max`` (the paper's e_max), in-view and jaw errors; the calibrated hand-eye
is off by the error of ``config/camera.yaml``; the rendered markers are shifted by
``detection_noise_px``; the tool is hidden for ``occlusion_duration`` from ``occlusion_start``.
Errors are those of the corrected tool-tip pose ``T_c_tip`` against the truth, and of the
in-view corrections against the true reading errors. Wall-clock time is measured here only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse, position_orientation_error
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.motion import state_walk_stds
from rcm_control.tracking.observability import (
    CorrectionInformation,
    FeatureNoise,
    TrueFrame,
    information_curve,
)
from rcm_control.tracking.projection import shaft_lines
from rcm_control.tracking.render import (
    RenderConfig,
    StereoRenderer,
    ToolMismatch,
    draw_overlay,
    limit_cv_threads,
    write_png,
)
from rcm_control.tracking.tracker import LumpedErrorTracker

FloatArray = npt.NDArray[np.float64]
BENCH_NODE = "rcm_tracker_bench"
#: The steady-state figures use frames from this time on [s] (the start-up is excluded) ...
STEADY_START_S = 1.0
#: ... and the "without recovery second" figures also drop this long after the occlusion [s].
RECOVERY_S = 1.0
#: The information reference needs a marker std > 0; a noise-free bench uses this [px]
#: (the detector's own precision on noise-free images is a few tenths of a pixel).
MIN_MARKER_STD_PX = 0.1


@dataclass(frozen=True)
class BenchConfig:
    """The synthetic sequence (section ``rcm_tracker_bench`` of ``config/tracker.yaml``)."""

    duration: float = param("[s] sequence length", 0.1, 3600.0)
    rate: float = param("[Hz] frame rate", 1.0, 1000.0)
    seed: int = param("[-] seed", 0, 2**31 - 1)
    q_center: tuple[float, ...] = param("[rad or m] trajectory centre, true joints")
    q_amplitude: tuple[float, ...] = param("[rad or m] trajectory amplitude")
    q_period: tuple[float, ...] = param("[s] trajectory periods", 0.01, 1e4)
    q_phase: tuple[float, ...] = param("[rad] trajectory phases")
    jaw_center: float = param("[rad] true jaw centre")
    jaw_amplitude: float = param("[rad] true jaw amplitude", 0.0, 3.2)
    jaw_period: float = param("[s] jaw period", 0.01, 1e4)
    e_max: tuple[float, ...] = param("[rad or m] the paper's out-of-view e_max")
    error_fraction: float = param("[-] out-of-view error = fraction * e_max", -2.0, 2.0)
    in_view_error: tuple[float, ...] = param("[rad] in-view reading errors")
    jaw_error: float = param("[rad] jaw reading error", -1.0, 1.0)
    detection_noise_px: float = param("[px] marker shift std", 0.0, 20.0)
    occlusion_start: float = param("[s] start of the total occlusion", 0.0, 3600.0)
    occlusion_duration: float = param("[s] length of the total occlusion", 0.0, 3600.0)
    converged_position: float = param("[m] convergence threshold, position", 0.0, 1.0)
    converged_orientation: float = param("[rad] convergence threshold, orientation", 0.0, 3.2)
    converged_hold: float = param("[s] convergence must hold this long", 0.0, 100.0)
    overlay_time: float = param("[s] time of the overlay frame", 0.0, 3600.0)
    start_time: float = param(
        "[s] the sequence starts at this time of the trajectory", 0.0, 3600.0
    )
    startup_starts: tuple[float, ...] = param("[s] start times of the start-up sweep")
    startup_duration: float = param("[s] length of each start-up run", 0.1, 3600.0)
    startup_target: float = param("[s] start-up target the sweep counts against", 0.0, 3600.0)
    information_line_rho_px: float = param(
        "[px] shaft-line offset std of the reference", 1e-6, 100.0
    )
    information_line_theta_rad: float = param(
        "[rad] shaft-line angle std of the reference", 1e-9, 1.0
    )
    information_outline_px: float = param(
        "[px] jaw-outline point std of the reference", 1e-6, 100.0
    )
    information_fraction: float = param(
        "[-] corrections determined: reference below this share of converged_orientation", 0.0, 1.0
    )
    information_lumped_sigma: tuple[float, ...] = param(
        "[m, rad] the tracked reference's prior stds of the lumped transform", 1e-9, 10.0
    )
    roll_offsets: tuple[float, ...] = param(
        "[rad] --roll-sweep: the particles turned by these about the shaft after frame 0",
        -7.0,
        7.0,
    )
    roll_sweep_duration: float = param("[s] length of each --roll-sweep run", 0.1, 3600.0)
    wrong_hypothesis_rotation: float = param(
        "[rad] a start still this far off after startup_target converged to a wrong one", 0.0, 3.2
    )

    def __post_init__(self) -> None:
        if len(self.information_lumped_sigma) != 2:
            raise ConfigError(
                f"{BENCH_NODE}.information_lumped_sigma",
                self.information_lumped_sigma,
                "must be [translation, rotation]",
            )

    @classmethod
    def from_yaml(cls, path: str = "tracker") -> BenchConfig:
        """Load the ``rcm_tracker_bench`` section."""
        return from_mapping(cls, load_yaml(path, node=BENCH_NODE), BENCH_NODE)


def true_joints(cfg: BenchConfig, t: float) -> tuple[FloatArray, float]:
    """True joints (n,) and jaw [rad] at time t."""
    c, a = np.array(cfg.q_center), np.array(cfg.q_amplitude)
    w = 2.0 * math.pi / np.array(cfg.q_period)
    q = c + a * np.sin(w * t + np.array(cfg.q_phase))
    jaw = cfg.jaw_center + cfg.jaw_amplitude * math.sin(2.0 * math.pi * t / cfg.jaw_period)
    return q, jaw


def reading_errors(bench: BenchConfig, kin: PsmKinematics) -> FloatArray:
    """Joint reading errors (n,) of the sequence: ``q_read = q_true - e`` [rad or m]."""
    e = np.zeros(kin.n)
    e[: kin.n_out] = bench.error_fraction * np.array(bench.e_max)
    e[kin.n_out :] = bench.in_view_error
    return e


def settle_time(t: FloatArray, ok: npt.NDArray[np.bool_], start: float, hold: float) -> float:
    """First time >= start from which ``ok`` holds for ``hold`` seconds (NaN if never)."""
    idx = np.flatnonzero(t >= start)
    for k in idx:
        window = (t >= t[k]) & (t <= t[k] + hold)
        if t[k] + hold <= t[-1] and ok[window].all():
            return float(t[k] - start)
    return float("nan")


def converged_flags(
    bench: BenchConfig, a: FloatArray
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Per frame of a :func:`simulate` table: tip position within the criterion, and both."""
    ok_pos = a[:, 1] < bench.converged_position
    return ok_pos, ok_pos & (a[:, 2] < bench.converged_orientation)


#: Columns of the per-frame table returned by :func:`simulate`.
COLUMNS = (
    "t",
    "tip_position_error",
    "tip_orientation_error",
    "wrist_pitch_correction_error",
    "wrist_yaw_correction_error",
    "jaw_correction_error",
    "lost",
    "confidence",
    "occluded",
    "n_features",
    "nb_position_error",
    "nb_orientation_error",
    "bound_violation",
)


def run(
    bench: BenchConfig,
    tcfg: TrackerConfig,
    overlay: Path | None = None,
    quiet: bool = False,
    repeat: int = 1,
    mismatch: ToolMismatch | None = None,
    tool: str | None = None,
) -> dict[str, object]:
    """Run the sequence ``repeat`` times (the tracker is seeded: the same estimates); the figures.

    The CPU rate is the median over the runs; ``tracker_cpu_rate_hz_runs`` lists them and
    ``load_average_1min`` the machine's 1-minute load average before and after (other
    processes share the cores: the rate falls with the load).
    """
    load_before = os.getloadavg()[0]
    a, t_render, t_track, c_track = simulate(bench, tcfg, overlay, mismatch, tool=tool)
    n = len(a) - 1
    rates = [n / c_track if c_track > 0 else math.nan]
    for _ in range(repeat - 1):
        _, _, _, c_k = simulate(bench, tcfg, None, mismatch, tool=tool)
        rates.append(n / c_k if c_k > 0 else math.nan)
    c_median = n / float(np.median(rates)) if all(math.isfinite(r) for r in rates) else c_track
    figures = summarise(bench, tcfg, a, t_render, t_track, c_median, True)
    figures["tracker_cpu_rate_hz_runs"] = rates
    figures["load_average_1min"] = [load_before, os.getloadavg()[0]]
    if not quiet:
        print(json.dumps(figures, indent=2))
    return figures


def simulate(
    bench: BenchConfig,
    tcfg: TrackerConfig,
    overlay: Path | None = None,
    mismatch: ToolMismatch | None = None,
    roll_offset: float = 0.0,
    tool: str | None = None,
) -> tuple[FloatArray, float, float, float]:
    """Run the sequence.

    ``mismatch``: the renderer draws a tool that differs from the tracker's model this way.
    ``roll_offset`` [rad]: after the first frame the particles are turned by this about the
    shaft of the estimate's link n_b (a start that took that hypothesis). ``tool``: the
    tracker's tool file (e.g. a calibrated one; None: the configured one, the renderer's).

    Returns:
        The per-frame table (frames, len(COLUMNS)), the render and tracker wall-clock seconds and
        the tracker's CPU seconds (first frame, with the initialisation, excluded).
    """
    limit_cv_threads(1)
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    rcfg = dataclasses.replace(RenderConfig.from_yaml(), marker_jitter_px=bench.detection_noise_px)
    renderer = StereoRenderer(kin, cam, rcfg, mismatch)
    rng_render = np.random.default_rng(bench.seed)
    kin_t = kin if tool is None else PsmKinematics.from_config(tool=tool)
    tracker = LumpedErrorTracker(
        kin_t, cam, tcfg, T_c_bminus, np.random.default_rng(bench.seed + 1)
    )
    e = reading_errors(bench, kin)
    n_frames = round(bench.duration * bench.rate)
    t_overlay = min(bench.overlay_time, (n_frames - 1) / bench.rate)  # a short run: its last frame
    rows = []
    t_render = t_track = c_track = 0.0
    overlay_img = None
    for k in range(n_frames):
        t = k / bench.rate
        q_true, jaw_true = true_joints(bench, bench.start_time + t)
        q_read, jaw_read = q_true - e, jaw_true - bench.jaw_error
        occluded = bench.occlusion_start <= t < bench.occlusion_start + bench.occlusion_duration
        t0 = time.perf_counter()
        left, right = renderer.render(
            q_true, jaw_true, T_c_b, rng_render, tool_visible=not occluded
        )
        t1, c1 = time.perf_counter(), time.process_time()
        out = tracker.step(left, right, q_read, jaw_read, t)
        t2, c2 = time.perf_counter(), time.process_time()
        if k > 0:  # the first frame includes the initialisation
            t_render += t1 - t0
            t_track += t2 - t1
            c_track += c2 - c1
        elif roll_offset != 0.0:
            turn_particles(tracker, q_read, roll_offset)
        T_true = T_c_b @ kin.tip_pose(q_true)
        dp, dr = position_orientation_error(out.T_c_tip, T_true)
        corr_err = np.abs(out.estimate.in_view_correction - e[kin.n_out :])
        rows.append(
            (
                t,
                dp,
                dr,
                *corr_err,
                abs(out.estimate.jaw_correction - bench.jaw_error),
                out.lost,
                out.confidence,
                occluded,
                out.n_features,
                *position_orientation_error(out.T_c_nb, T_c_b @ kin.nb_pose(q_true)),
                out.bound_violation,
            )
        )
        if overlay is not None and overlay_img is None and t >= t_overlay:
            view = tracker.projection.view(
                out.estimate.T_bminus_bplus[None],
                np.concatenate((out.estimate.in_view_correction, [out.estimate.jaw_correction]))[
                    None
                ],
                q_read,
                jaw_read,
            )
            uv, vis = tracker.projection.expected(view, 0.0)
            lines, _ = shaft_lines(out.T_c_nb[None], tracker.model.shaft_radius, cam)
            obs = tracker.observe(left, right)
            img = draw_overlay(left, uv[0][vis[0]], obs.markers_left, lines[0])
            c = np.nanmean(uv[0][vis[0]], axis=0) if vis[0].any() else np.array([cam.cx, cam.cy])
            h, w = cam.height // 2, cam.width // 2
            y0 = int(np.clip(c[1] - h / 2, 0, cam.height - h))
            x0 = int(np.clip(c[0] - w / 2, 0, cam.width - w))
            overlay_img = img[y0 : y0 + h, x0 : x0 + w]
            write_png(overlay, overlay_img)
    return np.array(rows, dtype=np.float64), t_render, t_track, c_track


def turn_particles(tracker: LumpedErrorTracker, q_read: FloatArray, angle: float) -> None:
    """Turn every particle by ``angle`` [rad] about the shaft (z) of the estimate's link n_b."""
    last = tracker.last
    if last is None:
        return
    E_est = last.estimate.T_bminus_bplus
    A = tracker.kin.nb_pose(q_read)
    Rz = np.eye(4)
    Rz[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    X = E_est @ A @ Rz @ inverse(A) @ inverse(E_est)
    E, c, _ = tracker.particles
    tracker.set_particles(X @ E, c)
    tracker.output_filter.clear()


def cold_start(bench: BenchConfig, index: int, duration: float) -> BenchConfig:
    """The run of start ``index`` of ``startup_starts``: this long, no occlusion, seed + index."""
    return dataclasses.replace(
        bench,
        start_time=bench.startup_starts[index],
        duration=duration,
        occlusion_duration=0.0,
        seed=bench.seed + index,
    )


def roll_sweep(
    bench: BenchConfig,
    tcfg: TrackerConfig,
    mismatch: ToolMismatch | None = None,
    tool: str | None = None,
) -> dict[str, object]:
    """Cold starts at ``startup_starts``, each with the particles turned by every roll offset.

    Each run lasts ``roll_sweep_duration`` (no occlusion; run k of a start uses seed + start
    index). A run converged to a wrong hypothesis when its tip orientation error after
    ``startup_target`` exceeds ``wrong_hypothesis_rotation`` at some frame; it *output* one
    when that holds at a frame not lost (the tracker node publishes only those).
    """
    lost_col, bound_col = COLUMNS.index("lost"), COLUMNS.index("bound_violation")
    runs = []
    for i, start in enumerate(bench.startup_starts):
        run_cfg = cold_start(bench, i, bench.roll_sweep_duration)
        for offset in bench.roll_offsets:
            a, *_ = simulate(run_cfg, tcfg, None, mismatch, offset, tool)
            t, dr = a[:, 0], a[:, 2]
            after = t >= bench.startup_target
            shown = after & (a[:, lost_col] < 0.5)
            worst_shown = float(np.degrees(dr[shown].max())) if shown.any() else 0.0
            _, ok = converged_flags(bench, a)
            conv = settle_time(t, ok, 0.0, bench.converged_hold)
            runs.append(
                {
                    "start_s": start,
                    "roll_offset_deg": math.degrees(offset),
                    "seed": run_cfg.seed,
                    "max_rotation_error_after_target_deg": float(np.degrees(dr[after].max())),
                    "final_rotation_error_deg": float(np.degrees(dr[-1])),
                    "max_position_error_after_target_mm": float(a[after, 1].max() * 1e3),
                    "converged_position_and_orientation_after_s": None
                    if math.isnan(conv)
                    else conv,
                    "wrong_hypothesis": bool(dr[after].max() > bench.wrong_hypothesis_rotation),
                    "max_output_rotation_error_after_target_deg": worst_shown,
                    "wrong_hypothesis_output": bool(
                        worst_shown > math.degrees(bench.wrong_hypothesis_rotation)
                    ),
                    "lost_after_target": float(np.mean(a[after, lost_col] > 0.5)),
                    # frames output (not lost) with an estimate outside the lumped bound: must be 0
                    "implausible_output_frames": int(
                        np.sum((a[:, lost_col] < 0.5) & (a[:, bound_col] > 1.0))
                    ),
                }
            )
    worst = max(r["max_rotation_error_after_target_deg"] for r in runs)  # type: ignore[type-var]
    return {
        "starts_s": list(bench.startup_starts),
        "roll_offsets_deg": [math.degrees(x) for x in bench.roll_offsets],
        "run_s": bench.roll_sweep_duration,
        "target_s": bench.startup_target,
        "wrong_hypothesis_deg": math.degrees(bench.wrong_hypothesis_rotation),
        "runs": runs,
        "wrong_hypotheses": sum(bool(r["wrong_hypothesis"]) for r in runs),
        "wrong_hypotheses_output": sum(bool(r["wrong_hypothesis_output"]) for r in runs),
        "implausible_output_frames": sum(int(r["implausible_output_frames"]) for r in runs),
        "worst_output_rotation_error_after_target_deg": max(
            r["max_output_rotation_error_after_target_deg"]  # type: ignore[type-var]
            for r in runs
        ),
        "worst_rotation_error_after_target_deg": worst,
        "converged_within_target": sum(
            r["converged_position_and_orientation_after_s"] is not None
            and r["converged_position_and_orientation_after_s"] <= bench.startup_target  # type: ignore[operator]
            for r in runs
        ),
    }


def summarise(
    bench: BenchConfig,
    tcfg: TrackerConfig,
    a: FloatArray,
    t_render: float,
    t_track: float,
    c_track: float,
    quiet: bool = False,
) -> dict[str, object]:
    """Figures of a :func:`simulate` table."""
    kin = PsmKinematics.from_config()
    n_frames = len(a)
    e_out = bench.error_fraction * np.array(bench.e_max)
    t, dp, dr = a[:, 0], a[:, 1], a[:, 2]
    n_in = kin.n_in
    corr = a[:, 3 : 3 + n_in]
    jaw_err = a[:, 3 + n_in]
    lost = a[:, 4 + n_in] > 0.5
    occl = a[:, 6 + n_in] > 0.5
    ok_pos, ok = converged_flags(bench, a)
    t_occ_end = bench.occlusion_start + bench.occlusion_duration
    steady = (t >= STEADY_START_S) & ~occl
    if not steady.any():
        raise ConfigError(
            f"{BENCH_NODE}.duration",
            bench.duration,
            f"must leave frames after {STEADY_START_S:g} s outside the occlusion",
        )
    settled = steady & ~((t >= t_occ_end) & (t < t_occ_end + RECOVERY_S))
    figures: dict[str, object] = {
        "seed": bench.seed,
        "frames": n_frames,
        "duration_s": bench.duration,
        "particles": tcfg.particle_filter.num_particles,
        "out_of_view_error": e_out.tolist(),
        "in_view_error_rad": list(bench.in_view_error),
        "jaw_error_rad": bench.jaw_error,
        "detection_noise_px": bench.detection_noise_px,
        "tip_position_error_mm": {
            "median": float(np.median(dp[steady]) * 1e3),
            "p95": float(np.percentile(dp[steady], 95) * 1e3),
            "max": float(np.max(dp[steady]) * 1e3),
        },
        "tip_position_error_mm_without_recovery_second": {
            "median": float(np.median(dp[settled]) * 1e3),
            "p95": float(np.percentile(dp[settled], 95) * 1e3),
        }
        if settled.any()
        else None,
        "tip_orientation_error_deg": {
            "median": float(np.degrees(np.median(dr[steady]))),
            "p95": float(np.degrees(np.percentile(dr[steady], 95))),
        },
        "in_view_correction_error_deg": {
            "median": np.degrees(np.median(corr[steady], axis=0)).tolist(),
            "p95": np.degrees(np.percentile(corr[steady], 95, axis=0)).tolist(),
            "jaw_median": float(np.degrees(np.median(jaw_err[steady]))),
        },
        "converged_after_s": settle_time(t, ok_pos, 0.0, bench.converged_hold),
        "recovered_after_occlusion_s": settle_time(t, ok_pos, t_occ_end, bench.converged_hold),
        "converged_position_and_orientation_after_s": settle_time(
            t, ok, 0.0, bench.converged_hold
        ),
        "recovered_position_and_orientation_after_occlusion_s": settle_time(
            t, ok, t_occ_end, bench.converged_hold
        ),
        "convergence_criterion": (
            f"tip error < {bench.converged_position * 1e3:g} mm (and < "
            f"{math.degrees(bench.converged_orientation):.3g} deg for the *_and_orientation "
            f"figures) for {bench.converged_hold:g} s"
        ),
        "lost_during_occlusion": float(lost[occl].mean()) if occl.any() else None,
        "lost_outside_occlusion": float(lost[steady].mean()),
        "tracker_rate_hz": float((n_frames - 1) / t_track) if t_track > 0 else None,
        "tracker_ms_per_frame": float(t_track / (n_frames - 1) * 1e3),
        "tracker_cpu_rate_hz": float((n_frames - 1) / c_track) if c_track > 0 else None,
        "tracker_cpu_ms_per_frame": float(c_track / (n_frames - 1) * 1e3),
        "render_ms_per_stereo_frame": float(t_render / (n_frames - 1) * 1e3),
        "steady_state": (
            f"t >= {STEADY_START_S:g} s, occluded frames excluded (recovery second included)"
        ),
    }
    if not quiet:
        print(json.dumps(figures, indent=2))
    return figures


def startup_sweep(bench: BenchConfig, tcfg: TrackerConfig) -> dict[str, object]:
    """Cold starts at ``startup_starts`` along the trajectory, without occlusion.

    Each run lasts ``startup_duration``; a start that has not converged (position and
    orientation, the bench's criterion) by ``startup_duration - converged_hold`` counts as
    None (and the median is None when half of the starts or more are).
    """
    conv: list[float | None] = []
    conv_pos: list[float | None] = []
    reference_at_target: list[float] = []
    tracked_at_target: list[float] = []
    determined: list[float | None] = []
    for i in range(len(bench.startup_starts)):
        run_cfg = cold_start(bench, i, bench.startup_duration)
        a, *_ = simulate(run_cfg, tcfg)
        t = a[:, 0]
        ok_pos, ok = converged_flags(bench, a)
        for out, flags in ((conv, ok), (conv_pos, ok_pos)):
            c = settle_time(t, flags, 0.0, bench.converged_hold)
            out.append(None if math.isnan(c) else c)
        t_b, rms, _, tracked = startup_information(run_cfg, tcfg)
        k = min(int(np.searchsorted(t_b, bench.startup_target)), len(t_b) - 1)
        reference_at_target.append(math.degrees(float(rms[k])))
        tracked_at_target.append(math.degrees(float(tracked[k])))
        below = np.flatnonzero(rms < bench.information_fraction * bench.converged_orientation)
        determined.append(float(t_b[below[0]]) if below.size else None)
    known = np.array([c for c in conv if c is not None])
    # a start that never converged counts as later than every other one
    median = float(np.median([c if c is not None else math.inf for c in conv])) if conv else None
    return {
        "starts_s": list(bench.startup_starts),
        "run_s": bench.startup_duration,
        "seeds": [bench.seed + i for i in range(len(bench.startup_starts))],
        "converged_position_and_orientation_after_s": conv,
        "converged_position_after_s": conv_pos,
        "within_target": int(np.sum(known <= bench.startup_target)),
        "target_s": bench.startup_target,
        "median_s": median if median is not None and math.isfinite(median) else None,
        "not_converged": sum(c is None for c in conv),
        "information_reference": {
            "orientation_rms_at_target_deg": reference_at_target,
            "tracked_orientation_rms_at_target_deg": tracked_at_target,
            "corrections_determined_after_s": determined,
            "criterion": (
                "RMS tip-orientation error of the MAP in-view corrections from the features "
                "seen so far (lumped transform known; rcm_control.tracking.observability); "
                f"determined: below {bench.information_fraction:g} x the convergence threshold"
                "; tracked: the same with the lumped transform's error kept, a linearised "
                "Kalman filter with the tracker's random walk (FilteredReference)"
            ),
        },
    }


def startup_information(
    bench: BenchConfig, tcfg: TrackerConfig
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`~rcm_control.tracking.observability.information_curve` of a bench run's frames.

    The features' stds: the markers' ``detection_noise_px``, the ``information_*`` values. The
    tracked reference starts from ``information_lumped_sigma`` and the correction prior, and
    walks as the tracker's motion model without the drift model
    (:meth:`~rcm_control.tracking.motion.MotionModel.walk_stds`; the rotation about the base is taken as a
    rotation of link n_b, and the small out-of-view joint noise is left out).
    """
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml())
    tracker = LumpedErrorTracker(kin, cam, tcfg, T_c_bminus, np.random.default_rng(bench.seed))
    noise = FeatureNoise(
        max(bench.detection_noise_px, MIN_MARKER_STD_PX),
        bench.information_line_rho_px,
        bench.information_line_theta_rad,
        bench.information_outline_px,
    )
    e = reading_errors(bench, kin)
    c = np.concatenate((e[kin.n_out :], [bench.jaw_error]))
    frames: list[TrueFrame] = []
    walk: list[FloatArray | None] = []
    for k in range(round(bench.duration * bench.rate)):
        t = k / bench.rate
        q_true, jaw_true = true_joints(bench, bench.start_time + t)
        q_read, jaw_read = q_true - e, jaw_true - bench.jaw_error
        E = lumped_transform(kin, q_read, q_true, inverse(T_c_bminus) @ T_c_b)
        if frames:
            prev = frames[-1]
            dq = q_read[: kin.n_out] - prev.q_read[: kin.n_out]
            walk.append(state_walk_stds(*tracker.motion.walk_stds(t - prev.t, dq)))
        else:
            walk.append(None)
        frames.append(TrueFrame(t, E, c, q_read, jaw_read, q_true, jaw_true, T_c_b))
    s_0 = np.concatenate(
        (
            [bench.information_lumped_sigma[0]] * 3,
            [bench.information_lumped_sigma[1]] * 3,
            [tcfg.fit.correction_prior_sigma] * tracker.n_corr,
        )
    )
    info = CorrectionInformation(tracker, renderer, noise)
    return information_curve(info, frames, (s_0, walk))


_HEAD = (
    "position median [mm] | p95 [mm] | orientation median [deg] | p95 [deg] "
    "| pitch / yaw / jaw median [deg] | converged [s] | incl. orientation [s] "
    "| recovered incl. orientation [s] | CPU rate [Hz] |"
)


def _cells(f: dict[str, Any]) -> str:
    pos = f["tip_position_error_mm"]
    ori = f["tip_orientation_error_deg"]
    corr = f["in_view_correction_error_deg"]
    pitch, yaw = corr["median"]
    cells = [
        f"{pos['median']:.2f}",
        f"{pos['p95']:.2f}",
        f"{ori['median']:.2f}",
        f"{ori['p95']:.2f}",
        f"{pitch:.2f} / {yaw:.2f} / {corr['jaw_median']:.2f}",
        f"{f['converged_after_s']:.2f}",
        f"{f['converged_position_and_orientation_after_s']:.2f}",
        f"{f['recovered_position_and_orientation_after_occlusion_s']:.2f}",
        f"{f['tracker_cpu_rate_hz']:.1f}",
    ]
    return " | ".join(cells) + " |"


def _runs(json_path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``(settings, runs)`` of a ``--seeds`` JSON or of one run's JSON."""
    data = json.loads(Path(json_path).read_text())
    if "runs" in data:
        return data.get("settings", {}), data["runs"]
    return data.get("settings", {}), [data]


def seed_table(json_path: str | Path) -> str:
    """Markdown table of a ``--seeds`` JSON (or of one run's JSON): one row per seed."""
    _, runs = _runs(json_path)
    head = "| seed | " + _HEAD
    rule = "|" + "---|" * 10
    return "\n".join([head, rule, *(f"| {f['seed']} | " + _cells(f) for f in runs)])


def options_table(json_paths: list[Path]) -> str:
    """Markdown table, one row per ``--seeds`` JSON: its ``--set`` settings and first run."""
    head = "| setting (seed 1) | " + _HEAD
    rule = "|" + "---|" * 10
    rows = []
    for path in json_paths:
        settings, runs = _runs(path)
        label = ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in settings.items()) or "defaults"
        rows.append(f"| {label} | " + _cells(runs[0]))
    return "\n".join([head, rule, *rows])


#: File stems of the bench at lower frame rates (``--bench-set rate=...``).
RATE_RUNS = ("rate_10hz", "rate_6hz", "rate_5hz")


def rate_table(json_paths: list[Path]) -> str:
    """Markdown table, one row per seed of each ``--seeds`` JSON; the rate is its frames / duration."""
    head = "| frame rate [Hz], seed | " + _HEAD
    rule = "|" + "---|" * 10
    rows = []
    for path in json_paths:
        _, runs = _runs(path)
        rows += [f"| {f['frames'] / f['duration_s']:g}, {f['seed']} | " + _cells(f) for f in runs]
    return "\n".join([head, rule, *rows])


#: The model-mismatch runs beside ``mismatch_before.json``: file stem and row label.
MISMATCH_RUNS = (
    ("mismatch_nominal", "no mismatch: the drawn tool is the tool file"),
    ("mismatch_before", "mismatched tool, tracker on the tool file"),
    ("mismatch_calibrated", "mismatched tool, tracker on the tool fitted by tool_calibration"),
)


def mismatch_table(before_path: str | Path) -> str:
    """Markdown table of the ``--mismatch --roll-sweep`` JSON files beside ``before_path``."""
    head = (
        "| tracker | position median [mm] | p95 [mm] | orientation median [deg] | p95 [deg] "
        "| lost [%] | sweep: wrong hypothesis after 1 s | of which half-turn starts "
        "| worst orientation after 1 s [deg] | wrong hypothesis output (not lost) "
        "| worst output orientation [deg] | CPU rate [Hz] |"
    )
    rows = [head, "|" + "---|" * 12]
    for stem, label in MISMATCH_RUNS:
        path = Path(before_path).parent / f"{stem}.json"
        if not path.is_file():
            continue
        f = json.loads(path.read_text())
        pos, ori, sweep = (
            f["tip_position_error_mm"],
            f["tip_orientation_error_deg"],
            f.get("roll_sweep"),
        )
        if sweep:
            half = [r for r in sweep["runs"] if abs(r["roll_offset_deg"] - 180.0) < 1.0]
            wrong = f"{sweep['wrong_hypotheses']} / {len(sweep['runs'])}"
            half_s = f"{sum(r['wrong_hypothesis'] for r in half)} / {len(half)}"
            worst = f"{sweep['worst_rotation_error_after_target_deg']:.1f}"
            shown = f"{sweep['wrong_hypotheses_output']} / {len(sweep['runs'])}"
            worst_shown = f"{sweep['worst_output_rotation_error_after_target_deg']:.1f}"
        else:
            wrong = half_s = worst = shown = worst_shown = "-"
        cells = [
            label,
            f"{pos['median']:.2f}",
            f"{pos['p95']:.2f}",
            f"{ori['median']:.2f}",
            f"{ori['p95']:.2f}",
            f"{100.0 * f['lost_outside_occlusion']:.1f}",
            wrong,
            half_s,
            worst,
            shown,
            worst_shown,
            f"{f['tracker_cpu_rate_hz']:.1f}",
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=Path("tracker_bench.json"), help="output JSON")
    ap.add_argument("--png", type=Path, default=Path("tracker_overlay.png"), help="output PNG")
    ap.add_argument("--duration", type=float, default=None, help="override the duration [s]")
    ap.add_argument("--particles", type=int, default=None, help="override num_particles")
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="run each sequence this many times: the CPU rate is their median (the spread and "
        "the load average go into the JSON)",
    )
    ap.add_argument(
        "--seed",
        type=int,
        default=None,
        help="override the seed (renderer seed, tracker seed + 1)",
    )
    ap.add_argument(
        "--static-check",
        action="store_true",
        help="also run the sequence with yaw, pitch and insertion held still (roll and wrist "
        "still move): separates the lumped transform's drift from the measurement noise",
    )
    ap.add_argument(
        "--startup-sweep",
        action="store_true",
        help="also time cold starts from the startup_starts of config/tracker.yaml",
    )
    ap.add_argument(
        "--mismatch",
        action="store_true",
        help="draw the tool of rcm_tracker_mismatch in config/tracker.yaml, not the model's",
    )
    ap.add_argument(
        "--roll-sweep",
        action="store_true",
        help="also the cold starts of startup_starts with the particles turned by roll_offsets",
    )
    ap.add_argument(
        "--tool",
        default=None,
        help="the tracker's tool file (name under config/tool or a path; the renderer keeps "
        "the configured one): e.g. one fitted by rcm_control.tracking.tool_calibration",
    )
    ap.add_argument(
        "--bench-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a rcm_tracker_bench value (YAML), e.g. startup_starts=[0.0,8.0]",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="GROUP.KEY=VALUE",
        help="override a tracker setting (YAML value), e.g. output_filter.enabled=false",
    )
    ap.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="instead: run these seeds one after another and write --seeds-json",
    )
    ap.add_argument(
        "--seeds-json",
        type=Path,
        default=Path("tracker_bench_seeds.json"),
        help="JSON of the --seeds runs (read by rcm-bench-tables)",
    )
    args = ap.parse_args(argv)
    try:
        return _run_cli(args)
    except ConfigError as err:
        print(f"rcm-bench-tracker: {err}", file=sys.stderr)
        return 2


def _setting(text: str) -> tuple[str, object]:
    """``GROUP.KEY=VALUE`` as ``("GROUP.KEY", value)``, the value parsed as YAML.

    Raises:
        ConfigError: no ``=`` or no group.
    """
    key, sep, value = text.partition("=")
    if not sep or "." not in key:
        raise ConfigError("--set", text, "must be GROUP.KEY=VALUE")
    return key.strip(), yaml.safe_load(value)


def _run_cli(args: argparse.Namespace) -> int:
    if args.repeat < 1:
        raise ConfigError("--repeat", args.repeat, "must be >= 1")
    bench = BenchConfig.from_yaml()
    if args.duration is not None:
        bench = dataclasses.replace(bench, duration=args.duration)
    if args.seed is not None:
        bench = dataclasses.replace(bench, seed=args.seed)
    for text in args.bench_set:
        key, sep, value = text.partition("=")
        if not sep:
            raise ConfigError("--bench-set", text, "must be KEY=VALUE")
        values = {**dataclasses.asdict(bench), key.strip(): yaml.safe_load(value)}
        bench = from_mapping(BenchConfig, values, BENCH_NODE)
    tcfg = TrackerConfig.from_yaml()
    if args.particles is not None:
        tcfg = tcfg.replace(particle_filter__num_particles=args.particles)
    settings = dict(_setting(text) for text in args.set)
    if settings:
        tcfg = tcfg.replace(**{k.replace(".", "__", 1): v for k, v in settings.items()})
    if args.seeds is not None:
        runs = [
            run(dataclasses.replace(bench, seed=seed), tcfg, None, quiet=True, repeat=args.repeat)
            for seed in args.seeds
        ]
        out = {"settings": settings, "runs": runs}
        args.seeds_json.write_text(json.dumps(out, indent=2) + "\n")
        print(seed_table(args.seeds_json))
        return 0
    mismatch = ToolMismatch.from_yaml() if args.mismatch else None
    figures = run(bench, tcfg, args.png, repeat=args.repeat, mismatch=mismatch, tool=args.tool)
    figures["tracker_tool"] = args.tool
    figures["settings"] = settings
    figures["bench_settings"] = list(args.bench_set)
    figures["mismatch"] = None if mismatch is None else dataclasses.asdict(mismatch)
    if args.static_check:
        amp = np.array(bench.q_amplitude)
        amp[:3] = 0.0  # yaw, pitch, insertion
        still = dataclasses.replace(bench, q_amplitude=tuple(amp.tolist()))
        figures["static_out_of_view_joints"] = run(still, tcfg, None, quiet=True)
    if args.startup_sweep:
        sweep = startup_sweep(bench, tcfg)
        figures["startup_sweep"] = sweep
        median = "none" if sweep["median_s"] is None else f"{sweep['median_s']:.2f} s"
        print(
            f"start-up sweep: {sweep['within_target']} of {len(bench.startup_starts)} starts "
            f"converged within {bench.startup_target:g} s, median {median}, "
            f"{sweep['not_converged']} not within {bench.startup_duration:g} s"
        )
    if args.roll_sweep:
        rolls = roll_sweep(bench, tcfg, mismatch, args.tool)
        figures["roll_sweep"] = rolls
        print(
            f"roll sweep: {rolls['wrong_hypotheses']} of {len(rolls['runs'])} runs on a wrong "  # type: ignore[arg-type]
            f"hypothesis after {bench.startup_target:g} s, worst rotation error "
            f"{rolls['worst_rotation_error_after_target_deg']:.1f} deg; output (not lost): "
            f"{rolls['wrong_hypotheses_output']} runs, worst "
            f"{rolls['worst_output_rotation_error_after_target_deg']:.1f} deg; "
            f"{rolls['implausible_output_frames']} frames output outside the lumped bound"
        )
    args.json.write_text(json.dumps(figures, indent=2) + "\n")
    runs = " ".join(f"{r:.1f}" for r in figures["tracker_cpu_rate_hz_runs"])  # type: ignore[attr-defined]
    print(
        f"tracker rate: {figures['tracker_rate_hz']:.1f} Hz wall clock, "
        f"{figures['tracker_cpu_rate_hz']:.1f} Hz of CPU time (one thread; runs {runs}), "
        f"{tcfg.particle_filter.num_particles} particles, load average "
        f"{figures['load_average_1min'][0]:.1f} -> {figures['load_average_1min'][1]:.1f}"  # type: ignore[index]
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
