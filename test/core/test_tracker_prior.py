"""The bound on the lumped transform (rcm_control.tracking.prior) and the tracker inside it."""

import dataclasses

import numpy as np
import pytest

from rcm_control.bench.tracker import BenchConfig, reading_errors, true_joints
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6, inverse
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.prior import LumpedPrior
from rcm_control.tracking.projection import perturb
from rcm_control.tracking.render import RenderConfig, StereoRenderer
from rcm_control.tracking.tracker import LumpedErrorTracker


@pytest.fixture(scope="module")
def world():
    kin = PsmKinematics.from_config()
    cfg = TrackerConfig.from_yaml()
    T_c_b, T_c_bminus = load_hand_eye()
    return kin, cfg, LumpedPrior(kin, cfg.prior), inverse(T_c_bminus) @ T_c_b


def _readings(rng, kin, n):
    """``n`` random readings inside the joint limits (insertion where the tool is in front)."""
    lo, hi = kin.lower.copy(), kin.upper.copy()
    lo[2], hi[2] = 0.08, 0.2
    return rng.uniform(lo, hi, size=(n, kin.n)) * 0.8


def _half_turn(kin, q, E):
    """``E`` with link n_b turned half a turn about the shaft (z of link n_b)."""
    A = kin.nb_pose(q)
    Rz = np.diag([-1.0, -1.0, 1.0, 1.0])
    return E @ A @ Rz @ inverse(A)


def test_link_poses_match_the_kinematics(world):
    kin, _cfg, prior, _H = world
    q = _readings(np.random.default_rng(0), kin, 5)
    P = prior.link_poses(q[:, : kin.n_out])
    for k in range(5):
        np.testing.assert_allclose(P[k], kin.link_poses(q[k])[1 : kin.n_out + 1], atol=1e-12)


def test_estimates_from_errors_inside_the_box_are_inside_and_kept(world):
    kin, cfg, prior, H = world
    rng = np.random.default_rng(1)
    bound = np.array(cfg.prior.joint_error_bound)
    for q in _readings(rng, kin, 6):
        e = np.zeros(kin.n)
        # corners and interior of the box, each with the configured hand-eye error
        signs = rng.choice([-1.0, 1.0], size=(20, kin.n_out))
        scales = np.concatenate((np.ones((4, 1)), rng.uniform(0.0, 1.0, size=(16, 1))))
        E = []
        for s, f in zip(signs, scales, strict=True):
            e[: kin.n_out] = s * f * bound
            E.append(lumped_transform(kin, q, q + e, H))
        E = np.array(E)
        sol = prior.solve(E, q)
        assert sol.inside.all(), sol.excess
        E_p, moved = prior.project(E, q)
        assert not moved.any()
        np.testing.assert_array_equal(E_p, E)


def test_a_half_turn_about_the_shaft_is_outside_and_projected_onto_the_bound(world):
    kin, cfg, prior, H = world
    assert cfg.prior.joint_error_bound[3] < np.pi  # the roll bound the test is about
    rng = np.random.default_rng(2)
    for q in _readings(rng, kin, 6):
        e = np.zeros(kin.n)
        e[: kin.n_out] = rng.uniform(-0.5, 0.5, kin.n_out) * np.array(cfg.prior.joint_error_bound)
        E = lumped_transform(kin, q, q + e, H)
        flipped = _half_turn(kin, q, E)
        sol = prior.solve(flipped[None], q)
        assert not sol.inside[0]
        # at least 180 - 90 - 45 deg of rotation no error in the box can explain
        assert sol.rotation[0] > np.radians(40.0), np.degrees(sol.rotation[0])
        E_p, moved = prior.project(flipped[None], q)
        assert moved[0] and prior.inside(E_p, q)[0]


def test_errors_just_beyond_the_box_or_the_hand_eye_bound_are_outside(world):
    kin, cfg, prior, _H = world
    q = _readings(np.random.default_rng(3), kin, 1)[0]
    bound = np.array(cfg.prior.joint_error_bound)
    for j in np.flatnonzero(bound > 0.0):
        e = np.zeros(kin.n)
        e[j] = 1.5 * bound[j]
        if j == kin.insertion_index:  # insertion beyond its bound: only along the shaft
            e[j] = bound[j] + 2.0 * cfg.prior.hand_eye_translation_bound
        E = lumped_transform(kin, q, q + e, np.eye(4))
        assert not prior.inside(E[None], q)[0], kin.joint_names[j]
    # the hand-eye part: what no joint error in the box can make. A rotation about the yaw
    # axis (yaw is taken as exact) and a shift of the base normal to the shaft
    poses = prior.link_poses(q[None, : kin.n_out])[0]
    yaw_axis, shaft = poses[0, :3, 2], poses[-1, :3, 2]
    normal = np.cross(shaft, [1.0, 0.0, 0.0])
    normal /= np.linalg.norm(normal)
    for factor, inside in ((0.9, True), (1.5, False)):
        rot = exp6(
            np.concatenate((np.zeros(3), factor * cfg.prior.hand_eye_rotation_bound * yaw_axis))
        )
        shift = exp6(
            np.concatenate((factor * cfg.prior.hand_eye_translation_bound * normal, np.zeros(3)))
        )
        assert prior.inside(np.array([rot, shift]), q).tolist() == [inside, inside], factor


def test_a_cloud_around_a_state_is_solved_as_each_state_alone(world):
    kin, cfg, prior, H = world
    rng = np.random.default_rng(4)
    q = _readings(rng, kin, 1)[0]
    e = np.zeros(kin.n)
    e[: kin.n_out] = 0.5 * np.array(cfg.prior.joint_error_bound)
    E0 = lumped_transform(kin, q, q + e, H)
    xi = rng.normal(size=(200, 6)) * np.array([1e-3] * 3 + [1.5e-2] * 3)
    E = perturb(np.broadcast_to(E0, (200, 4, 4)), kin.nb_pose(q), xi)
    cloud = prior.solve(E, q)
    alone = LumpedPrior(kin, dataclasses.replace(cfg.prior, warm_start=False)).solve(E, q)
    # the warm start may leave a state a little farther from its best errors, never inside
    # when the full solve finds it outside
    assert np.all(cloud.excess >= alone.excess - 1e-3)
    assert np.all(cloud.inside <= alone.inside)
    assert np.mean(np.abs(cloud.excess - alone.excess) < 0.02) > 0.95
    E_p, _ = prior.project(E, q)
    assert prior.inside(E_p, q).all()


def test_joint_bound_without_one_value_per_out_of_view_joint_is_a_config_error(world):
    kin, cfg, _prior, _H = world
    with pytest.raises(ConfigError) as err:
        LumpedPrior(kin, dataclasses.replace(cfg.prior, joint_error_bound=(0.1, 0.2)))
    assert err.value.value == (0.1, 0.2)


def _sweep(starts, duration, flip_after=None, seed=0):
    """Cold starts of the bench sequence; every frame's ``(prior, q_read, estimate E)``.

    ``flip_after``: after that many frames the particles are replaced by the estimate turned a
    half turn about the shaft (a tracker that locked onto the wrong hypothesis).
    """
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    bench = BenchConfig.from_yaml()
    rcfg = dataclasses.replace(RenderConfig.from_yaml(), marker_jitter_px=bench.detection_noise_px)
    ren = StereoRenderer(kin, cam, rcfg)
    e = reading_errors(bench, kin)
    out = []
    for i, start in enumerate(starts):
        trk = LumpedErrorTracker(
            kin, cam, TrackerConfig.from_yaml(), T_c_bminus, np.random.default_rng(seed + i)
        )
        rng = np.random.default_rng(seed + 100 + i)
        for k in range(round(duration * bench.rate)):
            t = k / bench.rate
            q_true, jaw_true = true_joints(bench, start + t)
            q_read, jaw_read = q_true - e, jaw_true - bench.jaw_error
            left, right = ren.render(q_true, jaw_true, T_c_b, rng)
            res = trk.step(left, right, q_read, jaw_read, t)
            out.append((trk.prior, q_read, res.estimate.T_bminus_bplus))
            if flip_after is not None and k == flip_after:
                E, c, _w = trk.particles
                trk.set_particles(_half_turn(kin, q_read, E[0]) @ inverse(E[0]) @ E, c)
    return out


def test_no_estimate_outside_the_bound_leaves_the_tracker_after_a_half_turn():
    frames = _sweep((10.0,), 0.2, flip_after=2)
    assert frames and all(p is not None for p, _q, _E in frames)
    assert all(p.inside(E[None], q)[0] for p, q, E in frames)


@pytest.mark.slow
def test_no_estimate_outside_the_bound_leaves_the_tracker_from_every_sweep_start():
    bench = BenchConfig.from_yaml()
    for flip in (None, 3):
        frames = _sweep(bench.startup_starts, 0.4, flip_after=flip, seed=10)
        assert all(p.inside(E[None], q)[0] for p, q, E in frames)
