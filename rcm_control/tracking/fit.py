"""Robust Gauss-Newton fit of one state to a frame's features, with a typed options object.

An addition to reference/tracking.md 1.7: Richter initialises by scoring hypotheses with the
likelihood only; here a fit on the stereo reprojection error refines the initial hypotheses,
gives the sensor reset its centre, and is the output filter's update. Nine parameters: a body
twist of link n_b and the corrections. Residuals:

- markers [px], associated by a gated Hungarian assignment whose gate follows
  :attr:`FitOptions.gates` (one per iteration);
- shaft lines ``(d rho, d theta gamma_theta / gamma_rho) gamma_rho / gamma``: their weight
  relative to the markers is the likelihood's;
- optionally (:class:`OutlineTerm`) the offset [px] of each uncovered jaw-outline point along its
  outward image normal to the nearest metal-to-background crossing
  (:meth:`~rcm_control.tracking.silhouette.EdgeMap.boundary_offset`).

Huber weights on every 2-D residual and outline point; analytic Jacobians
(:meth:`Fitter.predict`: the chain rule through the in-view kinematics, the projection, the
jaw contours and the shaft's contour lines; touching discs merged as in the likelihood are
differentiated through their merge by a step along those derivatives; checked against
central differences in ``test/core/test_tracker_speed.py``); Marquardt damping. The prior is
either on the corrections alone (:class:`CorrectionPrior`, the reset and the
initialisation) or a Gaussian on the whole state about the start (:class:`StatePrior`, the
output filter's prediction).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.linalg import exp6, inverse, log6, skew_batch
from rcm_control.tracking.association import gated_assignment
from rcm_control.tracking.config import FitConfig, LikelihoodConfig
from rcm_control.tracking.features import Observation
from rcm_control.tracking.likelihood import line_gate, wrap_angle
from rcm_control.tracking.projection import (
    ToolProjection,
    View,
    pixel_jacobian,
    shaft_lines_jacobian,
)
from rcm_control.tracking.silhouette import JAW_RADIUS, covered_outline, jaw_outline

FloatArray = npt.NDArray[np.float64]

#: Step [m, rad] along the analytic derivatives through the merge of touching discs.
_MERGE_STEP = 1e-6
#: Marquardt damping (relative to the diagonal of J^T J).
_GN_DAMPING = 1e-3
#: Ridge of the normal equations (relative to trace(J^T J)).
_GN_RIDGE = 1e-12
#: Fewest matched markers for a step.
_GN_MIN_POINTS = 4
#: An outline point this close [px] to its jaw axis's image has no normal (it is dropped).
_MIN_NORMAL_PX = 1e-9


def _moved_px(preds: list[EyePrediction], dx: FloatArray) -> float:
    """Largest move [px] of a predicted marker, outline point or line offset under a step dx (9,)."""
    moved = 0.0
    for p in preds:
        for J in (
            p.J_uv[p.vis],
            p.J_outline,
            p.J_lines[..., 0:1, :] if p.lines is not None else None,
        ):
            if J is not None and J.size:
                moved = max(moved, float(np.abs(J @ dx).max()))
    return moved


@dataclass(frozen=True)
class CorrectionPrior:
    """Corrections ~ N(centre, sigma^2 I); the lumped transform is free."""

    centre: FloatArray
    sigma: float


@dataclass(frozen=True)
class StatePrior:
    """The state ~ N(start, information^-1): link-n_b twist from the start, then the corrections."""

    information: FloatArray


@dataclass(frozen=True)
class OutlineTerm:
    """Jaw-outline residuals: weight per px relative to a marker coordinate, covered test, search."""

    weight: float
    cover_margin: float
    search_step: float


@dataclass(frozen=True)
class FitOptions:
    """One fit: association gates [px] (one per iteration), Huber threshold [px], prior, outlines.

    ``pixel_sigma`` [px] divides every residual (the unit of the :class:`StatePrior`).
    """

    gates: FloatArray
    huber: float
    prior: CorrectionPrior | StatePrior
    pixel_sigma: float = 1.0
    outline: OutlineTerm | None = None


@dataclass(frozen=True)
class EyePrediction:
    """What one state shows one eye, with the derivatives by the state (9 = twist, corrections).

    Attributes:
        uv: (M, 2) expected marker pixels (touching discs merged), ``vis`` (M,) the mask.
        J_uv: (M, 2, 9) their derivatives [px per m or rad].
        lines: (2, 2) shaft contour lines ``(rho, theta)``, None when the eye is inside the shaft;
            ``J_lines`` (2, 2, 9).
        outline: (Q, 2) jaw-outline pixels (both jaws), None without an outline term;
            ``keep`` (Q,) not covered by another part; ``J_outline`` (Q, 2, 9); ``normal``
            (Q, 2) unit image normals (away from each jaw's axis).
    """

    uv: FloatArray
    vis: npt.NDArray[np.bool_]
    J_uv: FloatArray
    lines: FloatArray | None
    J_lines: FloatArray
    outline: FloatArray | None = None
    keep: npt.NDArray[np.bool_] | None = None
    J_outline: FloatArray | None = None
    normal: FloatArray | None = None


@dataclass(frozen=True)
class FitResult:
    """The fitted state, and the information (9, 9) of the last step (None: no step taken)."""

    E: FloatArray
    c: FloatArray
    information: FloatArray | None


class Fitter:
    """The Gauss-Newton fit (see the module doc).

    Args:
        projection: the tool model seen by the cameras.
        likelihood: the line weights and gates (the fit weighs features as the likelihood does).
        cfg: the fit's gate, Huber threshold, correction prior, marker visibility threshold.
    """

    def __init__(
        self, projection: ToolProjection, likelihood: LikelihoodConfig, cfg: FitConfig
    ) -> None:
        self.projection, self.lik, self.cfg = projection, likelihood, cfg
        self.n_corr = projection.kin.n_in + 1
        #: The outline every linearisation computes when the frame has jaw edges (the output
        #: filter's), so that the fits of one frame can share a linearisation.
        self.shared_outline: OutlineTerm | None = None
        # the last linearisation: (q, jaw), its state (E, c), its predictions, their outline,
        # the frame whose detections decided its merges
        self._lin: (
            tuple[
                bytes,
                float,
                FloatArray,
                FloatArray,
                list[EyePrediction],
                OutlineTerm | None,
                Observation,
            ]
            | None
        ) = None

    def gate_schedule(self, iterations: int) -> FloatArray:
        """Gates (iterations,) [px] shrinking from the likelihood's ``point_gate`` to ``gate``."""
        g0 = self.lik.point_gate
        return np.geomspace(g0, min(self.cfg.gate, g0), iterations)

    def refinement(self, iterations: int, centre: FloatArray | None = None) -> FitOptions:
        """Options of a refinement: shrinking gates, ``huber``, the correction prior at ``centre``."""
        c0 = np.zeros(self.n_corr) if centre is None else centre
        return FitOptions(
            self.gate_schedule(iterations),
            self.cfg.huber,
            CorrectionPrior(c0, self.cfg.correction_prior_sigma),
        )

    def predict(
        self,
        E: FloatArray,
        c: FloatArray,
        q: FloatArray,
        jaw: float,
        outline: OutlineTerm | None = None,
        obs: Observation | None = None,
    ) -> list[EyePrediction]:
        """The features a state ``(E (4, 4), c)`` predicts per eye (left, right), with derivatives.

        The derivatives are by a body twist ``[v; w]`` of link n_b (``perturb(E, A, xi)``) and
        the corrections, at readings ``(q, jaw)``. Visibility, occlusion, merges and covered
        outline points are those of this state (merges as the frame ``obs`` shows them, when
        given).
        """
        proj = self.projection
        cam, model, kin = proj.cam, proj.model, proj.kin
        min_cos = self.cfg.marker_min_cos
        view = proj.view(E[None], c[None], q, jaw)
        T = view.T_c_nb[0]
        R, t = T[:3, :3], T[:3, 3]
        parts = model.cylinders(view.T_c_nb, view.frames)
        cosv, hidden = proj.facing_and_hidden(view, proj.eyes, parts, min_cos)
        P, nrm = view.points[0], view.normals[0]  # (M, 3) left camera
        links = model.marker_links
        J_P = R @ model.state_jacobian(view.frames, links, (P - t) @ R)
        J_n = R @ model.state_jacobian(view.frames, links, nrm @ R, direction=True)
        out_pts = out_J = None
        if outline is not None and kin.jaw is not None:
            out_pts, out_J = self._outline_jacobian(view)
        out: list[EyePrediction] = []
        n_par = 6 + self.n_corr
        lines_e, valid_e, J_l = shaft_lines_jacobian(T, model.shaft_radius, cam, proj.eyes[:, 0])
        J_lines_e = np.zeros((len(proj.eyes), 2, 2, n_par))
        J_lines_e[..., :6] = J_l
        dets = [None, None] if obs is None else [d for _, d, _, _ in obs.per_eye(0.0)]
        for e, offset in enumerate(proj.eyes[:, 0].tolist()):
            uv, vis, cos_e = proj.visible(view, offset, min_cos, hidden[e], cosv[e])
            J_uv = pixel_jacobian(cam, P, offset) @ J_P  # (M, 2, 9)
            uv_m, vis_m = proj.merged(uv, vis, view.points, view.normals, cos_e, offset, dets[e])
            if not np.array_equal(vis_m, vis):  # touching discs merged: through the merge
                J_uv = self._merge_jacobian(
                    P, nrm, J_P, J_n, uv[0], vis, J_uv, offset, vis_m[0], dets[e]
                )
            lines = lines_e[e] if valid_e[e] else None
            pred = EyePrediction(uv_m[0], vis_m[0], J_uv, lines, J_lines_e[e])
            if out_pts is not None and out_J is not None and outline is not None:
                uv_o = cam.project_eye(out_pts, offset)  # (2, 2 K, 2)
                nominal = [(p0[:1], p1[:1], r) for p0, p1, r in parts]
                keep = ~covered_outline(nominal, cam, uv_o[None], offset, outline.cover_margin)
                half = out_pts.shape[1] // 2  # the jaw axis points behind the two contours
                axis_pts = 0.5 * (out_pts[:, :half] + out_pts[:, half:])
                axis_pts = np.concatenate((axis_pts, axis_pts), axis=1)
                uv0 = uv_o.reshape(-1, 2)
                normal = uv0 - cam.project_eye(axis_pts, offset).reshape(-1, 2)
                normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), _MIN_NORMAL_PX)
                pts = out_pts.reshape(-1, 3)
                J_o = pixel_jacobian(cam, pts, offset) @ out_J.reshape(-1, 3, n_par)
                pred = dataclasses.replace(
                    pred, outline=uv0, keep=keep[0].reshape(-1), J_outline=J_o, normal=normal
                )
            out.append(pred)
        return out

    def _merge_jacobian(
        self,
        P: FloatArray,
        nrm: FloatArray,
        J_P: FloatArray,
        J_n: FloatArray,
        uv: FloatArray,
        vis: npt.NDArray[np.bool_],
        J_uv: FloatArray,
        offset: float,
        vis_m: npt.NDArray[np.bool_],
        detections: FloatArray | None,
    ) -> FloatArray:
        """Derivatives (M, 2, 9) of the merged marker pixels: a step along each derivative.

        ``vis_m`` (M,) is the state's merged mask: the steps keep its merges (a step that would
        change one, e.g. across the detections' decision, is taken with the model's alone).
        """
        proj, h = self.projection, _MERGE_STEP
        steps = np.vstack((np.zeros(J_P.shape[2]), h * np.eye(J_P.shape[2])))  # (10, 9)
        Ps = P[None] + np.einsum("mip,sp->smi", J_P, steps)
        ns = nrm[None] + np.einsum("mip,sp->smi", J_n, steps)
        uvs = uv[None] + np.einsum("mip,sp->smi", J_uv, steps)
        to_eye = np.array([offset, 0.0, 0.0]) - Ps
        cos_s = (ns * to_eye).sum(axis=2) / np.linalg.norm(to_eye, axis=2)
        vis_s = np.broadcast_to(vis, cos_s.shape)
        uv_m, vis_sm = proj.merged(uvs, vis_s, Ps, ns, cos_s, offset, detections)
        if detections is not None and not (vis_sm == vis_m[None]).all():
            uv_m, _ = proj.merged(uvs, vis_s, Ps, ns, cos_s, offset)
        return np.moveaxis((uv_m[1:] - uv_m[:1]) / h, 0, -1)

    def _outline_jacobian(self, view: View) -> tuple[FloatArray, FloatArray]:
        """Jaw-outline points (2, 2 K, 3) of one state (left camera) and derivatives (2, 2 K, 3, 9).

        The contour points ``P -+ R s``, ``s = y x P / |y x P|`` (:func:`jaw_outline`), with
        ``P`` and ``y`` moving with the jaw.
        """
        model, kin = self.projection.model, self.projection.kin
        frac = self.lik.silhouette_fractions
        pts, _ = jaw_outline(model, view.T_c_nb, view.frames, frac)
        T = view.T_c_nb[0]
        R, t = T[:3, :3], T[:3, 3]
        length = kin.jaw.length if kin.jaw is not None else 0.0
        f = length * np.asarray(frac, dtype=np.float64)
        K = len(f)
        n_par = 6 + self.n_corr
        jaws = (kin.n + 1, kin.n + 2)
        F = np.stack([view.frames[link][0] for link in jaws])  # (2, 4, 4)
        y_nb = F[:, :3, 1]
        p_nb = (F[:, None, :3, 3] + f[None, :, None] * y_nb[:, None]).reshape(-1, 3)  # (2 K, 3)
        links = np.repeat(np.array(jaws), K)
        J_p = R @ model.state_jacobian(view.frames, links, p_nb)  # (2 K, 3, 9) axis points
        J_y = R @ model.state_jacobian(view.frames, np.array(jaws), y_nb, direction=True)
        J_y = np.repeat(J_y, K, axis=0)
        P_c = p_nb @ R.T + t
        y_c = np.repeat(y_nb @ R.T, K, axis=0)
        Sy = skew_batch(y_c)
        u = (Sy @ P_c[..., None])[..., 0]  # y x P (2 K, 3)
        du = Sy @ J_p - skew_batch(P_c) @ J_y  # y x dP + dy x P
        norm = np.sqrt((u * u).sum(axis=1))
        s = u / norm[:, None]
        ds = (du - s[:, :, None] * (s[:, None, :] @ du)) / norm[:, None, None]
        J_p, ds = J_p.reshape(2, K, 3, n_par), ds.reshape(2, K, 3, n_par)
        J = np.concatenate((J_p + JAW_RADIUS * ds, J_p - JAW_RADIUS * ds), axis=1)
        return pts[0], J

    def _shared_linearisation(
        self,
        E: FloatArray,
        c: FloatArray,
        q: FloatArray,
        jaw: float,
        A: FloatArray,
        outline: OutlineTerm | None,
        obs: Observation,
    ) -> tuple[list[EyePrediction], FloatArray]:
        """The last linearisation if it is of these readings, this frame and within ``relinearise_px``.

        Returns its predictions and its state relative to ``(E, c)`` (the start of a fit:
        twist 0), or ``([], 0)``.
        """
        none: tuple[list[EyePrediction], FloatArray] = ([], np.zeros(6 + self.n_corr))
        if self._lin is None or self.cfg.relinearise_px <= 0.0:
            return none
        q_key, jaw_key, E_lin, c_lin, preds, lin_outline, lin_obs = self._lin
        if q_key != q.tobytes() or jaw_key != float(jaw) or lin_obs is not obs:
            return none
        if outline is not None and (
            lin_outline is None or lin_outline.cover_margin != outline.cover_margin
        ):
            return none
        x_lin = np.concatenate((log6(inverse(E @ A) @ E_lin @ A), c_lin))
        if _moved_px(preds, np.concatenate((np.zeros(6), c)) - x_lin) > self.cfg.relinearise_px:
            return none
        return preds, x_lin

    def fit(
        self,
        E: FloatArray,
        c: FloatArray,
        obs: Observation,
        q: FloatArray,
        jaw: float,
        options: FitOptions,
    ) -> FitResult:
        """Fit the state started at ``(E (4, 4), c)`` to ``obs`` at readings ``(q, jaw)``."""
        lik, proj = self.lik, self.projection
        A = proj.kin.nb_pose(q)
        A_inv = inverse(A)
        n_corr = self.n_corr
        n_par = 6 + n_corr
        theta_w = lik.line_gamma_theta / lik.line_gamma_rho if lik.line_gamma_rho > 0 else 0.0
        line_w = lik.line_gamma_rho / lik.point_gamma  # lines weigh as in the likelihood
        gate_l = line_gate(lik)
        term = options.outline
        prior = options.prior
        if isinstance(prior, StatePrior):
            L_prior: FloatArray | None = np.linalg.cholesky(prior.information).T
            c_centre, c_sigma = np.zeros(n_corr), 1.0
        else:
            L_prior, c_centre, c_sigma = None, prior.centre, prior.sigma
        x_start = np.concatenate((np.zeros(6), c))
        xi_moved = np.zeros(6)  # the fit's move of link n_b from the start (first order)
        H: FloatArray | None = None
        pred_term = term if term is not None else self.shared_outline
        if pred_term is None or proj.kin.jaw is None or not obs.has_edges:
            pred_term = None
        preds, x_lin = self._shared_linearisation(E, c, q, jaw, A, pred_term, obs)
        for gate in options.gates:
            x_now = np.concatenate((xi_moved, c))
            if not preds or _moved_px(preds, x_now - x_lin) > self.cfg.relinearise_px:
                preds = self.predict(E, c, q, jaw, pred_term, obs)
                self._lin = (q.tobytes(), float(jaw), E.copy(), c.copy(), preds, pred_term, obs)
                x_lin = x_now
            dx = x_now - x_lin  # first order: the features move by J dx from the linearisation
            res, jac, norms = [], [], []
            n_points = 0
            for pred, (_, dets, lines, edges) in zip(preds, obs.per_eye(0.0), strict=True):
                if len(dets):
                    uv = pred.uv + pred.J_uv @ dx
                    s = np.linalg.norm(uv[None, :, None, :] - dets[None, None], axis=3)
                    s[0, ~pred.vis] = np.inf
                    _, col = gated_assignment(s, gate)
                    rows = np.flatnonzero(col[0] >= 0)
                    n_points += rows.size
                    r_m = uv[rows] - dets[col[0, rows]]
                    res.append(r_m.reshape(-1))
                    jac.append(pred.J_uv[rows].reshape(-1, n_par))
                    norms.append(np.repeat(np.linalg.norm(r_m, axis=1), 2))
                if pred.outline is not None and edges is not None and term is not None:
                    assert pred.keep is not None and pred.normal is not None
                    assert pred.J_outline is not None
                    keep, normal = pred.keep, pred.normal
                    uv_o = pred.outline + pred.J_outline @ dx
                    t_b = np.full(len(keep), np.nan)
                    t_b[keep] = edges.boundary_offset(uv_o[keep], normal[keep], term.search_step)
                    ok = np.isfinite(t_b)
                    # point-to-boundary distance along the outline's normal, normal held fixed
                    r_s = -term.weight * t_b[ok]
                    res.append(r_s)
                    jac.append(
                        term.weight * np.einsum("mip,mi->mp", pred.J_outline[ok], normal[ok])
                    )
                    norms.append(np.abs(r_s))
                if len(lines) and pred.lines is not None:
                    pl = pred.lines + pred.J_lines @ dx
                    d_rho = pl[:, None, 0] - lines[None, :, 0]
                    d_th = wrap_angle(pl[:, None, 1] - lines[None, :, 1])
                    s_l = lik.line_gamma_rho * np.abs(d_rho) + lik.line_gamma_theta * np.abs(d_th)
                    _, col = gated_assignment(s_l[None], gate_l)
                    i = np.flatnonzero(col[0] >= 0)
                    if i.size:
                        j = col[0, i]
                        w_rt = line_w * np.array([1.0, theta_w])
                        r_l = np.stack((d_rho[i, j], d_th[i, j]), axis=1) * w_rt  # (L, 2)
                        res.append(r_l.reshape(-1))
                        jac.append((pred.J_lines[i] * w_rt[:, None]).reshape(-1, n_par))
                        norms.append(np.repeat(np.sqrt((r_l * r_l).sum(axis=1)), 2))
            if n_points < _GN_MIN_POINTS:
                break
            r, J = np.concatenate(res), np.vstack(jac)
            # Huber weights per 2-D residual (a marker, or a line's rho/theta pair) and per
            # outline point: a partly hidden marker or a wrong line must not drag the fit (IRLS)
            norm = np.concatenate(norms)
            sw = np.sqrt(np.minimum(1.0, options.huber / np.maximum(norm, 1e-12)))
            r = r * sw / options.pixel_sigma
            J = J * sw[:, None] / options.pixel_sigma
            if L_prior is None:
                # the correction prior in units of the 1-px residuals: it fixes the directions
                # the markers cannot see (wrist yaw vs jaw when one jaw's marker is visible)
                r = np.concatenate((r, (c - c_centre) / c_sigma))
                J_prior = np.zeros((n_corr, n_par))
                J_prior[:, 6:] = np.eye(n_corr) / c_sigma
            else:
                dx = np.concatenate((xi_moved, c)) - x_start
                r = np.concatenate((r, L_prior @ dx))
                J_prior = L_prior
            J = np.vstack((J, J_prior))
            H = J.T @ J
            # Marquardt (scale-free) damping; the tiny ridge keeps unobserved parameters fixed
            H += _GN_DAMPING * np.diag(np.diag(H)) + _GN_RIDGE * np.trace(H) * np.eye(n_par)
            delta = -np.linalg.solve(H, J.T @ r)
            if not np.all(np.isfinite(delta)):
                break
            E = E @ A @ exp6(delta[:6]) @ A_inv  # perturb() of one state
            c = c + delta[6:]
            xi_moved = xi_moved + delta[:6]
        return FitResult(E, c, H)
