"""A second hypothesis turned about the shaft: ambiguity flagged, covariance, gate, switch."""

import dataclasses

import numpy as np
import pytest

from rcm_control.bench.tracker import BenchConfig, reading_errors, true_joints
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse, position_orientation_error
from rcm_control.lumped_error import lumped_transform
from rcm_control.supervisor import Confidence, ConfidenceConfig, ConfidenceGate
from rcm_control.tracking.confidence import ConvergenceThresholds, tracker_confidence
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.features import Observation
from rcm_control.tracking.render import RenderConfig, StereoRenderer
from rcm_control.tracking.tracker import LumpedErrorTracker

#: A frame where both jaws, the wrist and the roll markers show (bench time [s]).
T_FRAME = 6.0
THRESHOLDS = ConvergenceThresholds(0.002, 0.02)
GATE = ConfidenceConfig(
    confidence_reached_pos_std_m=0.002,
    confidence_reached_rot_std_rad=0.03,
    confidence_hold_pos_std_m=0.01,
    confidence_hold_rot_std_rad=0.1,
    confidence_timeout_s=0.2,
    confidence_before_covariance="withhold",
)


@pytest.fixture(scope="module")
def scene():
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    bench = BenchConfig.from_yaml()
    e = reading_errors(bench, kin)
    q_true, jaw_true = true_joints(bench, T_FRAME)
    q, jaw = q_true - e, jaw_true - bench.jaw_error
    E = lumped_transform(kin, q, q_true, inverse(T_c_bminus) @ T_c_b)
    c = np.concatenate((e[kin.n_out :], [bench.jaw_error]))
    rcfg = dataclasses.replace(RenderConfig.from_yaml(), marker_jitter_px=0.0)
    left, right = StereoRenderer(kin, cam, rcfg).render(
        q_true, jaw_true, T_c_b, np.random.default_rng(0)
    )
    A = kin.nb_pose(q)
    E_flip = E @ A @ np.diag([-1.0, -1.0, 1.0, 1.0]) @ inverse(A)
    return kin, cam, T_c_bminus, q, jaw, E, c, E_flip, (left, right)


def _tracker(scene, kin=None, **overrides):
    kin_0, cam, T_c_bminus, *_ = scene
    cfg = TrackerConfig.from_yaml().replace(likelihood__use_silhouette=False, **overrides)
    kin = kin_0 if kin is None else kin
    return LumpedErrorTracker(kin, cam, cfg, T_c_bminus, np.random.default_rng(3))


def _roll_markers_only(kin):
    """The tool with only its four shaft markers: a set the half turn maps onto itself."""
    markers = tuple(m for m in kin.markers if m.link == kin.n_out)
    assert len(markers) == 4
    return PsmKinematics(
        list(kin.joints[:3]),
        list(kin.joints[3:]),
        kin.tooltip_offset,
        n_out_of_view=kin.n_out,
        jaw=kin.jaw,
        markers=markers,
        shaft=kin.shaft,
    )


def _markers(trk, E, c, q, jaw):
    """The markers state ``(E, c)`` shows, per eye (noise-free)."""
    view = trk.projection.view(E[None], c[None], q, jaw)
    out = []
    for offset in (0.0, trk.cam.baseline):
        uv, vis = trk.projection.expected(view, offset)
        out.append(uv[0][vis[0]])
    return out


def _observation(trk, scene, states):
    """The rendered frame's shaft lines with the markers of every state in ``states``."""
    _kin, _cam, _T, q, jaw, *_rest, images = scene
    lines = trk.observe(*images)
    per_state = [_markers(trk, E, c, q, jaw) for E, c in states]
    left = np.concatenate([m[0] for m in per_state])
    right = np.concatenate([m[1] for m in per_state])
    return Observation(left, right, lines.lines_left, lines.lines_right)


def _run(trk, scene, obs, frames):
    """Start the tracker at the true state, then ``frames`` updates on ``obs`` at 30 Hz."""
    _kin, _cam, _T, q, jaw, E, c, *_ = scene
    N = trk.cfg.particle_filter.num_particles
    out = trk.update(obs, q, jaw, 0.0)
    trk.set_particles(np.broadcast_to(E, (N, 4, 4)), np.broadcast_to(c, (N, len(c))))
    trk.output_filter.clear()
    return [trk.update(obs, q, jaw, (k + 1) / 30.0) for k in range(frames)] or [out]


def test_features_both_hypotheses_explain_make_the_estimate_ambiguous_and_the_gate_withhold(
    scene,
):
    # the shaft markers alone: the half turn shows the same features (no prior: it would
    # exclude the half turn)
    kin, _cam, _T, _q, _jaw, E, c, _E_flip, _images = scene
    trk = _tracker(scene, _roll_markers_only(kin), prior__enabled=False)
    obs = _observation(trk, scene, [(E, c)])
    outs = _run(trk, scene, obs, 8)
    assert outs[-1].ambiguous and outs[-1].alternative is not None
    conf = tracker_confidence(trk, THRESHOLDS)
    assert conf.ambiguous and conf.status == "ambiguous" and not conf.converged
    assert conf.rotation_std_rad > np.radians(60.0)
    gate = ConfidenceGate(GATE)
    gate.on_covariance(conf.covariance.reshape(36), 0.0)
    assert gate.check(0.0)[0] is Confidence.HOLD


def test_features_of_one_hypothesis_are_not_ambiguous(scene):
    _kin, _cam, _T, _q, _jaw, E, c, _E_flip, _images = scene
    trk = _tracker(scene, prior__enabled=False)
    outs = _run(trk, scene, _observation(trk, scene, [(E, c)]), 8)
    assert not any(o.ambiguous for o in outs)
    assert tracker_confidence(trk, THRESHOLDS).status != "ambiguous"


def test_the_evidence_for_the_other_hypothesis_moves_the_tracker_there(scene):
    kin, _cam, _T, q, _jaw, _E, c, E_flip, _images = scene
    trk = _tracker(scene, prior__enabled=False)
    outs = _run(trk, scene, _observation(trk, scene, [(E_flip, c)]), 12)
    A = kin.nb_pose(q)
    _dp, dr = position_orientation_error(outs[-1].estimate.T_bminus_bplus @ A, E_flip @ A)
    assert dr < np.radians(10.0), np.degrees(dr)


def test_with_the_prior_a_half_turn_the_joint_bounds_exclude_is_never_taken(scene):
    kin, _cam, _T, q, _jaw, E, c, E_flip, _images = scene
    trk = _tracker(scene)
    for states in ([(E_flip, c)], [(E, c), (E_flip, c)]):
        outs = _run(trk, scene, _observation(trk, scene, states), 8)
        A = kin.nb_pose(q)
        for o in outs:
            assert trk.prior.inside(o.estimate.T_bminus_bplus[None], q)[0]
            _dp, dr = position_orientation_error(o.estimate.T_bminus_bplus @ A, E @ A)
            assert dr < np.radians(90.0)
