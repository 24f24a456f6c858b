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

Huber weights on every 2-D residual and outline point; finite-difference Jacobians; Marquardt
damping. The prior is either on the corrections alone (:class:`CorrectionPrior`, the reset and
the initialisation) or a Gaussian on the whole state about the start (:class:`StatePrior`, the
output filter's prediction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.tracking.association import gated_assignment
from rcm_control.tracking.config import FitConfig, LikelihoodConfig
from rcm_control.tracking.features import Observation
from rcm_control.tracking.likelihood import line_gate
from rcm_control.tracking.projection import ToolProjection, perturb
from rcm_control.tracking.silhouette import covered_outline, jaw_outline

FloatArray = npt.NDArray[np.float64]

#: Finite-difference step of the Jacobians [m, rad].
_FD_STEP = 1e-6
#: Marquardt damping (relative to the diagonal of J^T J).
_GN_DAMPING = 1e-3
#: Ridge of the normal equations (relative to trace(J^T J)).
_GN_RIDGE = 1e-12
#: Fewest matched markers for a step.
_GN_MIN_POINTS = 4
#: An outline point this close [px] to its jaw axis's image has no normal (it is dropped).
_MIN_NORMAL_PX = 1e-9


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
        cam, model = proj.cam, proj.model
        A = proj.kin.nb_pose(q)
        n_corr = self.n_corr
        n_par = 6 + n_corr
        min_cos = self.cfg.marker_min_cos
        steps = np.vstack((np.zeros(n_par), _FD_STEP * np.eye(n_par)))
        theta_w = lik.line_gamma_theta / lik.line_gamma_rho if lik.line_gamma_rho > 0 else 0.0
        line_w = lik.line_gamma_rho / lik.point_gamma  # lines weigh as in the likelihood
        gate_l = line_gate(lik)
        term = options.outline
        use_outline = term is not None and proj.kin.jaw is not None and obs.has_edges
        prior = options.prior
        if isinstance(prior, StatePrior):
            L_prior: FloatArray | None = np.linalg.cholesky(prior.information).T
            c_centre, c_sigma = np.zeros(n_corr), 1.0
        else:
            L_prior, c_centre, c_sigma = None, prior.centre, prior.sigma
        x_start = np.concatenate((np.zeros(6), c))
        xi_moved = np.zeros(6)  # the fit's move of link n_b from the start (first order)
        H: FloatArray | None = None
        for gate in options.gates:
            E_b = perturb(np.broadcast_to(E, (n_par + 1, 4, 4)), A, steps[:, :6])
            c_b = c[None, :] + steps[:, 6:]
            view = proj.view(E_b, c_b, q, jaw)
            T_c_nb = view.T_c_nb
            res, jac, norms = [], [], []
            n_points = 0
            parts = model.cylinders(T_c_nb, view.frames)
            cosv, hidden = proj.facing_and_hidden(view, proj.eyes, parts, min_cos)
            outline = None
            if use_outline:
                outline, _ = jaw_outline(model, T_c_nb, view.frames, lik.silhouette_fractions)
                nominal = [(p0[:1], p1[:1], r) for p0, p1, r in parts]
                half = outline.shape[2] // 2  # the jaw axis points behind the two contours
                axis_pts = 0.5 * (outline[0, :, :half] + outline[0, :, half:])
                axis_pts = np.concatenate((axis_pts, axis_pts), axis=1)
            for e, (offset, dets, lines, edges) in enumerate(obs.per_eye(cam.baseline)):
                uv, vis = proj.expected(view, offset, min_cos, hidden=hidden[e], cosv=cosv[e])
                if len(dets):
                    s = np.linalg.norm(uv[:1, :, None, :] - dets[None, None], axis=3)
                    s[~vis[:1]] = np.inf
                    _, col = gated_assignment(s, gate)
                    rows = np.flatnonzero(col[0] >= 0)
                    n_points += rows.size
                    r_m = uv[0, rows] - dets[col[0, rows]]
                    res.append(r_m.reshape(-1))
                    jac.append(((uv[1:, rows] - uv[:1, rows]) / _FD_STEP).reshape(n_par, -1).T)
                    norms.append(np.repeat(np.linalg.norm(r_m, axis=1), 2))
                if outline is not None and edges is not None and term is not None:
                    uv_o = cam.project_eye(outline, offset)  # (n_par + 1, 2, 2 K, 2)
                    keep = ~covered_outline(nominal, cam, uv_o[:1], offset, term.cover_margin)
                    keep = keep[0].reshape(-1)
                    uv0 = uv_o[0].reshape(-1, 2)
                    normal = uv0 - cam.project_eye(axis_pts, offset).reshape(-1, 2)
                    normal /= np.maximum(
                        np.linalg.norm(normal, axis=1, keepdims=True), _MIN_NORMAL_PX
                    )
                    t_b = np.full(len(uv0), np.nan)
                    t_b[keep] = edges.boundary_offset(uv0[keep], normal[keep], term.search_step)
                    ok = np.isfinite(t_b)
                    # point-to-boundary distance along the outline's normal, normal held fixed
                    r_s = -term.weight * t_b[ok]
                    duv = (uv_o[1:].reshape(n_par, -1, 2) - uv0[None])[:, ok] / _FD_STEP
                    res.append(r_s)
                    jac.append(term.weight * np.einsum("pmi,mi->mp", duv, normal[ok]))
                    norms.append(np.abs(r_s))
                if len(lines):
                    pred, valid = proj.shaft_lines(T_c_nb, offset)
                    if not valid.all():
                        continue
                    d_rho = pred[:, :, None, 0] - lines[None, None, :, 0]
                    d_th = np.angle(np.exp(1j * (pred[:, :, None, 1] - lines[None, None, :, 1])))
                    s_l = lik.line_gamma_rho * np.abs(d_rho) + lik.line_gamma_theta * np.abs(d_th)
                    _, col = gated_assignment(s_l[:1], gate_l)
                    for i in np.flatnonzero(col[0] >= 0):
                        j = col[0, i]
                        r_i = line_w * np.array([d_rho[0, i, j], theta_w * d_th[0, i, j]])
                        J_i = (
                            line_w * np.stack((d_rho[1:, i, j], theta_w * d_th[1:, i, j]), axis=1)
                            - r_i[None]
                        ) / _FD_STEP
                        res.append(r_i)
                        jac.append(J_i.T)
                        norms.append(np.repeat(np.linalg.norm(r_i), 2))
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
            E = perturb(E[None], A, delta[None, :6])[0]
            c = c + delta[6:]
            xi_moved = xi_moved + delta[:6]
        return FitResult(E, c, H)
