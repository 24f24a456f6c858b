"""The closed forms behind the fast study agree with the general computations they replace."""

from __future__ import annotations

import numpy as np
import pytest

from rcm_control import linalg as L
from rcm_control.controllers.bilevel import bilevel_solve, bilevel_split
from rcm_control.controllers.chain import BatchChain
from rcm_control.kinematics import PsmKinematics


def _split_rates(A, J, v, rcond):
    v_hat, v_in, J_pinv = bilevel_split(A, J, v, rcond)
    return v_hat, np.einsum("bij,bj->bi", J_pinv, v_in)


@pytest.mark.parametrize("m", [0, 1, 2])
def test_bilevel_solve_equals_the_pseudo_inverse_law(m):
    rng = np.random.default_rng(11)
    A, J, v = rng.normal(size=(40, 6, 4)), rng.normal(size=(40, 6, m)), rng.normal(size=(40, 6))
    x, y = bilevel_solve(A, J, v, 1e-10)
    x_ref, y_ref = _split_rates(A, J, v, 1e-10)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-9 * np.abs(x_ref).max())
    assert y.shape == y_ref.shape == (40, m)
    np.testing.assert_allclose(
        y, y_ref, rtol=0, atol=1e-9 * max(np.abs(y_ref).max(initial=0.0), 1.0)
    )


def test_bilevel_solve_leaves_rank_deficient_rows_to_the_pseudo_inverses():
    """[A J] singular (an in-view column equal to an out-of-view one): the LU path would give
    garbage or fail, the pseudo-inverse law cuts the null direction; the row takes the latter."""
    rng = np.random.default_rng(12)
    A, J, v = rng.normal(size=(3, 6, 4)), rng.normal(size=(3, 6, 2)), rng.normal(size=(3, 6))
    J[1, :, 1] = A[1, :, 0]
    x, y = bilevel_solve(A, J, v, 1e-10)
    x_ref, y_ref = _split_rates(A, J, v, 1e-10)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(y))
    np.testing.assert_allclose(x[1], x_ref[1], atol=1e-12)
    np.testing.assert_allclose(y[1], y_ref[1], atol=1e-12)
    # the in-view joints take the shared direction first (eq. 17), the out-of-view one none of it
    assert abs(x[1, 0]) < 1e-12 < abs(y[1, 1])


def test_solve_spd_matches_lapack_and_each_row_is_independent_of_the_batch():
    rng = np.random.default_rng(13)
    for m in (1, 4, 6):
        J = rng.normal(size=(50, 6, m))
        H = np.swapaxes(J, 1, 2) @ J + 1e-6 * np.eye(m)
        b = rng.normal(size=(50, m))
        x = L.solve_spd_batch(H, b)
        np.testing.assert_allclose(x, np.linalg.solve(H, b[..., None])[..., 0], atol=1e-9)
        for k in (0, 17, 49):
            assert np.array_equal(L.solve_spd_batch(H[k : k + 1], b[k : k + 1])[0], x[k])


def test_rotation_times_transpose_equals_the_matrix_product():
    rng = np.random.default_rng(14)
    Ra = L.exp3_batch(rng.normal(size=(20, 3)))
    Rb = L.exp3_batch(rng.normal(size=(20, 3)))
    np.testing.assert_allclose(
        L.rotation_times_transpose_batch(Ra, Rb), Ra @ np.swapaxes(Rb, -1, -2), atol=1e-15
    )


@pytest.mark.parametrize("tool", ["lnd_400006", "single_wrist_5dof"])
def test_frames_built_on_demand_equal_the_link_poses(tool):
    kin = PsmKinematics.from_config("psm_classic", tool)
    chain = BatchChain(kin)
    Q = np.random.default_rng(15).uniform(kin.lower, kin.upper, size=(30, kin.n))
    f = chain.forward(Q)
    links = chain.forward(Q).links
    for k in range(kin.n + 1):
        assert np.array_equal(f.link(k), links[:, k])
    np.testing.assert_allclose(f.tip, links[:, kin.n] @ kin.tooltip_offset, atol=1e-15)
    for b in (0, 29):
        np.testing.assert_allclose(f.tip[b], kin.frame_pose(Q[b], "tool_tip"), atol=1e-12)
    keep = np.array([3, 7, 7, 20])
    sel = f.select(keep)
    assert np.array_equal(sel.links, links[keep]) and np.array_equal(sel.tip, f.tip[keep])
