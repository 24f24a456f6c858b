"""Every Jacobian against finite differences on SE(3), and the paper's closed form (eq. 4) = D Q W S."""

import numpy as np
import pytest

from rcm_control import decomposition as dec
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse, log6

H = 1e-6
# Central differences with step H err by ~H^2 |J''| ~ 1e-12 plus rounding ~eps / H ~ 2e-10; a
# wrong Jacobian entry is off by the size of a lever arm or a unit axis (1e-2 to 1): TOL lies
# well between the two.
TOL = 1e-6


@pytest.fixture(
    scope="module",
    params=[
        ("psm_classic", "lnd_400006"),
        ("psm_si", "lnd_420006"),
        ("psm_classic", "single_wrist_5dof"),
    ],
)
def kin(request):
    return PsmKinematics.from_config(*request.param)


def configs(kin, n=12, seed=42):
    rng = np.random.default_rng(seed)
    lo, hi = kin.lower.copy(), kin.upper.copy()
    lo[2] = 0.05  # keep the tool past the cannula
    return [rng.uniform(lo + 1e-3, hi - 1e-3) for _ in range(n)]


def fd_body_jacobian(kin, q, frame):
    """Central differences of the body twist: log(T(q)^-1 T(q + h e_i)) / h, on SE(3)."""
    J = np.zeros((6, kin.n))
    T0 = kin.frame_pose(q, frame)
    for i in range(kin.n):
        dq = np.zeros(kin.n)
        dq[i] = H
        Tp, Tm = kin.frame_pose(q + dq, frame), kin.frame_pose(q - dq, frame)
        J[:, i] = (log6(inverse(T0) @ Tp) - log6(inverse(T0) @ Tm)) / (2 * H)
    return J


def test_body_jacobian_matches_finite_differences(kin):
    for frame in ("link2", "link4", f"link{kin.n}", "tool_tip"):
        for q in configs(kin):
            np.testing.assert_allclose(
                kin.body_jacobian(q, frame),
                fd_body_jacobian(kin, q, frame),
                atol=TOL,
                err_msg=frame,
            )


def test_spatial_jacobian_is_adjoint_of_body(kin):
    from rcm_control.linalg import adjoint

    for q in configs(kin, 5):
        T = kin.tip_pose(q)
        np.testing.assert_allclose(
            kin.spatial_jacobian(q, "tool_tip"),
            adjoint(T) @ kin.body_jacobian(q, "tool_tip"),
            atol=1e-12,
        )


def test_spatial_jacobian_matches_finite_differences(kin):
    for q in configs(kin, 5):
        T0 = kin.tip_pose(q)
        J = np.zeros((6, kin.n))
        for i in range(kin.n):
            dq = np.zeros(kin.n)
            dq[i] = H
            Tp, Tm = kin.tip_pose(q + dq), kin.tip_pose(q - dq)
            J[:, i] = (log6(Tp @ inverse(T0)) - log6(Tm @ inverse(T0))) / (2 * H)
        np.testing.assert_allclose(kin.spatial_jacobian(q, "tool_tip"), J, atol=TOL)


def test_evaluate_agrees_with_single_calls(kin):
    for q in configs(kin, 4):
        s = kin.evaluate(q)
        np.testing.assert_allclose(s.J_nb, kin.out_of_view_jacobian(q), atol=1e-14)
        np.testing.assert_allclose(s.J_in_view, kin.in_view_jacobian(q), atol=1e-14)
        np.testing.assert_allclose(s.T_base_tip, kin.tip_pose(q), atol=1e-14)
        np.testing.assert_allclose(s.T_base_nb @ kin.in_view_pose(q), s.T_base_tip, atol=1e-14)


def test_in_view_jacobian_matches_finite_differences_of_in_view_chain(kin):
    for q in configs(kin, 5):
        T0 = kin.in_view_pose(q)
        J = np.zeros((6, kin.n_in))
        for k in range(kin.n_in):
            dq = np.zeros(kin.n)
            dq[kin.n_out + k] = H
            Tp, Tm = kin.in_view_pose(q + dq), kin.in_view_pose(q - dq)
            J[:, k] = (log6(inverse(T0) @ Tp) - log6(inverse(T0) @ Tm)) / (2 * H)
        np.testing.assert_allclose(kin.in_view_jacobian(q), J, atol=TOL)


def test_link4_body_jacobian_equals_paper_closed_form_and_DQWS(kin):
    for q in configs(kin, 40, seed=3):
        qp = kin.paper_coordinates(q)
        J = kin.out_of_view_jacobian(q)
        closed = dec.jacobian_closed_form(qp)
        np.testing.assert_allclose(J, closed, atol=1e-9)
        product = dec.D_matrix(qp) @ dec.Q_matrix(qp) @ dec.W_matrix(qp) @ dec.S_matrix(qp)
        np.testing.assert_allclose(product, closed, atol=1e-9)


def test_closed_form_with_raw_insertion_is_wrong():
    """The paper's q3 is the RCM-to-link-4 distance: the raw dVRK insertion gives a different J."""
    kin = PsmKinematics.from_config()
    q = np.array([0.2, 0.3, 0.15, 0.4, 0.0, 0.0])
    raw = dec.jacobian_closed_form(q[:4])
    assert np.abs(raw - kin.out_of_view_jacobian(q)).max() > 1e-3
