"""The renderer's mismatched tool (rcm_control.tracking.render.ToolMismatch)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from rcm_control.bench.tracker import (
    BenchConfig,
    mismatch_table,
    roll_sweep,
    simulate,
    true_joints,
)
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.model import ToolModel
from rcm_control.tracking.render import StereoRenderer, ToolMismatch


@pytest.fixture(scope="module")
def setup():
    kin = PsmKinematics.from_config()
    return kin, StereoCamera.from_config(), load_hand_eye()[0], ToolMismatch.from_yaml()


def test_the_drawn_tool_differs_from_the_model_by_the_configured_amounts(setup):
    kin, _cam, _T, mm = setup
    drawn, radii, aspect = mm.tool(kin)
    assert drawn.shaft.radius == pytest.approx(kin.shaft.radius * mm.shaft_radius_scale)
    p0 = np.array([m.position for m in kin.markers])
    p1 = np.array([m.position for m in drawn.markers])
    on_shaft = np.array([m.link == kin.n_out for m in kin.markers])
    p0[on_shaft, :2] *= mm.shaft_radius_scale  # the shaft markers on the thicker surface
    shift = p1 - p0
    assert np.all(np.linalg.norm(shift, axis=1) <= mm.marker_shift + 1e-12)
    assert np.linalg.norm(shift, axis=1).max() > 0.5 * mm.marker_shift
    normals = ToolModel(kin).marker_normals  # moved along the surface: normal to the normal
    assert np.abs(np.einsum("mi,mi->m", shift, normals)).max() < 1e-12
    lo, hi = mm.marker_radius_range
    assert np.all((radii >= lo) & (radii <= hi))
    jaws = np.array([m.link > kin.n for m in kin.markers])
    assert np.all(aspect[jaws] == mm.jaw_marker_aspect) and np.all(aspect[~jaws] == 1.0)
    # the joints are the model's: the same tool-tip pose
    q = np.array([0.1, -0.1, 0.12, 0.3, 0.2, -0.2])
    np.testing.assert_allclose(drawn.tip_pose(q), kin.tip_pose(q), atol=1e-12)
    with pytest.raises(ConfigError):
        dataclasses.replace(mm, marker_radius_range=(0.001, 0.0005))


def test_the_mismatched_frame_shows_a_thicker_shaft_and_specular_streaks(setup):
    kin, cam, T_c_b, mm = setup
    q, jaw = true_joints(BenchConfig.from_yaml(), 6.0)
    plain = StereoRenderer(kin, cam).render(q, jaw, T_c_b, np.random.default_rng(0))[0]
    other = StereoRenderer(kin, cam, None, mm).render(q, jaw, T_c_b, np.random.default_rng(0))[0]
    no_streak = dataclasses.replace(mm, specular_gain=0.0)
    dull = StereoRenderer(kin, cam, None, no_streak).render(
        q, jaw, T_c_b, np.random.default_rng(0)
    )[0]
    dark = lambda img: int(np.sum(img.max(axis=2) < 60))  # noqa: E731  the black shaft's pixels
    assert dark(dull) > dark(plain)  # the thicker shaft (the streaks aside)
    bright = lambda img: int(np.sum(img.min(axis=2) > 235))  # noqa: E731  near-white pixels
    assert bright(other) > bright(dull) + 20


def test_a_half_turn_of_the_particles_is_never_output_and_kept_only_without_the_bound():
    """--roll-sweep's turn: particles turned half a turn about the shaft after frame 0 give an
    implausible estimate (a roll error beyond the 90 deg bound), which the tracker never outputs:
    it searches at once, and every estimate it does output is within 20 deg. With a roll bound
    of pi (no bound on the roll) the same start keeps the half turn: the bound is what rejects it.
    """
    bench = dataclasses.replace(
        BenchConfig.from_yaml(), duration=0.5, rate=30.0, occlusion_duration=0.0
    )
    tcfg = TrackerConfig.from_yaml()
    plain, *_ = simulate(bench, tcfg)
    turned, *_ = simulate(bench, tcfg, None, None, math.pi)
    assert len(plain) == len(turned) == 15
    np.testing.assert_array_equal(plain[0], turned[0])  # frame 0 is before the turn
    assert plain[1, 2] < math.radians(20.0), math.degrees(plain[1, 2])
    assert np.all(turned[1:, 2] < math.radians(20.0)), np.degrees(turned[:, 2])
    e_max = list(tcfg.lumped_bound.joint_error_max)
    e_max[3] = math.pi
    unbounded = tcfg.replace(lumped_bound__joint_error_max=tuple(e_max))
    short = dataclasses.replace(bench, duration=2.0 / 30.0)
    kept, *_ = simulate(short, unbounded, None, None, math.pi)
    assert kept[1, 2] > math.radians(150.0), math.degrees(kept[1, 2])


def test_no_start_of_a_roll_sweep_outputs_an_estimate_outside_the_bound():
    """The sweep on the mismatched tool (starts at 0, 10 and 18 s, turned by 0, 90 and 180 deg,
    0.4 s each): no frame the tracker outputs (not lost) has a bound violation above 1. (Without
    the bound's verdict on the output the half-turn starts would output the turn: the test of
    --roll-sweep's turn above.)"""
    bench = dataclasses.replace(
        BenchConfig.from_yaml(),
        startup_starts=(0.0, 10.0, 18.0),
        roll_sweep_duration=0.4,
        startup_target=0.2,
    )
    sweep = roll_sweep(bench, TrackerConfig.from_yaml(), ToolMismatch.from_yaml())
    assert len(sweep["runs"]) == 9
    assert sweep["implausible_output_frames"] == 0
    assert all(r["implausible_output_frames"] == 0 for r in sweep["runs"])


def test_the_mismatch_table_counts_the_half_turn_starts_among_the_wrong_ones(tmp_path):
    def figures(sweep):
        return {
            "tip_position_error_mm": {"median": 0.8, "p95": 3.0},
            "tip_orientation_error_deg": {"median": 2.6, "p95": 9.5},
            "lost_outside_occlusion": 0.1,
            "tracker_cpu_rate_hz": 19.0,
            "roll_sweep": sweep,
        }

    run = lambda offset, wrong: {"roll_offset_deg": offset, "wrong_hypothesis": wrong}  # noqa: E731
    runs = [run(0.0, False), run(90.0, True), run(180.0, True), run(180.0, False)]
    sweep = {
        "runs": runs,
        "wrong_hypotheses": 2,
        "worst_rotation_error_after_target_deg": 179.9,
        "wrong_hypotheses_output": 1,
        "worst_output_rotation_error_after_target_deg": 25.0,
    }
    (tmp_path / "mismatch_before.json").write_text(json.dumps(figures(sweep)))
    (tmp_path / "mismatch_calibrated.json").write_text(json.dumps(figures(None)))
    rows = mismatch_table(tmp_path / "mismatch_before.json").splitlines()
    assert len(rows) == 4  # head, rule, the two files present (no mismatch_nominal.json)
    cells = [c.strip() for c in rows[2].split("|")[1:-1]]
    assert cells[1:6] == ["0.80", "3.00", "2.60", "9.50", "10.0"]
    assert cells[6:] == ["2 / 4", "1 / 2", "179.9", "1 / 4", "25.0", "19.0"]
    assert rows[3].split("|")[7].strip() == "-"
