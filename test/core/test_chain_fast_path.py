"""BatchChain.forward and .jacobian for one configuration give the bits of its row in a batch."""

import numpy as np
import pytest

from rcm_control.controllers.chain import BatchChain
from rcm_control.kinematics import PsmKinematics


@pytest.mark.parametrize("tool", ["lnd_400006", "single_wrist_5dof"])
def test_one_configuration_equals_its_row_of_a_batch(tool):
    kin = PsmKinematics.from_config("psm_classic", tool)
    chain = BatchChain(kin)
    rng = np.random.default_rng(7)
    Q = rng.uniform(kin.lower, kin.upper, size=(200, kin.n))
    Q[::7] *= 1e-3  # near the zero configuration too
    batch = chain.forward(Q)
    for upto in (None, kin.n_out):
        part = chain.forward(Q, upto)
        for k in range(0, len(Q), 3):
            one = chain.forward(Q[k : k + 1], upto)
            ref = batch if upto is None else part
            assert np.array_equal(one.links[0], ref.links[k])
            if upto is None:
                assert np.array_equal(one.tip[0], ref.tip[k])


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
