"""Lumped-error particle-filter tracker (rcm_control.tracking.tracker and its parts)."""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from rcm_control.bench.tracker import BenchConfig, simulate, true_joints
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import load_yaml
from rcm_control.exceptions import (
    ConfigError,
    ImageError,
    InputError,
    NonFiniteError,
    OutOfOrderError,
    ShapeError,
)
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import (
    adjoint,
    exp3,
    exp6,
    exp6_batch,
    inverse,
    log6,
    position_orientation_error,
)
from rcm_control.lumped_error import lumped_transform, propagate_joint_errors
from rcm_control.tracking.association import gated_assignment, sum_likelihood
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.fit import CorrectionPrior, FitOptions, OutlineTerm
from rcm_control.tracking.motion import state_walk_stds
from rcm_control.tracking.particle_filter import (
    effective_sample_size,
    needs_resampling,
    normalized_weights,
    systematic_resample,
)
from rcm_control.tracking.render import RenderConfig, StereoRenderer
from rcm_control.tracking.silhouette import edge_map
from rcm_control.tracking.tracker import LumpedErrorTracker


@pytest.fixture(scope="module")
def world():
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    ren = StereoRenderer(kin, cam)
    bench = BenchConfig.from_yaml()
    e = np.zeros(kin.n)
    e[: kin.n_out] = bench.error_fraction * np.array(bench.e_max)
    e[kin.n_out :] = bench.in_view_error
    return kin, cam, T_c_b, T_c_bminus, ren, bench, e


def truth(world, t):
    """Readings and the exact state (E, corrections) at time t of the bench sequence."""
    kin, _cam, T_c_b, T_c_bminus, _ren, bench, e = world
    q_true, jaw_true = true_joints(bench, t)
    q_read, jaw_read = q_true - e, jaw_true - bench.jaw_error
    E = lumped_transform(kin, q_read, q_true, inverse(T_c_bminus) @ T_c_b)
    c = np.concatenate((e[kin.n_out :], [bench.jaw_error]))
    return q_true, jaw_true, q_read, jaw_read, E, c


def make_tracker(world, seed=0, **overrides):
    """A tracker with the shipped config, ``overrides`` as ``group__field=value``."""
    kin, cam, _T_c_b, T_c_bminus, *_ = world
    cfg = TrackerConfig.from_yaml().replace(**overrides)
    return LumpedErrorTracker(kin, cam, cfg, T_c_bminus, np.random.default_rng(seed))


def outline_fit(trk, prior_centre, iterations):
    """Options of a fit with the jaw outlines weighted and searched as in the output filter."""
    fc, of = trk.cfg.fit, trk.cfg.output_filter
    return FitOptions(
        np.full(iterations, fc.gate),
        fc.huber,
        CorrectionPrior(prior_centre, fc.correction_prior_sigma),
        outline=OutlineTerm(of.pixel_sigma / of.outline_sigma, of.cover_margin, of.search_step),
    )


# ---------------------------------------------------------------------- particle-filter pieces
def test_weights_neff_and_systematic_resampling():
    w = normalized_weights(np.array([0.0, np.log(3.0), -np.inf, np.log(4.0)]))
    np.testing.assert_allclose(w, [0.125, 0.375, 0.0, 0.5])
    assert effective_sample_size(np.full(8, 1 / 8)) == pytest.approx(8.0)
    assert effective_sample_size(np.array([1.0, 0, 0, 0])) == pytest.approx(1.0)
    assert needs_resampling(np.array([0.97, 0.01, 0.01, 0.01]), 0.5)
    assert not needs_resampling(np.full(4, 0.25), 0.5)
    idx = systematic_resample(np.array([0.5, 0.5, 0.0, 0.0]), np.random.default_rng(0))
    assert sorted(idx.tolist()) == [0, 0, 1, 1]
    counts = np.bincount(
        systematic_resample(np.array([0.1, 0.2, 0.3, 0.4] * 25) / 25, np.random.default_rng(1)),
        minlength=100,
    )
    # low variance: every particle is copied floor(N w) or ceil(N w) times
    np.testing.assert_array_less(
        np.abs(counts - np.array([0.1, 0.2, 0.3, 0.4] * 25) * 4), 1.0 + 1e-9
    )
    with pytest.raises(InputError):
        normalized_weights(np.array([-np.inf, -np.inf]))


def test_fast_gated_assignment_equals_hungarian():
    rng = np.random.default_rng(0)
    gate = 3.0
    s = rng.uniform(0.0, 5.0, size=(400, 6, 5))
    s[:, 5] = np.inf  # an invisible feature
    s[::7, 0] = s[::7, 1]  # force conflicts in some particles
    cost, col = gated_assignment(s, gate)
    for i in range(len(s)):
        g = np.minimum(s[i], gate)
        r, c = linear_sum_assignment(g)
        best = g[r, c].sum() + (s.shape[1] - len(r)) * gate
        kept = np.isfinite(cost[i])
        ours = cost[i][kept].sum() + (s.shape[1] - kept.sum()) * gate
        assert ours == pytest.approx(best)
        used = col[i][kept]
        assert len(set(used.tolist())) == len(used)  # a detection is used once
    P, _n = sum_likelihood(s, gate)
    kept = np.isfinite(cost)
    expected = np.where(kept, np.exp(-np.where(kept, cost, 0)), 0).sum(1) + (
        6 - kept.sum(1)
    ) * np.exp(-gate)
    np.testing.assert_allclose(P, expected)


def test_joint_error_generators_reproduce_propagate_joint_errors(world):
    kin = world[0]
    q = np.array([0.1, -0.3, 0.05, 0.7, 0.2, -0.1])
    A = kin.nb_pose(q)
    n = np.array([0.01, -0.02, 0.003, 0.05])
    for j in range(kin.n_out):
        e = np.zeros(kin.n_out)
        e[j] = 1e-3
        zeta = log6(propagate_joint_errors(kin, q, e)) / 1e-3
        e[j] = n[j]
        X = propagate_joint_errors(kin, q, e)
        body = adjoint(inverse(A)) @ (n[j] * zeta)
        np.testing.assert_allclose(A @ exp6(body) @ inverse(A), X, atol=1e-12)
        # the tracker takes these generators from the body Jacobian of link n_b
        np.testing.assert_allclose(
            adjoint(inverse(A)) @ zeta, kin.out_of_view_jacobian(q)[:, j], atol=1e-9
        )


def test_exp6_batch_matches_pinocchio():
    rng = np.random.default_rng(2)
    xi = rng.normal(size=(30, 6))
    xi[:5, 3:] *= 1e-9
    xi[5:8, 3:] = 0.0
    T = exp6_batch(xi)
    for i in range(len(xi)):
        np.testing.assert_allclose(T[i], exp6(xi[i]), atol=1e-12)


# ---------------------------------------------------------------------- likelihood
def test_likelihood_peaks_at_the_true_state(world):
    kin, cam, T_c_b, _T_c_bminus, ren, _bench, _e = world
    look = dataclasses.replace(ren.cfg, marker_jitter_px=0.0)
    ren0 = StereoRenderer(kin, cam, look)
    trk = make_tracker(world)
    for t in (0.0, 6.0):
        q_true, jaw_true, q_read, jaw_read, E, c = truth(world, t)
        obs = trk.observe(*ren0.render(q_true, jaw_true, T_c_b, np.random.default_rng(0)))
        A = kin.nb_pose(q_read)
        steps = []
        for k in range(6):  # 1 mm and 1 deg body perturbations of link n_b, both signs
            for sign in (1.0, -1.0):
                xi = np.zeros(6)
                xi[k] = sign * (1e-3 if k < 3 else np.radians(1.0))
                steps.append((E @ A @ exp6(xi) @ inverse(A), c))
        for k in range(3):  # 2 deg on each correction
            for sign in (1.0, -1.0):
                dc = np.zeros(3)
                dc[k] = sign * np.radians(2.0)
                steps.append((E, c + dc))
        Es = np.array([E] + [s[0] for s in steps])
        cs = np.array([c] + [s[1] for s in steps])
        log_l, matched, expected = trk.likelihood(Es, cs, obs, q_read, jaw_read)
        assert matched[0] >= expected[0] - 1  # (nearly) every expected feature is found
        # the truth beats every perturbation except where a direction is unobservable: the
        # wrist yaw and the jaw are seen through one jaw marker only, so at least one of each
        # opposite pair must lose
        assert (log_l[1:] <= log_l[0] + 1e-9).mean() >= 0.8
        pairs = log_l[1:].reshape(-1, 2)
        assert (pairs.min(axis=1) < log_l[0]).all()
        # the marker and line scores fall off clearly for 1 mm
        assert log_l[0] - log_l[1:7].max() > 0.05


# ---------------------------------------------------------------------- filter behaviour
@pytest.mark.slow
def test_resampling_branch_runs_on_low_neff(world):
    """One particle at the truth among 49 at the calibrated hand-eye (centimetres off): N_eff
    collapses to about one, the filter resamples, and the survivors are the good one's copies.
    Identical particles without noise keep N_eff = N and do not resample."""
    kin, _cam, T_c_b, T_c_bminus, ren, _bench, _e = world
    q_true, jaw_true, q_read, jaw_read, E, c = truth(world, 0.0)
    trk = make_tracker(world, particle_filter__num_particles=50)
    left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(0))
    trk.step(left, right, q_read, jaw_read, 0.0)
    far = np.repeat(np.eye(4)[None], 50, axis=0)
    calibrated = position_orientation_error(
        T_c_bminus @ kin.tip_pose(q_read), T_c_b @ kin.tip_pose(q_true)
    )
    assert calibrated[0] > 0.05  # E = I is far outside every gate
    far[0] = E
    trk.set_particles(far, np.repeat(c[None], 50, axis=0))
    left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(1))
    out = trk.step(left, right, q_read, jaw_read, 1 / 30)
    # the 5 reset candidates lie near the truth too: N_eff is at most about 6, far below N / 2
    assert out.n_eff < 0.5 * 50 and out.resampled
    dp, _ = position_orientation_error(out.T_c_tip, T_c_b @ kin.tip_pose(q_true))
    assert dp < 0.003  # the survivors are the good particles' copies
    still = make_tracker(
        world,
        particle_filter__num_particles=50,
        particle_filter__sigma_translation_rate=0.0,
        particle_filter__sigma_rotation_rate=0.0,
        particle_filter__sigma_joint_rate=0.0,
        particle_filter__sigma_jaw_rate=0.0,
        particle_filter__joint_noise_factor=0.0,
        particle_filter__motion_translation_gain=(0.0,) * 4,
        particle_filter__motion_rotation_gain=(0.0,) * 4,
        particle_filter__reset_fraction=0.0,
    )
    still.step(left, right, q_read, jaw_read, 0.0)
    still.set_particles(np.repeat(E[None], 50, axis=0), np.repeat(c[None], 50, axis=0))
    again = still.step(left, right, q_read, jaw_read, 1 / 30)
    assert again.n_eff == pytest.approx(50.0) and not again.resampled


@pytest.mark.slow
def test_filter_converges_on_a_short_seeded_sequence(world):
    kin, _cam, T_c_b, T_c_bminus, ren, _bench, _e = world
    trk = make_tracker(world, seed=3)
    rng = np.random.default_rng(3)
    errors, calibrated = [], []
    for k in range(36):  # 1.2 s at 30 Hz
        t = k / 30
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
        T_true = T_c_b @ kin.tip_pose(q_true)
        errors.append(position_orientation_error(out.T_c_tip, T_true)[0])
        calibrated.append(position_orientation_error(T_c_bminus @ kin.tip_pose(q_read), T_true)[0])
        assert not out.lost
    assert min(calibrated) > 0.05  # 50 % e_max: the calibrated chain is centimetres off
    assert np.median(errors[15:]) < 0.003
    assert max(errors[15:]) < 0.006


@pytest.mark.slow
def test_images_without_the_tool_are_lost_never_confident(world):
    _kin, _cam, T_c_b, _T_c_bminus, ren, _bench, _e = world
    trk = make_tracker(world, seed=4)
    rng = np.random.default_rng(4)
    q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, 0.0)
    out = trk.step(
        *ren.render(q_true, jaw_true, T_c_b, rng, tool_visible=False), q_read, jaw_read, 0.0
    )
    assert out.lost and out.confidence == 0.0
    for k in range(1, 4):  # tracking first, then the tool disappears
        out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, k / 30)
    assert not out.lost
    for k in range(4, 10):
        out = trk.step(
            *ren.render(q_true, jaw_true, T_c_b, rng, tool_visible=False), q_read, jaw_read, k / 30
        )
        assert out.lost and out.confidence < trk.cfg.recovery.min_confidence


@pytest.mark.slow
def test_initialisation_from_markers_and_shaft_finds_the_pose(world):
    kin, _cam, T_c_b, T_c_bminus, ren, _bench, _e = world
    for seed, t in ((5, 0.0), (6, 4.0)):
        trk = make_tracker(world, seed=seed)
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(seed))
        obs = trk.observe(left, right)
        A = kin.nb_pose(q_read)
        T_true = T_c_b @ kin.nb_pose(q_true)
        init = trk.initialiser
        hyps = np.concatenate(
            (init.marker_hypotheses(obs, q_read, jaw_read), init.shaft_hypotheses(obs, q_read))
        )
        errs = np.array([position_orientation_error(T_c_bminus @ h @ A, T_true) for h in hyps])
        near = (errs[:, 0] < 0.002) & (errs[:, 1] < np.radians(5.0))
        assert near.any()
        out = trk.update(obs, q_read, jaw_read, t)  # first frame: initialises
        assert out.initialised and not out.lost
        dp, dr = position_orientation_error(out.T_c_nb, T_true)
        assert dp < 0.005 and dr < np.radians(5.0)
        calibrated = position_orientation_error(T_c_bminus @ A, T_true)
        assert calibrated[0] > 0.05  # what E = I would give


@pytest.mark.slow
def test_initialisation_is_not_fooled_by_a_roll_flip(world):
    # at t = 10 s the cameras see two markers each and the shaft: a pose rolled ~100 deg about
    # the shaft, refined, explains half of the features, and on the coarse grid it outscores the
    # right pose (rank > 100) until both are refined (seeds 1 and 6). With seed 26 the refined
    # flip (8 of 14 expected features matched) outscores the refined right pose (8 of 8): the
    # candidate that explains enough goes first
    kin, cam, T_c_b, _T_c_bminus, _ren, bench, _e = world
    rcfg = dataclasses.replace(RenderConfig.from_yaml(), marker_jitter_px=bench.detection_noise_px)
    ren = StereoRenderer(kin, cam, rcfg)
    for seed in (1, 6, 26):
        trk = make_tracker(world, seed=seed + 1)
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, 10.0)
        left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(seed))
        out = trk.step(left, right, q_read, jaw_read, 0.0)
        assert out.initialised and out.confidence > 0.8
        dp, dr = position_orientation_error(out.T_c_tip, T_c_b @ kin.tip_pose(q_true))
        assert dp < 0.008 and dr < np.radians(10.0), (seed, dp, np.degrees(dr))


def test_distinct_hypotheses_suppress_near_copies_in_score_order(world):
    kin = world[0]
    trk = make_tracker(world)
    q = np.zeros(kin.n)
    q[2] = 0.12
    A_inv = inverse(kin.nb_pose(q))

    def hyp(dx, angle):  # a link-n_b pose dx [m] along x and turned by angle [rad] about z
        return exp6(np.array([dx, 0.0, 0.0, 0.0, 0.0, angle])) @ kin.nb_pose(q) @ A_inv

    cfg = trk.cfg.initialisation
    d, r = cfg.distinct_translation, cfg.distinct_rotation
    hyps = np.array(
        [
            hyp(0.0, 0.0),
            hyp(0.5 * d, 0.5 * r),  # near 0: suppressed
            hyp(2.0 * d, 0.0),  # far in position
            hyp(0.0, 2.0 * r),  # far in orientation
            hyp(0.0, 2.05 * r),  # near 3: suppressed
        ]
    )
    distinct = trk.initialiser.distinct
    assert distinct(hyps, np.arange(5), q, 10) == [0, 2, 3]
    assert distinct(hyps, np.array([1, 0, 4, 3, 2]), q, 10) == [1, 4, 2]
    assert distinct(hyps, np.arange(5), q, 2) == [0, 2]


def test_bad_input_raises_typed_errors(world):
    _kin, _cam, T_c_b, _T_c_bminus, ren, _bench, _e = world
    trk = make_tracker(world)
    q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, 0.0)
    left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(0))
    with pytest.raises(ShapeError):
        trk.step(left[:-1], right, q_read, jaw_read, 0.0)
    with pytest.raises(ImageError):
        trk.step(left.astype(np.float32), right, q_read, jaw_read, 0.0)
    with pytest.raises(ImageError):
        trk.step(left[..., 0], right, q_read, jaw_read, 0.0)
    with pytest.raises(ImageError):
        trk.step(np.zeros((0, 0, 3), np.uint8), right, q_read, jaw_read, 0.0)
    with pytest.raises(ShapeError):
        trk.step(left, right, q_read[:5], jaw_read, 0.0)
    with pytest.raises(NonFiniteError):
        trk.step(left, right, q_read, float("nan"), 0.0)
    trk.step(left, right, q_read, jaw_read, 1.0)
    with pytest.raises(OutOfOrderError):
        trk.step(left, right, q_read, jaw_read, 0.5)
    with pytest.raises(ConfigError, match=r"detection\.marker_open_kernel"):
        TrackerConfig.from_yaml().replace(detection__marker_open_kernel=4)
    with pytest.raises(ConfigError, match="unknown field"):
        TrackerConfig.from_yaml().replace(detection__no_such_key=1)


def test_reset_fit_recentres_a_lag_within_its_gate(world):
    """The sensor reset redraws particles around a one-step fit started at the particles' mean.
    A mean 0.6 mm (~4.4 px) off sideways, inside the fit's 6 px gate: the step lands within
    0.2 mm of the truth on three noise seeds (measured 0.04-0.07 mm; 1 px marker noise over
    the stereo markers). 2 mm (~15 px) off, beyond the gate, no marker is associated and the
    fit takes no step: the reset cannot help there, the likelihood's 15 px gate must."""
    kin, _cam, T_c_b, T_c_bminus, ren, _bench, _e = world
    q_true, jaw_true, q_read, jaw_read, E, c = truth(world, 0.0)
    trk = make_tracker(world)
    fc = trk.cfg.fit
    options = FitOptions(
        np.full(trk.cfg.particle_filter.reset_iterations, fc.gate),
        fc.huber,
        CorrectionPrior(c, fc.correction_prior_sigma),
    )
    p_true = (T_c_b @ kin.nb_pose(q_true))[:3, 3]
    for seed in (1, 2, 3):
        obs = trk.observe(*ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(seed)))
        for offset, within in ((0.0006, 0.0002), (0.002, None)):
            shift = np.eye(4)
            shift[0, 3] = offset  # across the optical axis
            E_off = inverse(T_c_bminus) @ shift @ T_c_bminus @ E
            fit = trk.fitter.fit(E_off, c, obs, q_read, jaw_read, options)
            p = (T_c_bminus @ fit.E @ kin.nb_pose(q_read))[:3, 3]
            if within is None:
                assert fit.information is None and np.allclose(fit.E, E_off), seed
            else:
                assert np.linalg.norm(p - p_true) < within, (seed, np.linalg.norm(p - p_true))


def test_outline_fit_pulls_the_jaw_outlines_onto_the_silhouette(world):
    """The fit with the jaw outlines (as the output filter runs it): started 2.0 deg off in
    wrist yaw and -2.9 deg in the jaw, the correction prior centred there, 5 steps, at 3, 12 and
    15 s. Without the outlines the markers leave the jaw at the prior (one jaw marker shows
    ``yaw -+ jaw / 2`` only), so the jaw error stays near the 2.9 deg start; with them it falls
    below half the start, and the yaw error is smaller than without."""
    _kin, cam, T_c_b, _T_c_bminus, ren, _bench, _e = world
    offset = np.array([0.0, 0.035, -0.05])
    trk = make_tracker(world)
    full = (0, 0, cam.width, cam.height)
    for t in (3.0, 12.0, 15.0):
        q_true, jaw_true, q_read, jaw_read, E, c = truth(world, t)
        left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(3))
        obs = dataclasses.replace(
            trk.observe(left, right),
            edges_left=edge_map(left, full, trk.cfg.detection),
            edges_right=edge_map(right, full, trk.cfg.detection),
        )
        err = {}
        for outline in (True, False):
            options = outline_fit(trk, c + offset, 5)
            if not outline:
                options = dataclasses.replace(options, outline=None)
            fit = trk.fitter.fit(E, c + offset, obs, q_read, jaw_read, options)
            err[outline] = np.abs(fit.c - c)
        assert err[True][2] < 0.5 * abs(offset[2]) < 0.5 * err[False][2], t
        assert err[True][1] < err[False][1], t


def test_outline_fit_takes_no_boundary_of_the_wrong_side(world):
    """A pose of the sample bag (mock PSM errors, t = 2 s: roll 41 deg), started 2.25 deg off in
    wrist yaw and -4.3 deg in the jaw, with the prior following the fit (8 fits of one step, as
    the sensor reset runs). An outline point inside the thin jaw must not be pulled onto its
    far side: the fit never ends further from the truth than it started."""
    kin, cam, T_c_b, T_c_bminus, ren, *_ = world
    p = load_yaml("mock_psm", node="mock_psm")
    q_true, jaw_true = np.array([0.076, 0.133, 0.131, 0.718, 0.204, 0.117]), 0.385
    q_read = q_true - np.array(p["reading_error"])
    jaw_read = jaw_true - p["jaw_reading_error"]
    E = lumped_transform(kin, q_read, q_true, inverse(T_c_bminus) @ T_c_b)
    c = np.concatenate((q_true[kin.n_out :] - q_read[kin.n_out :], [jaw_true - jaw_read]))
    start = c + np.radians([0.2, 2.25, -4.3])
    full = (0, 0, cam.width, cam.height)
    trk = make_tracker(world)
    for seed in (1, 2, 3):
        left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(seed))
        obs = dataclasses.replace(
            trk.observe(left, right),
            edges_left=edge_map(left, full, trk.cfg.detection),
            edges_right=edge_map(right, full, trk.cfg.detection),
        )
        E_k, c_k = E, start
        for _ in range(8):
            fit = trk.fitter.fit(E_k, c_k, obs, q_read, jaw_read, outline_fit(trk, c_k, 1))
            E_k, c_k = fit.E, fit.c
        assert abs(c_k[1] - c[1]) <= abs(start[1] - c[1]) + np.radians(0.1), seed
        assert abs(c_k[2] - c[2]) <= abs(start[2] - c[2]) + np.radians(0.1), seed


#: Tracker seeds of the 8 s runs below: one run's median is luck, three seeds pooled are not.
_RUN_SEEDS = (5, 6, 7)


@pytest.fixture(scope="module")
def runs(world):
    """8 s of the bench sequence per seed, with and without the jaw silhouettes (shipped
    settings otherwise).

    Returns ``{(seed, silhouettes): (tip orientation errors (240,), |yaw correction error|,
    |jaw correction error|, the tracker)}`` [rad].
    """
    kin, _cam, T_c_b, _T_c_bminus, ren, _bench, _e = world
    out = {}
    for seed in _RUN_SEEDS:
        for sil in (True, False):
            trk = make_tracker(world, seed=seed, likelihood__use_silhouette=sil)
            rng = np.random.default_rng(seed)
            ori, yaw, jaw = [], [], []
            for k in range(240):  # 8 s at 30 Hz
                t = k / 30
                q_true, jaw_true, q_read, jaw_read, _E, c = truth(world, t)
                est = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
                T_true = T_c_b @ kin.tip_pose(q_true)
                ori.append(position_orientation_error(est.T_c_tip, T_true)[1])
                yaw.append(abs(est.estimate.in_view_correction[1] - c[1]))
                jaw.append(abs(est.estimate.jaw_correction - c[2]))
            out[seed, sil] = (np.array(ori), np.array(yaw), np.array(jaw), trk)
    return out


def _pooled(runs, sil, column):
    """Median over 4-8 s of every seed's run (column 0 orientation, 1 yaw, 2 jaw) [rad]."""
    return float(np.median(np.concatenate([runs[s, sil][column][120:] for s in _RUN_SEEDS])))


@pytest.mark.slow
def test_drift_model_learns_the_joint_errors_and_tracks_the_moving_lumped_transform(world, runs):
    """On the bench sequence E moves ~1.6 mrad per frame; the tracker learns the joint errors
    that make it move, and keeps the tip orientation within the 1 deg target meanwhile (pooled
    over three seeds). The bounds on the fitted errors are what 8 s of this motion determine:
    +-0.1 rad of yaw turns the 0.46 rad pitch error by only ~2.6 deg, so pitch is loose (0.3
    rad); insertion (92 mm) and roll (0.79 rad) are seen directly (5 mm, 0.05 rad)."""
    e = world[-1]
    for seed in _RUN_SEEDS:
        trk = runs[seed, True][3]
        assert trk.drift is not None and trk.drift.active
        e_hat = trk.drift.e_hat
        assert abs(e_hat[1] - e[1]) < 0.3, seed
        assert abs(e_hat[2] - e[2]) < 0.005, seed
        assert abs(e_hat[3] - e[3]) < 0.05, seed
        assert trk.drift.noise_scale() < 0.3, seed
    assert _pooled(runs, True, 0) < np.radians(1.0)
    off = make_tracker(world, seed=5, drift__enabled=False)
    assert off.drift is None


@pytest.mark.slow
def test_jaw_silhouettes_separate_the_wrist_yaw_from_the_jaw(runs):
    """One jaw marker is seen at a time, so the markers mostly see yaw -+ jaw / 2; the jaw
    outlines fix both. With them, the pooled jaw and yaw errors meet the 1 deg target and the
    jaw error is less than half of that without them."""
    assert _pooled(runs, True, 2) < np.radians(1.0) and _pooled(runs, True, 1) < np.radians(1.0)
    assert _pooled(runs, True, 2) < 0.5 * _pooled(runs, False, 2)


def _late_start_up_medians(tcfg):
    """Cold starts at 10, 16 and 18 s of the bench trajectory (seeds 1-3), 1.5 s each: medians
    over the 9 runs of each run's median over 1.0-1.5 s, (orientation, yaw, jaw) [rad]."""
    bench = BenchConfig.from_yaml()
    ori, yaw, jaw = [], [], []
    for start in (10.0, 16.0, 18.0):
        for seed in (1, 2, 3):
            run = dataclasses.replace(
                bench, start_time=start, duration=1.5, occlusion_duration=0.0, seed=seed
            )
            a, *_ = simulate(run, tcfg)
            late = a[:, 0] >= 1.0
            ori.append(np.median(a[late, 2]))
            yaw.append(np.median(a[late, 4]))
            jaw.append(np.median(a[late, 5]))
    return np.median(ori), np.median(yaw), np.median(jaw)


@pytest.mark.slow
def test_start_up_corrections_leave_the_prior_as_the_jaws_show():
    """At a cold start the corrections sit at the prior (the readings, 2.9-3.4 deg off); once
    the jaws show, the shipped tracker has them within the 1 deg correction target and the tip
    orientation within the bench's 2 deg convergence threshold by 1.0-1.5 s (medians over nine
    starts: three trajectory times, three seeds)."""
    ori, yaw, jaw = _late_start_up_medians(TrackerConfig.from_yaml())
    bench = BenchConfig.from_yaml()
    assert ori < bench.converged_orientation
    assert yaw < np.radians(1.0) and jaw < np.radians(1.0)


# ---------------------------------------------------------------------- output filter
@pytest.mark.slow
def test_output_filter_takes_the_newly_seen_jaw_in_at_once(world):
    """At the bench's start one jaw is hidden until 0.93 s. Over 1.1-1.6 s the tip orientation
    error of the shipped tracker (the output filter's state) stays below the 2 deg convergence
    threshold on every seed, with a median below the 1 deg target."""
    kin, _cam, T_c_b, _T, ren, _bench, _e = world
    for seed in (1, 2, 3):
        trk = make_tracker(world, seed=seed)
        rng = np.random.default_rng(seed)
        ori = []
        for k in range(48):
            t = k / 30
            q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
            out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
            ori.append(position_orientation_error(out.T_c_tip, T_c_b @ kin.tip_pose(q_true))[1])
        late = np.array(ori[33:48])
        assert late.max() < np.radians(2.0) and np.median(late) < np.radians(1.0), seed


def _tracked_45_frames(world):
    """A seed-4 tracker after 1.5 s of the bench from 2 s: ``(tracker, render rng, last output,
    last readings)``."""
    _kin, _cam, T_c_b, _T, ren, _bench, _e = world
    trk = make_tracker(world, seed=4)
    rng = np.random.default_rng(4)
    for k in range(45):
        t = 2.0 + k / 30
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
    return trk, rng, out, q_read


@pytest.mark.slow
def test_output_filter_restarts_from_the_particles_when_they_disagree(world):
    """A filter state rolled 10 deg about the shaft is not followed: the particles' mean lies
    far beyond the gate, the filter restarts from it (forgetting the information it had) and is
    updated on the same frame (the start's covariance shrunk by the frame's features), and the
    estimate stays within 1 deg of the truth."""
    kin, _cam, T_c_b, _T, ren, _bench, _e = world
    trk, rng, out, q_read = _tracked_45_frames(world)
    E_f, c_f, P_f = trk.output_filter.state
    turn = np.eye(4)
    turn[:3, :3] = exp3(np.array([0.0, 0.0, np.radians(10.0)]))
    A = kin.nb_pose(q_read)  # the previous frame's link n_b: roll it about its own z
    trk.output_filter.set_state(E_f @ A @ turn @ inverse(A), c_f, P_f)
    t = 2.0 + 45 / 30
    q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
    out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
    of = trk.cfg.output_filter
    sigma0 = [of.sigma_translation] * 3 + [of.sigma_rotation] * 3
    var = np.diag(trk.output_filter.state[2])[:6]
    assert np.all(var < np.square(sigma0)) and np.trace(trk.output_filter.state[2]) > np.trace(P_f)
    err = position_orientation_error(out.T_c_tip, T_c_b @ kin.tip_pose(q_true))[1]
    assert err < np.radians(1.0)
    # the tool gone: lost, a finite estimate (the particles'), and the filter waits at its start
    for k in range(46, 49):
        t = 2.0 + k / 30
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        images = ren.render(q_true, jaw_true, T_c_b, rng, tool_visible=False)
        out = trk.step(*images, q_read, jaw_read, t)
        assert out.lost and np.all(np.isfinite(out.T_c_tip))
        np.testing.assert_allclose(np.diag(trk.output_filter.state[2])[:6], np.square(sigma0))


@pytest.mark.slow
def test_output_filter_is_kept_over_lagging_particles_when_it_explains_the_frame_better(world):
    """Particles moved 5 mm along the shaft (a cloud that lags at a low frame rate): the filter's
    update lies beyond the gate from their mean, the restart at that mean (whose own update finds
    no features 5 mm off: the mean itself) is scored against it on the frame, and the filter is
    kept: its information stays (no restart's wide covariance) and the estimate stays within 1 mm
    of the truth."""
    kin, _cam, T_c_b, _T, ren, _bench, _e = world
    trk, rng, out, q_read = _tracked_45_frames(world)
    _E_f, _c_f, P_f = trk.output_filter.state
    E_est = out.estimate.T_bminus_bplus
    A = kin.nb_pose(q_read)
    shift = np.eye(4)
    shift[2, 3] = 0.005
    E, c, _w = trk.particles
    trk.set_particles(E_est @ A @ shift @ inverse(A) @ inverse(E_est) @ E, c)
    t = 2.0 + 45 / 30
    q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
    out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
    assert np.trace(trk.output_filter.state[2]) < 2.0 * np.trace(P_f)
    assert position_orientation_error(out.T_c_tip, T_c_b @ kin.tip_pose(q_true))[0] < 0.001


@pytest.mark.parametrize("observed", [True, False])
def test_at_the_mock_psm_start_the_tracker_is_not_pulled_along_the_line_of_sight(world, observed):
    """The mock PSM's start pose, still, 2 s at 10 Hz, no detection noise: two wrist discs come
    out of the detector as one blob although their model ellipses lie 2 px apart. With the
    frame deciding such merges the tip is within 0.3 mm of the truth; with the model's merges
    alone (both discs matched to the one blob) it sits 1.8 mm nearer the camera."""
    kin, cam, T_c_b, T_c_bminus, _ren, _bench, _e = world
    mock = load_yaml("mock_psm", node="mock_psm")
    q_read, e = np.array(mock["initial_q"]), np.array(mock["reading_error"])
    jaw_read = mock["initial_jaw"]
    q_true, jaw_true = q_read + e, jaw_read + mock["jaw_reading_error"]
    cfg = TrackerConfig.from_yaml()
    if not observed:
        cfg = cfg.replace(
            likelihood__marker_merge_margin_observed=cfg.likelihood.marker_merge_margin
        )
    trk = LumpedErrorTracker(kin, cam, cfg, T_c_bminus, np.random.default_rng(2))
    ren = StereoRenderer(kin, cam, RenderConfig.from_yaml())
    rng = np.random.default_rng(1)
    for k in range(20):
        out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, k / 10)
    T_true = T_c_b @ kin.tip_pose(q_true)
    d = out.T_c_tip[:3, 3] - T_true[:3, 3]
    sight = T_true[:3, 3] / np.linalg.norm(T_true[:3, 3])
    if observed:
        assert np.linalg.norm(d) < 0.0003
    else:  # the premise: the bias the data-driven merge removes
        assert np.linalg.norm(d) > 0.001 and d @ sight < -0.001


@pytest.mark.slow
def test_at_6_hz_a_restart_of_the_output_filter_is_updated_on_its_frame():
    """The bench sequence at 6 Hz (a live tracker's rate next to the other nodes on 2 cores):
    the motion between frames is five times that at 30 Hz, the filter's update often lies beyond
    the gate from the particles' mean. With the restart updated on its frame and scored against
    the filter's update, the estimate stays within 3.5 mm over 1.5-5 s on every seed, 1 mm median
    (the particles' mean as the restart's estimate: 4.1 and 6.6 mm worst on seeds 1 and 2)."""
    bench = BenchConfig.from_yaml()
    tcfg = TrackerConfig.from_yaml()
    for seed in (1, 2, 3):
        a, *_ = simulate(dataclasses.replace(bench, rate=6.0, seed=seed, duration=5.0), tcfg)
        late = a[a[:, 0] >= 1.5, 1]  # tip position error [m]
        assert late.max() < 0.0035 and np.median(late) < 0.001, (seed, late.max())


@pytest.mark.slow
def test_output_filter_walk_is_scaled_only_while_the_drift_model_predicts_nothing(world):
    """``output_filter.walk_scale`` multiplies the filter's lumped random walk (not the
    corrections') until the drift model is active, then the walk is the particles' again."""
    kin, _cam, T_c_b, _T, ren, bench, _e = world
    scale = 6.0
    trk = make_tracker(world, seed=1, output_filter__walk_scale=scale)
    rng = np.random.default_rng(1)
    seen = set()
    t_prev = q_prev = None
    for k in range(45):
        t = k / bench.rate
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        # the prediction of this step uses the drift model as it is now (a fit may follow)
        active, noise_scale = trk.drift.active, trk.drift.noise_scale()
        trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
        if t_prev is not None:
            dq = q_read[: kin.n_out] - q_prev[: kin.n_out]
            base = state_walk_stds(*trk.motion.walk_stds(t - t_prev, dq, noise_scale))
            factor = 1.0 if active else scale
            walk = trk.output_filter.walk
            np.testing.assert_allclose(walk[:6], factor * base[:6], rtol=1e-12)
            np.testing.assert_allclose(walk[6:], base[6:], rtol=1e-12)
            seen.add(active)
        t_prev, q_prev = t, q_read
    assert seen == {False, True}  # both branches ran


def test_fits_expect_the_markers_fit_marker_min_cos_admits(world):
    """The Gauss-Newton fits match only markers facing the eye beyond ``fit.marker_min_cos``:
    at 1 none is expected and the fit takes no step; at 0.25 and at 0.05 it stays at the true
    state (within 0.5 deg and 0.5 mm) from there."""
    kin, _cam, T_c_b, _T, ren, _bench, _e = world
    q_true, jaw_true, q_read, jaw_read, E, c = truth(world, 2.0)
    left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(2))
    A = kin.nb_pose(q_read)
    for min_cos in (1.0, 0.25, 0.05):
        trk = make_tracker(world, fit__marker_min_cos=min_cos)
        obs = trk.observe(left, right)
        fit = trk.fitter.fit(
            E, c, obs, q_read, jaw_read, trk.fitter.refinement(trk.cfg.fit.iterations, c)
        )
        E_f, c_f, H = fit.E, fit.c, fit.information
        if min_cos == 1.0:
            assert H is None
            continue
        d = log6(inverse(E @ A) @ E_f @ A)
        assert H is not None
        assert np.linalg.norm(d[3:]) < np.radians(0.5) and np.linalg.norm(d[:3]) < 5e-4, d
        assert np.abs(c_f - c).max() < np.radians(1.0), np.degrees(c_f - c)


def test_search_in_chunks_finds_the_candidate_of_one_batch(world):
    """Scoring the hypotheses 300 at a time is the same search as all at once."""
    _kin, _cam, T_c_b, _T, ren, _bench, _e = world
    q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, 4.0)
    left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(6))
    results = []
    for chunk in (300, 10**6):
        trk = make_tracker(world, initialisation__score_chunk=chunk)
        results.append(trk.initialiser.best(trk.observe(left, right), q_read, jaw_read))
    (E_a, c_a, s_a), (E_b, c_b, s_b) = results
    np.testing.assert_allclose(E_a, E_b, atol=1e-9)
    np.testing.assert_allclose(c_a, c_b, atol=1e-9)
    assert s_a == pytest.approx(s_b, abs=1e-9)


@pytest.mark.slow
def test_a_weak_estimate_is_reinitialised_over_frames_not_in_one(world):
    """Particles turned half a turn about the shaft (the markers' near symmetry) with no bound
    on the roll error are weak, not lost: the re-initialisation search runs two units per frame
    over many frames, the tracker publishes an estimate every frame meanwhile, and the search's
    candidate replaces the turn. (With the configured bound the turn is implausible: the next
    test.)"""
    kin, _cam, T_c_b, _T, ren, _bench, _e = world
    e_max = list(TrackerConfig.from_yaml().lumped_bound.joint_error_max)
    e_max[3] = np.pi  # no bound on the roll
    trk = make_tracker(
        world,
        seed=4,
        recovery__reinit_after=0.0,
        recovery__min_confidence=0.0,
        lumped_bound__joint_error_max=tuple(e_max),
    )
    rng = np.random.default_rng(4)
    t0 = 2.0
    for k in range(10):  # converge first
        t = t0 + k / 30
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
    E, c, _w = trk.particles
    turn = np.eye(4)
    turn[:3, :3] = exp3(np.array([0.0, 0.0, np.pi]))
    A = kin.nb_pose(q_read)  # the last frame's link n_b: turn it about its own z (the shaft)
    trk.set_particles(E @ A @ turn @ inverse(A), c)
    trk.output_filter.clear()
    searching, errors = [], []
    for k in range(10, 70):
        t = t0 + k / 30
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
        assert np.all(np.isfinite(out.T_c_tip))
        searching.append(trk._search is not None)
        errors.append(position_orientation_error(out.T_c_tip, T_c_b @ kin.tip_pose(q_true))[1])
        if trk.reinits:
            break
    assert np.degrees(errors[0]) > 90.0  # the turn held at first
    assert trk.reinits == 1 and trk.reinit_attempts == 1
    assert sum(searching) >= 10  # spread over frames
    assert np.degrees(errors[-1]) < 10.0


def test_a_half_turn_is_implausible_never_output_and_searched_at_once(world):
    """The same half turn with the configured bound (roll error <= 90 deg): the turned estimate
    is implausible (violation > 1), so the tracker turns it back about its shaft on that frame
    (``recovery.twin_turns``, before any search); the plausible twin replaces the turn there,
    and every estimate the tracker outputs as not lost is within 10 deg."""
    kin, _cam, T_c_b, _T, ren, _bench, _e = world
    trk = make_tracker(world, seed=4)
    rng = np.random.default_rng(4)
    t0 = 2.0
    for k in range(10):  # converge first
        t = t0 + k / 30
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
    assert out.plausible and out.bound_violation < 1.0
    E, c, _w = trk.particles
    turn = np.eye(4)
    turn[:3, :3] = exp3(np.array([0.0, 0.0, np.pi]))
    A = kin.nb_pose(q_read)
    assert not trk.bound.check(E[0] @ A @ turn @ inverse(A), q_read).plausible
    trk.set_particles(E @ A @ turn @ inverse(A), c)
    trk.output_filter.clear()
    attempts = trk.reinit_attempts
    for k in range(10, 25):
        t = t0 + k / 30
        q_true, jaw_true, q_read, jaw_read, _E, _c = truth(world, t)
        out = trk.step(*ren.render(q_true, jaw_true, T_c_b, rng), q_read, jaw_read, t)
        err = position_orientation_error(out.T_c_tip, T_c_b @ kin.tip_pose(q_true))[1]
        if k == 10:  # turned back and replaced on the first turned frame
            assert trk.reinit_attempts == attempts + 1 and out.initialised
        if not out.lost:
            assert out.plausible and np.degrees(err) < 10.0, np.degrees(err)
    assert not out.lost and np.degrees(err) < 10.0
