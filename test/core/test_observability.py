"""Information bound of the in-view corrections (rcm_control.tracking.observability)."""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import least_squares

from rcm_control.bench.tracker import (
    BenchConfig,
    reading_errors,
    startup_information,
    true_joints,
)
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.observability import (
    CorrectionInformation,
    FeatureNoise,
    FilteredReference,
)
from rcm_control.tracking.projection import perturb
from rcm_control.tracking.render import StereoRenderer
from rcm_control.tracking.tracker import LumpedErrorTracker

#: Monte Carlo fits of the scatter test ...
N_FITS = 300
#: ... with the noise (and the prior) scaled down by this: the fit's linear regime, where the
#: Cramer-Rao bound is reached (at full noise the weak wrist yaw is 1 deg off, and bends).
SCALE = 0.1


@pytest.fixture(scope="module")
def world():
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    bench = BenchConfig.from_yaml()
    tracker = LumpedErrorTracker(
        kin, cam, TrackerConfig.from_yaml(), T_c_bminus, np.random.default_rng(0)
    )
    e = reading_errors(bench, kin)
    return kin, cam, T_c_b, T_c_bminus, bench, tracker, StereoRenderer(kin, cam), e


def frame(world, t):
    kin, _cam, T_c_b, T_c_bminus, bench, _trk, _ren, e = world
    q_true, jaw_true = true_joints(bench, t)
    q_read, jaw_read = q_true - e, jaw_true - bench.jaw_error
    E = lumped_transform(kin, q_read, q_true, inverse(T_c_bminus) @ T_c_b)
    c = np.concatenate((e[kin.n_out :], [bench.jaw_error]))
    return E, c, q_read, jaw_read, q_true, jaw_true


@pytest.mark.slow
def test_fisher_information_predicts_the_scatter_of_a_least_squares_fit(world):
    """The Cramer-Rao covariance of one frame equals the scatter of an independent nonlinear
    fit (scipy least squares on noisy features, with the prior as a pseudo-observation), to
    Monte Carlo precision."""
    kin, _cam, T_c_b, _T, _bench, trk, ren, _e = world
    noise = FeatureNoise(1.0, 0.8, 0.005, 1.0)
    info = CorrectionInformation(trk, ren, noise)
    E, c, q_read, jaw_read, q_true, jaw_true = frame(world, 6.0)
    F = info.frame_information(E, c, q_read, jaw_read, q_true, jaw_true, T_c_b)
    prior = np.zeros((9, 9))
    prior[6:, 6:] = info.prior
    cov = np.linalg.inv(F + prior)
    drawn = info.drawn_markers(q_true, jaw_true, T_c_b)
    outline = info.outline_normals(E, c, q_read, jaw_read)
    theta_ref = info.line_angles(E, q_read)
    A = kin.nb_pose(q_read)

    def feats(x):
        Ex = perturb(E[None], A, x[None, :6])
        return info.features(Ex, (c + x[6:])[None], q_read, jaw_read, drawn, outline, theta_ref)[0]

    f0 = feats(np.zeros(9))
    sig_c = np.sqrt(np.diag(info.prior)) ** -1
    rng = np.random.default_rng(7)
    fits = []
    for _ in range(N_FITS):
        y = f0 + SCALE * rng.normal(size=f0.shape)  # whitened features: unit noise, scaled
        c_prior = SCALE * rng.normal(size=3) * sig_c  # the prior as a pseudo-observation

        def res(x, y=y, c_prior=c_prior):
            return np.concatenate((feats(x) - y, (x[6:] - c_prior) / sig_c)) / SCALE

        fit = least_squares(res, np.zeros(9), x_scale=1e-3 * SCALE, xtol=1e-12, ftol=1e-12)
        fits.append(fit.x)
    spread = np.cov(np.array(fits).T) / SCALE**2
    ratio = np.diag(spread) / np.diag(cov)
    # 300 samples: variance ratios in the chi-square 99 % band [0.80, 1.22], widened a little
    assert (ratio > 0.75).all() and (ratio < 1.3).all(), ratio


def test_unknown_lumped_transform_never_adds_information(world):
    """The Schur complement (lumped transform free) is below the known-transform block."""
    _kin, _cam, T_c_b, _T, _bench, trk, ren, _e = world
    info = CorrectionInformation(trk, ren, FeatureNoise(1.0, 0.8, 0.005, 1.0))
    for t in (0.0, 3.0, 9.0):
        info.add(info.frame_information(*frame(world, t), T_c_b))
    assert info.frames == 3
    eig = np.linalg.eigvalsh(info.known_E - info.free_E)
    assert eig.min() > -1e-6 * np.abs(eig).max()
    assert np.trace(info.free_E) < np.trace(info.known_E)


@pytest.mark.slow
def test_a_hidden_jaw_leaves_the_closed_form_of_a_rank_one_observation(world):
    """From t = 8 s one jaw (link n + 2) is behind the other and shows neither marker nor
    outline: only the other jaw's angle, yaw + jaw / 2, is seen. With the prior N(0, s^2 I)
    the MAP yaw is then 0.8 (yaw + jaw / 2), whatever the noise, and the bound on the tip
    orientation tends to |yaw - 0.8 (yaw + jaw / 2)|: 1.72 deg for the bench's errors."""
    _kin, _cam, _T_c_b, _T, bench, _trk, _ren, _e = world
    run = dataclasses.replace(bench, start_time=8.0, duration=1.5)
    _t, known, free, tracked = startup_information(run, TrackerConfig.from_yaml())
    yaw, jaw = bench.in_view_error[1], bench.jaw_error
    closed_form = abs(yaw - 0.8 * (yaw + 0.5 * jaw))
    assert np.degrees(closed_form) == pytest.approx(1.72, abs=0.01)
    assert np.degrees(known[-1]) == pytest.approx(np.degrees(closed_form), abs=0.05)
    assert (free >= known - 1e-12).all()
    # tracking the lumped transform with the tracker's random walk does not move that limit
    assert np.degrees(tracked[-1]) == pytest.approx(np.degrees(closed_form), abs=0.1)
    # at the bench's own start the hidden jaw shows within the first second and 1.5 s pin it;
    # with the lumped transform's own error kept, the filter reference is below 1 deg by 1 s
    run0 = dataclasses.replace(bench, start_time=0.0, duration=1.5)
    t0, known0, _, tracked0 = startup_information(run0, TrackerConfig.from_yaml())
    assert np.degrees(known0[t0 <= 0.6]).min() > 1.0
    assert np.degrees(known0[-1]) < 0.2
    assert np.degrees(tracked0[t0 <= 0.9]).min() > 1.0
    assert np.degrees(tracked0[np.searchsorted(t0, 1.0)]) < 1.0


def test_filtered_reference_with_a_pinned_lumped_transform_is_the_known_transform_one(world):
    """A lumped transform known to 1e-9 that does not move: the filter's bias and noise
    telescope to the batch MAP's, so its RMS equals the known-transform reference, frame by
    frame (0, 0.5, 1 s of the bench start)."""
    _kin, _cam, T_c_b, _T, _bench, trk, ren, _e = world
    info = CorrectionInformation(trk, ren, FeatureNoise(1.0, 0.8, 0.005, 1.0))
    c = frame(world, 0.0)[1]
    sigma_c = trk.cfg.fit.correction_prior_sigma
    ref = FilteredReference(info, np.array([1e-9] * 6 + [sigma_c] * 3), c)
    # the same frames with a lumped transform to be found (10 mm, 3 deg) leave more error
    loose = FilteredReference(info, np.array([0.01] * 3 + [0.05] * 3 + [sigma_c] * 3), c)
    for k, t in enumerate((0.0, 0.5, 1.0)):
        E, c, q_read, jaw_read, q_true, jaw_true = frame(world, t)
        F = info.frame_information(E, c, q_read, jaw_read, q_true, jaw_true, T_c_b)
        info.add(F)
        for r in (ref, loose):
            r.step(F, None if k == 0 else np.zeros(9))
        known = info.orientation_rms(q_read, c, known_E=True)
        assert ref.orientation_rms(q_read, c) == pytest.approx(known, rel=1e-6, abs=1e-9)
        assert loose.orientation_rms(q_read, c) > 1.05 * known


def test_feature_noise_is_validated():
    with pytest.raises(ConfigError, match="information_lumped_sigma"):
        dataclasses.replace(BenchConfig.from_yaml(), information_lumped_sigma=(0.01,))
    with pytest.raises(ConfigError, match="outline_px"):
        FeatureNoise(1.0, 0.8, 0.005, 0.0)
    with pytest.raises(ConfigError, match="marker_px"):
        FeatureNoise(float("nan"), 0.8, 0.005, 1.0)
