"""Initialisation from the markers and the shaft: pose hypotheses, scored, refined, chosen.

reference/tracking.md 1.7 (initialisation). Hypotheses of the lumped transform come from
stereo-triangulated markers (every triangle of triangulated points matched to every ordered model
triangle whose side lengths agree; a pose by Kabsch each) and from the left image's shaft lines
(the axis from the two tangent planes, gridded in roll and along the axis). All are scored with
the likelihood; the best distinct ones get a short refinement (:class:`~rcm_control.tracking.fit.Fitter`,
gate shrinking from ``point_gate``), the best of those the full one. The coarse grid ranks a
5-deg-off right pose below refinable wrong ones (a roll flip), and without distinctness the
refined ones are copies. The sum likelihood barely charges expected features that are not seen,
so a candidate that explains at least ``reinit_confidence`` of what it expects goes first.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Generator

import numpy as np
import numpy.typing as npt

from rcm_control.linalg import inverse
from rcm_control.lumped_bound import LumpedBound
from rcm_control.tracking.config import InitialisationConfig, RecoveryConfig
from rcm_control.tracking.features import Observation
from rcm_control.tracking.fit import Fitter
from rcm_control.tracking.likelihood import Likelihood
from rcm_control.tracking.projection import ToolProjection

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

#: Tangent planes closer than this (|n1 x n2|) give no shaft axis.
_MIN_PLANE_ANGLE = 1e-3


def kabsch_batch(src: FloatArray, dst: FloatArray) -> FloatArray:
    """Rigid transforms (K, 4, 4) with ``dst ~ R src + t`` for point sets (K, m, 3) each."""
    cs, cd = src.mean(axis=1), dst.mean(axis=1)
    H = np.einsum("kmi,kmj->kij", src - cs[:, None], dst - cd[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("kji,klj->kil", Vt, U)))
    D = np.tile(np.eye(3), (len(src), 1, 1))
    D[:, 2, 2] = d
    R = np.einsum("kji,kjl,klm->kim", Vt, D, np.transpose(U, (0, 2, 1)))
    T = np.tile(np.eye(4), (len(src), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = cd - np.einsum("kij,kj->ki", R, cs)
    return T


def _sides(P: FloatArray) -> FloatArray:
    """Side lengths (K, 3) of triangles (K, 3, 3)."""
    return np.stack(
        (
            np.linalg.norm(P[:, 0] - P[:, 1], axis=1),
            np.linalg.norm(P[:, 0] - P[:, 2], axis=1),
            np.linalg.norm(P[:, 1] - P[:, 2], axis=1),
        ),
        axis=1,
    )


class Initialiser:
    """Marker- and shaft-based pose hypotheses and the choice among them (module doc).

    Args:
        projection: the tool model seen by the cameras.
        likelihood: scores the hypotheses.
        fitter: refines them.
        cfg: hypothesis generation and refinement counts.
        recovery: ``reinit_confidence``, the share a preferred candidate explains.
        bound: the plausible lumped transforms; refined candidates outside it are discarded
            (None: none is).
    """

    def __init__(
        self,
        projection: ToolProjection,
        likelihood: Likelihood,
        fitter: Fitter,
        cfg: InitialisationConfig,
        recovery: RecoveryConfig,
        bound: LumpedBound | None = None,
    ) -> None:
        self.projection, self.likelihood, self.fitter = projection, likelihood, fitter
        self.cfg, self.recovery, self.bound = cfg, recovery, bound
        M = projection.model.n_markers
        self._model_triples = np.array(list(itertools.permutations(range(M), 3)), dtype=np.intp)

    def stereo_points(self, obs: Observation) -> FloatArray:
        """Triangulated candidate marker positions (P, 3) from row-matched blobs."""
        cfg = self.cfg
        L, R = obs.markers_left, obs.markers_right
        if len(L) == 0 or len(R) == 0:
            return np.zeros((0, 3))
        dv = np.abs(L[:, None, 1] - R[None, :, 1])
        disp = L[:, None, 0] - R[None, :, 0]
        ii, jj = np.nonzero((dv < cfg.stereo_row_tolerance) & (disp > 0.0))
        X = self.projection.cam.triangulate(L[ii], R[jj])
        ok = (X[:, 2] > cfg.min_depth) & (X[:, 2] < cfg.max_depth)
        return X[ok]

    def marker_hypotheses(self, obs: Observation, q: FloatArray, jaw: float) -> FloatArray:
        """Candidate lumped transforms (K, 4, 4) from stereo-triangulated marker triangles."""
        cfg, proj = self.cfg, self.projection
        X = self.stereo_points(obs)
        if len(X) < 3:
            return np.zeros((0, 4, 4))
        data_tri = np.array(list(itertools.combinations(range(len(X)), 3)), dtype=np.intp)
        pts_nb, _ = proj.model.markers_in_nb(q[None, proj.kin.n_out :], np.array([jaw]))
        Mp = pts_nb[0]
        d_data = _sides(X[data_tri])
        keep = d_data.min(axis=1) >= cfg.min_side
        data_tri, d_data = data_tri[keep], d_data[keep]
        d_model = _sides(Mp[self._model_triples])
        diff = np.abs(d_data[:, None, :] - d_model[None, :, :]).max(axis=2)
        ti, mi = np.nonzero(diff < cfg.distance_tolerance)
        if ti.size == 0:
            return np.zeros((0, 4, 4))
        order = np.argsort(diff[ti, mi])[: cfg.max_hypotheses]
        ti, mi = ti[order], mi[order]
        src = Mp[self._model_triples[mi]]  # (K, 3, 3) model points in frame n_b
        dst = X[data_tri[ti]]  # (K, 3, 3) camera points
        T_c_nb = kabsch_batch(src, dst)
        return inverse(proj.T_c_bminus) @ T_c_nb @ inverse(proj.kin.nb_pose(q))

    def shaft_hypotheses(self, obs: Observation, q: FloatArray) -> FloatArray:
        """Candidate lumped transforms (K, 4, 4) from the left shaft contours and the markers.

        The two contour lines and the optical centre span two tangent planes (normals n1, n2);
        the shaft axis is parallel to ``n1 x n2`` and lies in their bisecting plane at distance R
        from both, which fixes it from one image. Its sign points away from the calibrated RCM.
        Roll about the axis and the position along it are then gridded (``roll_steps``,
        ``shift_step`` around the detected markers' centroid) for the likelihood to score.
        """
        cfg, proj = self.cfg, self.projection
        cam = proj.cam
        lines, dets = obs.lines_left, obs.markers_left
        if len(lines) < 2 or len(dets) == 0:
            return np.zeros((0, 4, 4))
        R = proj.model.shaft_radius
        out = []
        A_inv = inverse(proj.kin.nb_pose(q))
        p_rcm = proj.T_c_bminus[:3, 3]
        for i, j in itertools.combinations(range(len(lines)), 2):
            n = []
            for rho, theta in (lines[i], lines[j]):
                c, s_ = math.cos(theta), math.sin(theta)
                v = np.array([cam.fx * c, cam.fy * s_, cam.cx * c + cam.cy * s_ - rho])
                n.append(v / np.linalg.norm(v))
            d = np.cross(n[0], n[1])
            if np.linalg.norm(d) < _MIN_PLANE_ANGLE:
                continue
            d /= np.linalg.norm(d)
            # the bisecting plane whose direction lies between the two half-spaces
            for n2 in (n[1], -n[1]):
                b = np.cross(d, n[0] - n2)
                if np.linalg.norm(b) < _MIN_PLANE_ANGLE:
                    continue
                b /= np.linalg.norm(b)
                if b[2] < 0.0:
                    b = -b
                dist = R / abs(b @ n[0])
                p_axis = dist * b
                if not (cfg.min_depth < p_axis[2] < cfg.max_depth):
                    continue
                dd = d if (p_axis - p_rcm) @ d > 0.0 else -d
                # the axis point nearest the viewing ray of the markers' centroid
                m = dets.mean(axis=0)
                ray = np.array([(m[0] - cam.cx) / cam.fx, (m[1] - cam.cy) / cam.fy, 1.0])
                w0 = p_axis
                a_, b_, c_ = dd @ dd, dd @ ray, ray @ ray
                d_, e_ = dd @ w0, ray @ w0
                den = a_ * c_ - b_ * b_
                s0 = (b_ * e_ - c_ * d_) / den if abs(den) > _MIN_PLANE_ANGLE**2 else 0.0
                shifts = s0 + cfg.shift_step * np.arange(-cfg.shift_count, cfg.shift_count + 1)
                x0 = np.cross(dd, [0.0, 0.0, 1.0])
                x0 /= np.linalg.norm(x0)
                y0 = np.cross(dd, x0)
                for phi in np.linspace(0.0, 2.0 * math.pi, cfg.roll_steps, endpoint=False):
                    x = math.cos(phi) * x0 + math.sin(phi) * y0
                    Rm = np.column_stack((x, np.cross(dd, x), dd))
                    for sh in shifts:
                        T = np.eye(4)
                        T[:3, :3] = Rm
                        T[:3, 3] = p_axis + sh * dd
                        out.append(T)
        if not out:
            return np.zeros((0, 4, 4))
        return inverse(proj.T_c_bminus) @ np.array(out) @ A_inv

    def distinct(self, hyps: FloatArray, order: IntArray, q: FloatArray, k: int) -> list[int]:
        """The first ``k`` of ``hyps[order]`` (K, 4, 4) whose link-n_b poses are pairwise distinct.

        Two poses are distinct when their positions differ by ``distinct_translation`` or their
        orientations by ``distinct_rotation`` (greedy non-maximum suppression).
        """
        cfg = self.cfg
        T = hyps @ self.projection.kin.nb_pose(q)
        cos_min = math.cos(cfg.distinct_rotation)
        chosen: list[int] = []
        for i in order:
            if chosen:
                near = (
                    np.linalg.norm(T[chosen, :3, 3] - T[i, :3, 3], axis=1)
                    < cfg.distinct_translation
                )
                # cos of the relative rotation angle: (trace(R_a^T R_b) - 1) / 2
                cos_a = (np.einsum("kij,ij->k", T[chosen, :3, :3], T[i, :3, :3]) - 1.0) / 2.0
                if np.any(near & (cos_a > cos_min)):
                    continue
            chosen.append(int(i))
            if len(chosen) >= k:
                break
        return chosen

    def _plausible(self, E: FloatArray, q: FloatArray) -> bool:
        return self.bound is None or self.bound.check(E, q).plausible

    def best(
        self, obs: Observation, q: FloatArray, jaw: float
    ) -> tuple[FloatArray, FloatArray, float] | None:
        """The chosen candidate ``(E, c, log-likelihood)``, None without hypotheses."""
        search = self.search(obs, q, jaw)
        while True:
            try:
                next(search)
            except StopIteration as done:
                return done.value

    def search(
        self, obs: Observation, q: FloatArray, jaw: float
    ) -> Generator[None, None, tuple[FloatArray, FloatArray, float] | None]:
        """:meth:`best` as resumable work: it yields after each unit and returns the candidate.

        A unit is the hypotheses' generation, the likelihood of ``score_chunk`` hypotheses, one
        short refinement, or one full refinement. The states are scored one by one, so the
        result does not depend on ``score_chunk``.
        """
        hyps = np.concatenate(
            (self.marker_hypotheses(obs, q, jaw), self.shaft_hypotheses(obs, q)), axis=0
        )
        if len(hyps) == 0:
            return None
        yield
        cfg, fitter, lik = self.cfg, self.fitter, self.likelihood
        zeros = np.zeros(fitter.n_corr)
        step = cfg.score_chunk
        parts = []
        for i in range(0, len(hyps), step):
            h = hyps[i : i + step]
            parts.append(lik(h, np.zeros((len(h), fitter.n_corr)), obs, q, jaw)[0])
            yield
        log_l = np.concatenate(parts)
        chosen = self.distinct(hyps, np.argsort(-log_l), q, cfg.coarse_candidates)
        short = fitter.refinement(cfg.coarse_iterations)
        coarse = []
        for i in chosen:
            fit = fitter.fit(hyps[i], zeros, obs, q, jaw, short)
            if self._plausible(fit.E, q):
                coarse.append(fit)
            yield
        if not coarse:
            return None
        E_c = np.array([f.E for f in coarse])
        c_c = np.array([f.c for f in coarse])
        scores, _, _ = lik(E_c, c_c, obs, q, jaw)
        full = fitter.refinement(fitter.cfg.iterations)
        best = np.argsort(-scores)[: cfg.final_candidates]
        cands = []
        for i in best:
            fit = fitter.fit(E_c[i], c_c[i], obs, q, jaw, full)
            if self._plausible(fit.E, q):
                cands.append(fit)
            yield
        if not cands:
            return None
        E_c = np.array([f.E for f in cands])
        c_c = np.array([f.c for f in cands])
        scores, matched, expected = lik(E_c, c_c, obs, q, jaw)
        explains = matched / np.maximum(expected, 1) >= self.recovery.reinit_confidence
        k = int(np.argmax(np.where(explains, scores, -np.inf) if explains.any() else scores))
        return E_c[k], c_c[k], float(scores[k])
