"""One configuration (B = 1: Pinocchio) gives its row of a batch; the lean pinv is numpy's."""

import numpy as np
import pytest

from rcm_control.controllers.chain import BatchChain
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3, log3, log3_batch, pinv_batch

#: The batch code and Pinocchio agree to this (the module docstring's claim) [m, rad].
TOL = 1e-12


@pytest.mark.parametrize("tool", ["lnd_400006", "single_wrist_5dof"])
def test_one_configuration_equals_its_row_of_a_batch(tool):
    kin = PsmKinematics.from_config("psm_classic", tool)
    chain = BatchChain(kin)
    rng = np.random.default_rng(7)
    Q = rng.uniform(kin.lower, kin.upper, size=(200, kin.n))
    Q[::7] *= 1e-3  # near the zero configuration too
    batch = chain.forward(Q)
    assert batch.tip_jacobian is None
    J_batch = chain.tip_jacobian(batch)
    for upto in (None, kin.n_out):
        part = chain.forward(Q, upto)
        for k in range(0, len(Q), 3):
            one = chain.forward(Q[k : k + 1], upto)
            ref = batch if upto is None else part
            assert one.links.shape == (1, *ref.links.shape[1:])
            np.testing.assert_allclose(one.links[0], ref.links[k], rtol=0, atol=TOL)
            np.testing.assert_allclose(one.tip[0], ref.tip[k], rtol=0, atol=TOL)
            if upto is None:
                J = chain.tip_jacobian(one)
                assert J is one.tip_jacobian and J.shape == (1, 6, kin.n)
                np.testing.assert_allclose(J[0], J_batch[k], rtol=0, atol=TOL)
            else:
                assert one.tip_jacobian is None


@pytest.mark.parametrize("tool", ["lnd_400006", "single_wrist_5dof"])
def test_one_jacobian_equals_its_row_of_a_batch(tool):
    kin = PsmKinematics.from_config("psm_classic", tool)
    chain = BatchChain(kin)
    Q = np.random.default_rng(8).uniform(kin.lower, kin.upper, size=(100, kin.n))
    f = chain.forward(Q)
    for T, joints in ((f.tip, kin.n), (f.links[:, kin.n_out], kin.n_out)):
        batch = chain.jacobian(f.links, T, joints)
        for k in range(0, len(Q), 3):
            one = chain.jacobian(f.links[k : k + 1], T[k : k + 1], joints)
            assert one.shape == (1, 6, joints) and np.array_equal(one[0], batch[k])


def test_one_configuration_does_not_disturb_the_models_data():
    kin = PsmKinematics.from_config()
    chain = BatchChain(kin)
    q = np.random.default_rng(9).uniform(kin.lower, kin.upper, size=(2, kin.n))
    T = kin.tip_pose(q[0])
    chain.forward(q[1:])  # its own Pinocchio data: kin.data still holds q[0]'s FK
    np.testing.assert_array_equal(kin.data.oMf[kin.frame_ids["tool_tip"]].homogeneous, T)


def test_pinv_batch_gives_numpys_bits():
    rng = np.random.default_rng(10)
    for shape in ((1, 6, 4), (1, 6, 2), (40, 6, 4), (3, 6, 6), (2, 4, 6), (5, 6, 1)):
        J = rng.standard_normal(shape)
        J[0, :, 0] = 0.0  # a rank-deficient member: the cut-off zeroes its singular value
        for rcond in (1e-10, 1e-3, 0.5):
            assert np.array_equal(pinv_batch(J, rcond), np.linalg.pinv(J, rcond=rcond))
    assert pinv_batch(np.zeros((2, 6, 0))).shape == (2, 0, 6)


def test_log3_batch_of_one_rotation_is_log3():
    rng = np.random.default_rng(11)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, 3.0) / np.linalg.norm(w)
        R = exp3(w)
        pair = log3_batch(np.stack((R, R)))  # the batch code
        one = log3_batch(R[None])  # the single path
        assert one.shape == (1, 3)
        np.testing.assert_array_equal(one[0], log3(R))
        np.testing.assert_allclose(one[0], pair[0], rtol=0, atol=1e-10)
