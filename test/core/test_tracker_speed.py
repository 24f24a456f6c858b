"""The tracker's fast paths against their plain forms: analytic fit Jacobians against finite
differences, the pruned occlusion test against testing every marker against every part."""

import numpy as np
import pytest

from rcm_control.bench.tracker import BenchConfig, reading_errors, true_joints
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.fit import OutlineTerm
from rcm_control.tracking.model import _DISC_AXIS_SWITCH, hidden_by_cylinders
from rcm_control.tracking.projection import perturb
from rcm_control.tracking.tracker import LumpedErrorTracker

#: Central-difference step [m, rad] and the agreement asked of the analytic derivatives
#: (relative to the largest derivative of each state component, which is 1e3-1e4 px/m or
#: 1e2-1e3 px/rad; the central differences' own error is ~1e-8 of it).
STEP = 1e-6
RTOL = 1e-5


@pytest.fixture(scope="module")
def world():
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    bench = BenchConfig.from_yaml()
    trk = LumpedErrorTracker(
        kin, cam, TrackerConfig.from_yaml(), T_c_bminus, np.random.default_rng(0)
    )
    return kin, T_c_b, T_c_bminus, bench, trk


def _state(world, t, rng):
    """Readings and a state near the truth (about 1 mm, 10 mrad, 20 mrad off) at bench time t."""
    kin, T_c_b, T_c_bminus, bench, _trk = world
    e = reading_errors(bench, kin)
    q_true, jaw_true = true_joints(bench, t)
    q, jaw = q_true - e, jaw_true - bench.jaw_error
    E = lumped_transform(kin, q, q_true, inverse(T_c_bminus) @ T_c_b)
    A = kin.nb_pose(q)
    xi = np.concatenate((rng.normal(0.0, 1e-3, 3), rng.normal(0.0, 1e-2, 3)))
    E = perturb(E[None], A, xi[None])[0]
    c = np.concatenate((e[kin.n_out :], [bench.jaw_error])) + rng.normal(0.0, 0.02, kin.n_in + 1)
    return q, jaw, E, c, A


def _outline_term(trk):
    of = trk.cfg.output_filter
    return OutlineTerm(of.pixel_sigma / of.outline_sigma, of.cover_margin, of.search_step)


@pytest.mark.parametrize("t", [0.2, 6.0, 13.7])
def test_fit_jacobians_match_central_differences(world, t):
    """Markers (touching discs merged at 0.2 s), jaw-outline points and shaft lines of both
    eyes: the analytic derivatives of Fitter.predict by the link-n_b twist and the
    corrections against central differences of its values."""
    *_, trk = world
    q, jaw, E, c, A = _state(world, t, np.random.default_rng(round(10 * t)))
    term = _outline_term(trk)
    preds = trk.fitter.predict(E, c, q, jaw, term)
    n_par = preds[0].J_uv.shape[2]
    fd_uv = [np.zeros_like(p.J_uv) for p in preds]
    fd_o = [np.zeros_like(p.J_outline) for p in preds]
    fd_l = [np.zeros_like(p.J_lines) for p in preds]
    for k in range(n_par):
        dx = np.zeros(n_par)
        dx[k] = STEP
        sides = []
        for sgn in (1.0, -1.0):
            E_k = perturb(E[None], A, sgn * dx[None, :6])[0]
            sides.append(trk.fitter.predict(E_k, c + sgn * dx[6:], q, jaw, term))
        for e, (plus, minus) in enumerate(zip(*sides, strict=True)):
            assert np.array_equal(plus.vis, preds[e].vis) and np.array_equal(
                minus.vis, preds[e].vis
            )
            fd_uv[e][:, :, k] = (plus.uv - minus.uv) / (2 * STEP)
            fd_o[e][:, :, k] = (plus.outline - minus.outline) / (2 * STEP)
            d_line = plus.lines - minus.lines
            d_line[:, 1] = np.angle(np.exp(1j * d_line[:, 1]))
            fd_l[e][:, :, k] = d_line / (2 * STEP)
    merged = 0
    for e, p in enumerate(preds):
        assert p.vis.sum() >= 3 and p.lines is not None and p.keep.sum() >= 2
        for J, fd in (
            (p.J_uv[p.vis], fd_uv[e][p.vis]),
            (p.J_outline, fd_o[e]),
            (p.J_lines, fd_l[e]),
        ):
            scale = np.abs(fd).max(axis=(0, 1))  # per state component
            np.testing.assert_allclose(J, fd, rtol=0, atol=RTOL * scale.max())
            assert np.all(np.abs(J - fd).max(axis=(0, 1)) <= RTOL * np.maximum(scale, 1.0) + 1e-3)
        _, vis_raw, _ = trk.projection.visible(
            trk.projection.view(E[None], c[None], q, jaw),
            trk.projection.eyes[e, 0],
            trk.cfg.fit.marker_min_cos,
        )
        merged += int(vis_raw.sum() - p.vis.sum())
    if t == 0.2:
        assert merged > 0  # the premise: the merge of touching discs is differentiated


def _brute_force_disc_hidden(model, P, nrm, radius, parts, eyes):
    """Every marker's centre and four rim points against every part (the plain form)."""
    p0 = np.stack([p[0] for p in parts], axis=1)
    p1 = np.stack([p[1] for p in parts], axis=1)
    radii = np.array([p[2] for p in parts])
    ref = np.zeros_like(nrm)
    along_z = np.abs(nrm[..., 2]) > _DISC_AXIS_SWITCH
    ref[..., 2] = ~along_z
    ref[..., 0] = along_z
    u = np.cross(nrm, ref)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(nrm, u)
    e = eyes[:, None, None, :]
    out = np.zeros((len(eyes), *P.shape[:2]), dtype=bool)
    for d in (0.0 * u, u, -u, v, -v):
        out |= hidden_by_cylinders(
            P[None] + radius * d[None] - e, p0[None] - e, p1[None] - e, radii
        )
    return out


@pytest.mark.parametrize(("spread", "N"), [(1e-4, 60), (1e-3, 60), (5e-3, 60), (5e-3, 1)])
def test_pruned_occlusion_test_equals_the_plain_one(world, spread, N):
    """Clouds of states (0.1-5 mm, 1-50 mrad and corrections spread; and single states)
    along the bench trajectory: the disc occlusion with pruned (marker, part) pairs equals the
    plain test of every disc point against every part, and some discs are hidden."""
    *_, trk = world
    proj = trk.projection
    rng = np.random.default_rng(7)
    n_hidden = n_visible = 0
    for t in np.linspace(0.0, 20.0, 15):
        q, jaw, E, c, A = _state(world, float(t), rng)
        xi = rng.normal(size=(N, 6)) * np.array([spread] * 3 + [10 * spread] * 3)
        E_n = perturb(np.broadcast_to(E, (N, 4, 4)), A, xi)
        c_n = c + rng.normal(size=(N, len(c))) * 10 * spread
        view = proj.view(E_n, c_n, q, jaw)
        parts = proj.model.cylinders(view.T_c_nb, view.frames)
        radius = proj.markers.marker_radius
        fast = proj.model.disc_hidden(
            view.points, view.normals, radius, view.T_c_nb, view.frames, proj.eyes, parts
        )
        plain = _brute_force_disc_hidden(
            proj.model, view.points, view.normals, radius, parts, proj.eyes
        )
        assert np.array_equal(fast, plain)
        n_hidden += int(plain.sum())
        n_visible += int((~plain).sum())
    assert n_hidden > 0 and n_visible > 0
