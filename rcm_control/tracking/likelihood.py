"""The likelihood of tracker states: markers, shaft lines and jaw outlines, both cameras.

reference/tracking.md 1.4 (points: ``s = gamma * distance``, gate ``gamma * tau``) and 1.5
(lines: ``s = gamma_rho |d rho| + gamma_theta |d theta|``, gate
``gamma_rho rho_th + gamma_theta theta_th``), each in Richter's sum form after a Hungarian
association (1.7; :mod:`rcm_control.tracking.association`); the log-likelihood of a state is the
sum of the logs over both cameras. An addition: the jaw silhouettes
(:mod:`rcm_control.tracking.silhouette`) add ``-silhouette_gamma`` times the mean truncated
distance of the jaw outline to the metal boundary, per eye.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rcm_control.tracking.association import sum_likelihood
from rcm_control.tracking.config import LikelihoodConfig
from rcm_control.tracking.features import Observation
from rcm_control.tracking.projection import ToolProjection
from rcm_control.tracking.silhouette import covered_outline, jaw_outline, silhouette_distance

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


def wrap_angle(x: FloatArray) -> FloatArray:
    """Angles [rad] wrapped into [-pi, pi)."""
    return np.remainder(x + np.pi, 2.0 * np.pi) - np.pi


def line_gate(cfg: LikelihoodConfig) -> float:
    """Scaled gate of the shaft lines, ``gamma_rho rho_th + gamma_theta theta_th``."""
    return cfg.line_gamma_rho * cfg.line_gate_rho + cfg.line_gamma_theta * cfg.line_gate_theta


class Likelihood:
    """Log-likelihood of states under one frame's features.

    Args:
        projection: the tool model seen by the cameras.
        cfg: gammas, gates and the silhouette term.
    """

    def __init__(self, projection: ToolProjection, cfg: LikelihoodConfig) -> None:
        self.projection, self.cfg = projection, cfg

    def __call__(
        self,
        E: FloatArray,
        c: FloatArray,
        obs: Observation,
        q: FloatArray,
        jaw: float,
        reference: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, IntArray, IntArray]:
        """Log-likelihood (N,) of states ``(E (N, 4, 4), c (N, n_in + 1))``, matched and expected counts.

        ``reference``: a state ``(E (4, 4), c)`` near all of them (the particles' mean) whose
        occlusions (markers hidden, jaw-outline points covered by another part) hold for every
        state unless ``occlusion_per_state``; None: each state's own (states far apart, e.g.
        initialisation hypotheses).
        """
        cfg, proj = self.cfg, self.projection
        cam = proj.cam
        view = proj.view(E, c, q, jaw)
        T_c_nb = view.T_c_nb
        N = E.shape[0]
        log_l = np.zeros(N)
        matched = np.zeros(N, dtype=np.intp)
        expected = np.zeros(N, dtype=np.intp)
        point_gate = cfg.point_gamma * cfg.point_gate
        gate_l = line_gate(cfg)
        per_state = reference is None or cfg.occlusion_per_state
        # the states whose parts hide markers and cover outline points: each, or the reference
        occ_view = view if per_state else proj.view(reference[0][None], reference[1][None], q, jaw)
        parts = proj.model.cylinders(occ_view.T_c_nb, occ_view.frames)
        if per_state:
            cosv, hidden = proj.facing_and_hidden(view, proj.eyes, parts)
        else:  # once per frame: the occlusion at the reference state, for every state
            cosv = [proj.facing(view, float(eye[0])) for eye in proj.eyes]
            _, hidden_ref = proj.facing_and_hidden(occ_view, proj.eyes, parts)
            hidden = np.broadcast_to(hidden_ref, (len(proj.eyes), N, hidden_ref.shape[2]))
        outline = occ_outline = None
        if cfg.silhouette_gamma > 0.0 and obs.has_edges:
            fractions = cfg.silhouette_fractions
            outline, _ = jaw_outline(proj.model, T_c_nb, view.frames, fractions)
            occ_outline = (
                outline
                if per_state
                else jaw_outline(proj.model, occ_view.T_c_nb, occ_view.frames, fractions)[0]
            )
        for e, (offset, dets, lines, edges) in enumerate(obs.per_eye(cam.baseline)):
            uv, vis = proj.expected(view, offset, hidden=hidden[e], cosv=cosv[e], detections=dets)
            du = uv[:, :, None, 0] - dets[None, None, :, 0]
            dv = uv[:, :, None, 1] - dets[None, None, :, 1]
            s = cfg.point_gamma * np.sqrt(du * du + dv * dv)
            s[~vis] = np.inf
            p_sum, kept = sum_likelihood(s, point_gate)
            log_l += np.log(p_sum)
            matched += kept
            expected += vis.sum(axis=1)
            pred, valid = proj.shaft_lines(T_c_nb, offset)
            end = cam.project_eye(T_c_nb[:, None, :3, 3], offset)[:, 0]
            valid &= cam.in_image(end)
            d_rho = np.abs(pred[:, :, None, 0] - lines[None, None, :, 0])
            d_theta = np.abs(wrap_angle(pred[:, :, None, 1] - lines[None, None, :, 1]))
            s_l = cfg.line_gamma_rho * d_rho + cfg.line_gamma_theta * d_theta
            s_l[~valid] = np.inf
            l_sum, l_kept = sum_likelihood(s_l, gate_l)
            log_l += np.log(l_sum)
            matched += l_kept
            expected += 2 * valid
            if edges is not None and outline is not None and occ_outline is not None:
                uv_outline = cam.project_eye(outline, offset)
                uv_occ = uv_outline if per_state else cam.project_eye(occ_outline, offset)
                covered = covered_outline(parts, cam, uv_occ, offset)
                log_l -= cfg.silhouette_gamma * silhouette_distance(
                    edges.lookup(uv_outline), covered, cfg.silhouette_covered_distance
                )
        return log_l, matched, expected

    def confidence(
        self, E: FloatArray, c: FloatArray, obs: Observation, q: FloatArray, jaw: float
    ) -> float:
        """Matched share of the features one state ``(E (4, 4), c)`` expects (0 if none)."""
        _, matched, expected = self(E[None], c[None], obs, q, jaw)
        return float(matched[0]) / float(expected[0]) if expected[0] > 0 else 0.0
