"""FK golden values, Pinocchio against an independent DH product, the RCM, names and bad input."""

import math

import numpy as np
import pytest

from rcm_control.exceptions import (
    ConfigError,
    FrameError,
    JointLimitError,
    JointNameError,
    NonFiniteError,
    ShapeError,
)
from rcm_control.kinematics import PsmKinematics, mdh_transform

PAIRS = [
    ("psm_classic", "lnd_400006"),
    ("psm_si", "lnd_420006"),
    ("psm_classic", "single_wrist_5dof"),
]


@pytest.fixture(scope="module")
def kin():
    return PsmKinematics.from_config("psm_classic", "lnd_400006")


def dh_product(kin, q):
    """Plain cisst modified-DH product, written from the YAML rows (not from Pinocchio)."""
    T = np.eye(4)
    for qi, j in zip(q, kin.joints, strict=True):
        if j.type == "revolute":
            T = T @ mdh_transform(j.alpha, j.a, j.theta + j.offset + qi, j.d)
        else:
            T = T @ mdh_transform(j.alpha, j.a, j.theta, j.d + j.offset + qi)
    return T @ kin.tooltip_offset


def random_q(kin, rng):
    return rng.uniform(kin.lower, kin.upper)


def test_tool_tip_at_zero_matches_dvrk_golden(kin):
    T = kin.tip_pose(np.zeros(6))
    np.testing.assert_allclose(T[:3, :3], [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.0065], atol=1e-12)


def test_tool_tip_z_at_dvrk_example_insertion(kin):
    q = np.zeros(6)
    q[2] = 0.12
    assert kin.tip_pose(q)[2, 3] == pytest.approx(-0.1135, abs=1e-12)


def test_shaft_offset_is_minus_15_6_mm_for_shipped_pairs():
    for arm, tool in PAIRS[:2]:
        assert PsmKinematics.from_config(arm, tool).shaft_offset == pytest.approx(
            -0.0156, abs=1e-12
        )


def test_link4_origin_closed_form(kin):
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = random_q(kin, rng)
        p4 = kin.nb_pose(q)[:3, 3]
        expect = (q[2] - 0.0156) * np.array(
            [math.sin(q[0]) * math.cos(q[1]), -math.sin(q[1]), -math.cos(q[0]) * math.cos(q[1])]
        )
        np.testing.assert_allclose(p4, expect, atol=1e-14)


@pytest.mark.parametrize(("arm", "tool"), PAIRS)
def test_pinocchio_matches_independent_dh_product(arm, tool):
    kin = PsmKinematics.from_config(arm, tool)
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = random_q(kin, rng)
        np.testing.assert_allclose(kin.tip_pose(q), dh_product(kin, q), atol=1e-12)


def test_rcm_fixed_under_yaw_and_pitch(kin):
    """Yaw and pitch rotate the shaft about the RCM: every shaft point stays on a line through 0."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = random_q(kin, rng)
        T4 = kin.nb_pose(q)
        # the shaft axis (z4) passes through the RCM (origin): p4 is parallel to z4
        assert np.linalg.norm(np.cross(T4[:3, 3], T4[:3, 2])) < 1e-12
        # and the distance from the RCM only depends on the insertion
        assert np.linalg.norm(T4[:3, 3]) == pytest.approx(abs(q[2] - 0.0156), abs=1e-12)


def test_five_dof_tool_builds_and_splits():
    kin = PsmKinematics.from_config("psm_classic", "single_wrist_5dof")
    assert kin.n == 5 and kin.n_out == 4 and kin.n_in == 1 and kin.jaw is None
    state = kin.evaluate(np.array([0.1, 0.2, 0.1, 0.3, 0.4]))
    assert state.J_tip.shape == (6, 5) and state.J_in_view.shape == (6, 1)


def test_legacy_joint_names_accepted(kin):
    names = [
        "outer_pitch",
        "outer_yaw",
        "outer_insertion",
        "outer_roll",
        "outer_wrist_pitch",
        "outer_wrist_yaw",
    ]
    idx = kin.order_from_names(names)
    values = np.array([2.0, 1.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(values[idx], [1, 2, 3, 4, 5, 6])


@pytest.mark.parametrize(
    "names",
    [
        ["yaw", "pitch"],
        ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "elbow"],
        ["yaw", "yaw", "insertion", "roll", "wrist_pitch", "wrist_yaw"],
    ],
)
def test_bad_joint_names_raise(kin, names):
    with pytest.raises(JointNameError) as err:
        kin.order_from_names(names)
    assert err.value.names == names


def test_bad_vectors_raise_typed_errors(kin):
    with pytest.raises(ShapeError, match=r"expected shape \(6,\) but got \(5,\)"):
        kin.tip_pose(np.zeros(5))
    with pytest.raises(NonFiniteError, match="nan"):
        kin.tip_pose([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(FrameError, match="link9"):
        kin.frame_pose(np.zeros(6), "link9")
    q = np.zeros(6)
    q[2] = 0.5
    with pytest.raises(JointLimitError) as err:
        kin.check_q(q, check_limits=True)
    assert err.value.joint == "insertion" and err.value.value == 0.5


def test_bad_config_values_raise(tmp_path):
    import yaml

    base = yaml.safe_load(open(_cfg("arm/psm_classic.yaml")))
    bad = dict(base)
    bad["joints"] = [dict(j) for j in base["joints"]]
    bad["joints"][1]["lower"] = 2.0  # above upper
    p = tmp_path / "bad_arm.yaml"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="lower"):
        PsmKinematics.from_config(p, "lnd_400006")
    bad["joints"][1]["lower"] = -0.9
    del bad["joints"][1]["alpha"]
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match=r"alpha.*missing"):
        PsmKinematics.from_config(p, "lnd_400006")
    bad["joints"][1]["alpha"] = "ninety"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="ninety"):
        PsmKinematics.from_config(p, "lnd_400006")
    with pytest.raises(ConfigError, match="n_out_of_view"):
        PsmKinematics.from_config("psm_classic", "lnd_400006", n_out_of_view=9)
    with pytest.raises(ConfigError, match="no_such_tool"):
        PsmKinematics.from_config("psm_classic", "no_such_tool")


def _cfg(rel):
    from rcm_control.config import config_dir

    return config_dir() / rel
