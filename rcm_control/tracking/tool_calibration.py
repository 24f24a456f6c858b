r"""Tool calibration: the marker positions and the shaft radius from a recording (bundle adjustment).

A user's painted markers are never where the tool file puts them. From a short recording of
the tool moving in view (per frame: the detected markers and shaft lines of both eyes, the
joint and jaw readings, and the tracker's estimate as the start), one robust least-squares
problem (``scipy.optimize.least_squares``, Huber loss) refines

- per frame the link-n_b body twist ``xi_f`` (6) about the tracker's ``E_f`` and the in-view
  corrections ``c_f`` (prior ``N(c_tracker, correction_sigma^2)``),
- for the tool every marker's position in its link frame (prior ``N(file, marker_sigma^2)``:
  it fixes the gauge the poses leave free) and the shaft radius (prior ``radius_sigma``),

on the stereo reprojection error of the markers (associated once, at the start, within
``gate``) and the shaft lines' ``(rho, theta)`` (stds ``line_rho_px``, ``line_theta_rad``). The
in-view chain is :class:`~rcm_control.tracking.model.ToolModel`'s (checked against Pinocchio in
test_render). :func:`write_tool_yaml` writes the fitted tool as a copy of the tool file.

``python -m rcm_control.tracking.tool_calibration`` records with the bench's renderer (with
``--mismatch`` the tool of ``rcm_tracker_mismatch``), fits, writes ``--out`` and prints the
residuals before and after.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import from_mapping, load_yaml, param, resolve
from rcm_control.exceptions import ConfigError, InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.tracking.association import gated_assignment
from rcm_control.tracking.features import Observation
from rcm_control.tracking.likelihood import wrap_angle
from rcm_control.tracking.projection import ToolProjection, perturb, shaft_lines
from rcm_control.tracking.tracker import LumpedErrorTracker

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
#: Node section of ``config/tracker.yaml``.
CALIBRATION_NODE = "rcm_tool_calibration"


@dataclass(frozen=True)
class CalibrationConfig:
    """The bundle adjustment (section ``rcm_tool_calibration`` of ``config/tracker.yaml``)."""

    gate: float = param("[px] marker association gate at the start", 0.1, 100.0)
    huber: float = param("[-] Huber threshold of the whitened residuals", 0.01, 100.0)
    marker_px: float = param("[px] std of a marker coordinate", 0.01, 100.0)
    line_rho_px: float = param("[px] std of a shaft line's offset", 0.01, 100.0)
    line_theta_rad: float = param("[rad] std of a shaft line's angle", 1e-5, 1.0)
    line_gate_px: float = param("[px] shaft line association gate (offset)", 0.1, 1000.0)
    marker_sigma: float = param("[m] prior std of a marker position about the file", 1e-6, 0.1)
    radius_sigma: float = param("[m] prior std of the shaft radius about the file", 1e-6, 0.1)
    correction_sigma: float = param(
        "[rad] prior std of the corrections about the tracker's", 1e-4, 1.0
    )
    max_nfev: int = param("[-] most function evaluations of the solver", 1, 100000)
    frames: int = param("[-] frames of the recording (CLI)", 2, 10000)
    frame_step: int = param("[-] bench frames between two recorded ones (CLI)", 1, 1000)
    warmup: float = param("[s] bench time before the first recorded frame (CLI)", 0.0, 1000.0)
    start_time: float = param("[s] the recording starts at this bench time (CLI)", 0.0, 1e4)

    @classmethod
    def from_yaml(cls, path: str = "tracker") -> CalibrationConfig:
        """Load the ``rcm_tool_calibration`` section."""
        return from_mapping(cls, load_yaml(path, node=CALIBRATION_NODE), CALIBRATION_NODE)


@dataclass(frozen=True)
class Recording:
    """Frames for the calibration: features, readings and the tracker's estimates.

    Attributes:
        observations: per frame the detected features (markers and lines of both eyes).
        q: (F, n) joint readings. jaw: (F,) jaw readings [rad].
        E: (F, 4, 4) the tracker's lumped transforms. c: (F, n_in + 1) its corrections.
    """

    observations: tuple[Observation, ...]
    q: FloatArray
    jaw: FloatArray
    E: FloatArray
    c: FloatArray

    def __post_init__(self) -> None:
        F = len(self.observations)
        if F == 0 or not (len(self.q) == len(self.jaw) == len(self.E) == len(self.c) == F):
            raise InputError(f"recording: {F} observations but {len(self.q)} readings/estimates")


@dataclass(frozen=True)
class CalibrationResult:
    """The fitted tool and the fit's figures.

    Attributes:
        markers: (M, 3) fitted marker positions in their link frames [m].
        shaft_radius: fitted shaft radius [m].
        rms_before_px, rms_after_px: RMS marker reprojection error [px] at the start and the end.
        line_rms_before_px, line_rms_after_px: RMS shaft-line offset error [px].
        pairs: marker-detection pairs used. E: (F, 4, 4) and c: the refined per-frame states.
    """

    markers: FloatArray
    shaft_radius: float
    rms_before_px: float
    rms_after_px: float
    line_rms_before_px: float
    line_rms_after_px: float
    pairs: int
    E: FloatArray
    c: FloatArray


class _Problem:
    """The residuals of the bundle adjustment (the parameters in one vector)."""

    def __init__(
        self,
        projection: ToolProjection,
        rec: Recording,
        cfg: CalibrationConfig,
    ) -> None:
        self.proj, self.rec, self.cfg = projection, rec, cfg
        kin, model = projection.kin, projection.model
        self.kin, self.model = kin, model
        self.F, self.M = len(rec.observations), model.n_markers
        self.n_corr = kin.n_in + 1
        self.A = np.array([kin.nb_pose(q) for q in rec.q])  # (F, 4, 4)
        self.p0 = model.marker_positions.copy()
        self.R0 = model.shaft_radius
        self._associate()

    # ------------------------------------------------------------------ parameters
    def split(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """``(xi (F, 6), c (F, n_corr), markers (M, 3), radius)`` of a parameter vector."""
        F, M, k = self.F, self.M, self.n_corr
        xi = x[: 6 * F].reshape(F, 6)
        c = x[6 * F : (6 + k) * F].reshape(F, k)
        p = x[(6 + k) * F : (6 + k) * F + 3 * M].reshape(M, 3)
        return xi, c, p, float(x[-1])

    def x0(self) -> FloatArray:
        return np.concatenate(
            (np.zeros(6 * self.F), self.rec.c.ravel(), self.p0.ravel(), [self.R0])
        )

    def states(self, xi: FloatArray, c: FloatArray) -> tuple[FloatArray, dict[int, FloatArray]]:
        """``(T_c_nb (F, 4, 4), in-view frames)`` of the frames' states."""
        E = np.array(
            [perturb(self.rec.E[f][None], self.A[f], xi[f][None])[0] for f in range(self.F)]
        )
        T_c_nb = self.proj.T_c_bminus @ E @ self.A
        q_in = self.rec.q[:, self.kin.n_out :] + c[:, : self.kin.n_in]
        return T_c_nb, self.model.in_view_frames(q_in, self.rec.jaw + c[:, -1])

    # ------------------------------------------------------------------ association
    def _associate(self) -> None:
        """Marker pairs ``(frame, eye, marker, detection)`` and line pairs, at the start."""
        proj, cam, cfg = self.proj, self.proj.cam, self.cfg
        f_i, e_i, m_i, uv = [], [], [], []
        lf, le, lk, lines = [], [], [], []
        for f, obs in enumerate(self.rec.observations):
            view = proj.view(
                self.rec.E[f][None], self.rec.c[f][None], self.rec.q[f], float(self.rec.jaw[f])
            )
            for e, (offset, dets, det_lines, _edges) in enumerate(obs.per_eye(cam.baseline)):
                pred, vis, _ = proj.visible(view, offset)
                if len(dets):
                    d = np.linalg.norm(pred[0][:, None] - dets[None], axis=2)
                    d[~vis[0]] = np.inf
                    _cost, col = gated_assignment(d[None], cfg.gate)
                    for m in np.flatnonzero(col[0] >= 0):
                        f_i.append(f), e_i.append(e), m_i.append(m), uv.append(dets[col[0, m]])
                pl, ok = shaft_lines(view.T_c_nb, self.R0, cam, offset)
                if ok[0] and len(det_lines):
                    for k in range(2):
                        d_rho = np.abs(det_lines[:, 0] - pl[0, k, 0])
                        d_th = np.abs(wrap_angle(det_lines[:, 1] - pl[0, k, 1]))
                        j = int(np.argmin(d_rho + d_th * cfg.line_rho_px / cfg.line_theta_rad))
                        if d_rho[j] < cfg.line_gate_px:
                            lf.append(f), le.append(e), lk.append(k), lines.append(det_lines[j])
        if not f_i:
            raise InputError("recording: no marker within the gate of the tracker's estimates")
        self.f_i, self.e_i = np.array(f_i), np.array(e_i)
        self.m_i, self.uv = np.array(m_i), np.array(uv)
        self.off = np.array([0.0, cam.baseline])[self.e_i]
        self.lf, self.le, self.lk = np.array(lf, int), np.array(le, int), np.array(lk, int)
        self.lines = np.array(lines).reshape(-1, 2)
        links = sorted({int(x) for x in self.model.marker_links})
        self._link_row = {link: r for r, link in enumerate(links)}
        self.links = links

    # ------------------------------------------------------------------ residuals
    def marker_pixels(self, x: FloatArray) -> FloatArray:
        """(P, 2) predicted pixels of the marker pairs."""
        xi, c, p, _R = self.split(x)
        T_c_nb, frames = self.states(xi, c)
        stack = np.stack([frames[link] for link in self.links])  # (L, F, 4, 4)
        rows = np.array([self._link_row[int(self.model.marker_links[m])] for m in self.m_i])
        T = T_c_nb[self.f_i] @ stack[rows, self.f_i]
        P = np.einsum("pij,pj->pi", T[:, :3, :3], p[self.m_i]) + T[:, :3, 3]
        cam = self.proj.cam
        return np.column_stack(
            (cam.fx * (P[:, 0] - self.off) / P[:, 2] + cam.cx, cam.fy * P[:, 1] / P[:, 2] + cam.cy)
        )

    def line_errors(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(L,) offset [px] and angle [rad] errors of the line pairs."""
        xi, c, _p, R = self.split(x)
        T_c_nb, _ = self.states(xi, c)
        cam = self.proj.cam
        pred = np.zeros((len(self.lf), 2))
        for e, offset in enumerate((0.0, cam.baseline)):
            sel = self.le == e
            if sel.any():
                pl, _ = shaft_lines(T_c_nb[self.lf[sel]], R, cam, offset)
                pred[sel] = pl[np.arange(int(sel.sum())), self.lk[sel]]
        return pred[:, 0] - self.lines[:, 0], wrap_angle(pred[:, 1] - self.lines[:, 1])

    def residuals(self, x: FloatArray) -> FloatArray:
        cfg = self.cfg
        _xi, c, p, R = self.split(x)
        r_m = (self.marker_pixels(x) - self.uv).ravel() / cfg.marker_px
        d_rho, d_th = self.line_errors(x)
        return np.concatenate(
            (
                r_m,
                d_rho / cfg.line_rho_px,
                d_th / cfg.line_theta_rad,
                ((c - self.rec.c) / cfg.correction_sigma).ravel(),
                ((p - self.p0) / cfg.marker_sigma).ravel(),
                [(R - self.R0) / cfg.radius_sigma],
            )
        )

    def sparsity(self) -> lil_matrix:
        """Which residuals depend on which parameters (frames are independent)."""
        F, M, k = self.F, self.M, self.n_corr
        n_x = (6 + k) * F + 3 * M + 1
        n_m, n_l = 2 * len(self.f_i), len(self.lf)
        S = lil_matrix((n_m + 2 * n_l + k * F + 3 * M + 1, n_x), dtype=int)
        glob = (6 + k) * F
        for i, (f, m) in enumerate(zip(self.f_i, self.m_i, strict=True)):
            for r in (2 * i, 2 * i + 1):
                S[r, 6 * f : 6 * f + 6] = 1
                S[r, 6 * F + k * f : 6 * F + k * f + k] = 1
                S[r, glob + 3 * m : glob + 3 * m + 3] = 1
        for j, f in enumerate(self.lf):
            for r in (n_m + j, n_m + n_l + j):
                S[r, 6 * f : 6 * f + 6] = 1
                S[r, n_x - 1] = 1
        base = n_m + 2 * n_l
        for i in range(k * F):
            S[base + i, 6 * F + i] = 1
        for i in range(3 * M):
            S[base + k * F + i, glob + i] = 1
        S[base + k * F + 3 * M, n_x - 1] = 1
        return S

    def rms(self, x: FloatArray) -> tuple[float, float]:
        """RMS marker reprojection error and RMS line offset error [px]."""
        d = np.linalg.norm(self.marker_pixels(x) - self.uv, axis=1)
        d_rho, _ = self.line_errors(x)
        line = math.sqrt(float(np.mean(d_rho**2))) if len(d_rho) else math.nan
        return math.sqrt(float(np.mean(d**2))), line


def calibrate(
    projection: ToolProjection, rec: Recording, cfg: CalibrationConfig
) -> CalibrationResult:
    """The bundle adjustment of the module doc over a recording."""
    prob = _Problem(projection, rec, cfg)
    x0 = prob.x0()
    before = prob.rms(x0)
    sol = least_squares(
        prob.residuals,
        x0,
        jac_sparsity=prob.sparsity(),
        loss="huber",
        f_scale=cfg.huber,
        x_scale="jac",
        max_nfev=cfg.max_nfev,
    )
    after = prob.rms(sol.x)
    xi, c, p, R = prob.split(sol.x)
    E = np.array([perturb(rec.E[f][None], prob.A[f], xi[f][None])[0] for f in range(prob.F)])
    return CalibrationResult(p, R, before[0], after[0], before[1], after[1], len(prob.f_i), E, c)


def fitted_kinematics(kin: PsmKinematics, result: CalibrationResult) -> PsmKinematics:
    """``kin`` with the fitted markers and shaft radius."""
    return kin.with_tool(result.markers, result.shaft_radius)


def write_tool_yaml(source: Path, result: CalibrationResult, out: Path) -> None:
    """Write the tool file ``source`` with the fitted markers and shaft radius to ``out``."""
    data = yaml.safe_load(Path(source).read_text())
    markers = data.get("markers") or []
    if len(markers) != len(result.markers):
        raise ConfigError(f"{source}.markers", len(markers), f"expected {len(result.markers)}")
    for m, p in zip(markers, result.markers, strict=True):
        m["position"] = [round(float(v), 7) for v in p]
    data["shaft"]["radius"] = round(float(result.shaft_radius), 7)
    head = (
        f"# {data.get('name', '')}: markers and shaft radius fitted by rcm_control.tracking."
        f"tool_calibration\n# (marker RMS {result.rms_before_px:.3f} -> {result.rms_after_px:.3f} px"
        f" over {result.pairs} pairs); everything else as {Path(source).name}.\n"
    )
    out.write_text(head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))


def record(
    tracker: LumpedErrorTracker,
    frames: list[tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8], FloatArray, float, float]],
    keep: list[bool],
) -> Recording:
    """Run ``tracker`` over ``(left, right, q_read, jaw_read, t)`` frames; keep the marked ones.

    Frames where the tracker is lost are left out.
    """
    obs, qs, jaws, Es, cs = [], [], [], [], []
    for (left, right, q, jaw, t), k in zip(frames, keep, strict=True):
        o = tracker.observe(left, right)
        out = tracker.update(o, tracker.kin.check_q(q), float(jaw), float(t))
        if k and not out.lost:
            obs.append(o)
            qs.append(np.array(q, dtype=np.float64))
            jaws.append(float(jaw))
            Es.append(out.estimate.T_bminus_bplus)
            cs.append(
                np.concatenate((out.estimate.in_view_correction, [out.estimate.jaw_correction]))
            )
    return Recording(tuple(obs), np.array(qs), np.array(jaws), np.array(Es), np.array(cs))


def bench_recording(
    cfg: CalibrationConfig, mismatch: bool, seed: int
) -> tuple[Recording, ToolProjection]:
    """A recording of the bench sequence (``rcm_tracker_bench``), optionally mismatched."""
    from rcm_control.bench.tracker import BenchConfig, reading_errors, true_joints
    from rcm_control.tracking.config import TrackerConfig
    from rcm_control.tracking.render import RenderConfig, StereoRenderer, ToolMismatch

    bench = BenchConfig.from_yaml()
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    rcfg = dataclasses.replace(RenderConfig.from_yaml(), marker_jitter_px=bench.detection_noise_px)
    renderer = StereoRenderer(kin, cam, rcfg, ToolMismatch.from_yaml() if mismatch else None)
    tracker = LumpedErrorTracker(
        kin, cam, TrackerConfig.from_yaml(), T_c_bminus, np.random.default_rng(seed + 1)
    )
    rng = np.random.default_rng(seed)
    e = reading_errors(bench, kin)
    n = round(cfg.warmup * bench.rate) + cfg.frames * cfg.frame_step
    frames, keep = [], []
    for k in range(n):
        t = k / bench.rate
        q_true, jaw_true = true_joints(bench, cfg.start_time + t)
        left, right = renderer.render(q_true, jaw_true, T_c_b, rng)
        frames.append((left, right, q_true - e, jaw_true - bench.jaw_error, t))
        keep.append(t >= cfg.warmup and (k - round(cfg.warmup * bench.rate)) % cfg.frame_step == 0)
    return record(tracker, frames, keep), tracker.projection


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mismatch", action="store_true", help="record the mismatched tool")
    ap.add_argument("--seed", type=int, default=1, help="renderer seed (tracker seed + 1)")
    ap.add_argument("--out", type=Path, default=Path("tool_fitted.yaml"), help="fitted tool YAML")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args(argv)
    try:
        cfg = CalibrationConfig.from_yaml()
        rec, proj = bench_recording(cfg, args.mismatch, args.seed)
        res = calibrate(proj, rec, cfg)
        tool = load_yaml("kinematics")["tool"]
        write_tool_yaml(resolve(tool, "tool"), res, args.out)
    except (ConfigError, InputError) as err:
        print(f"tool_calibration: {err}", file=sys.stderr)
        return 2
    figures = {
        "frames": len(rec.observations),
        "pairs": res.pairs,
        "marker_rms_px": [res.rms_before_px, res.rms_after_px],
        "line_rms_px": [res.line_rms_before_px, res.line_rms_after_px],
        "shaft_radius_m": [proj.model.shaft_radius, res.shaft_radius],
        "out": str(args.out),
    }
    print(json.dumps(figures, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
