"""The fast rollout gives the same numbers as the straightforward reference loop.

:func:`reference_rollout` is the rollout as first written (FK of the true joints computed for
the metrics and again for the estimate, both pose errors every step). The fast path shares that
FK and skips the second pose error once the goal holds: the same floating-point operations on
the same inputs, so the results must be equal exactly (same machine, same process).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rcm_control.controllers import ControllerConfig, make_controller
from rcm_control.controllers.chain import BatchChain
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import interpolate_batch, position_orientation_error_batch
from rcm_control.safety import SafetyLimits, make_safe_batch
from rcm_control.sim.oracle import exact_lumped_batch
from rcm_control.sim.plant import integrate_joints
from rcm_control.sim.protocol import (
    Episodes,
    FloatArray,
    Method,
    ProtocolConfig,
    RolloutResult,
    make_episodes,
    rollout,
)


def reference_rollout(
    kin: PsmKinematics,
    study: str,
    method: Method,
    episodes: Episodes,
    proto: ProtocolConfig,
    ctrl_config: ControllerConfig,
    limits: SafetyLimits,
) -> RolloutResult:
    """The reference loop."""
    chain = BatchChain(kin)
    nb, E, dt = kin.n_out, episodes.q_start.shape[0], proto.dt_s
    upto = nb if study == "out_of_view" else kin.n

    def frame_pose(q: FloatArray) -> FloatArray:
        f = chain.forward(q, upto)
        return proto.T_c_b @ (f.links[:, nb] if study == "out_of_view" else f.tip)

    ctrl = make_controller(method.controller, kin, method.config(ctrl_config, study), proto.T_c_b)
    T_start, T_end = frame_pose(episodes.q_start), frame_pose(episodes.q_end)
    q, bias = episodes.q_start.copy(), episodes.bias.copy()
    eye = np.eye(4)

    def estimate(q_true: FloatArray, q_read: FloatArray) -> tuple[FloatArray, FloatArray]:
        return exact_lumped_batch(chain, q_read, q_true, eye), q_true[:, nb:] - q_read[:, nb:]

    q_read = q - bias
    ctrl.reset_batch(q_read, *estimate(q, q_read))
    idx = np.arange(E)
    sum_p, sum_r = np.zeros(E), np.zeros(E)
    out_p, out_r = np.zeros(E), np.zeros(E)
    conv, steps = np.zeros(E, dtype=bool), np.zeros(E, dtype=np.intp)
    total = 0
    for k in range(proto.steps):
        s = min((k + 1) / proto.goal_steps, 1.0)
        goal = T_end if s >= 1.0 else interpolate_batch(T_start, T_end, s)
        q_read = q - bias
        out = ctrl.step_batch(q_read, *estimate(q, q_read), goal, dt)
        qdot, _ = make_safe_batch(out.qdot, q_read, limits, dt)
        q = integrate_joints(q, qdot, dt, kin.lower, kin.upper)
        total += idx.size
        T_true = frame_pose(q)
        ep, er = position_orientation_error_batch(T_true, goal)
        sum_p[idx] += ep**2
        sum_r[idx] += er**2
        fp, fr = position_orientation_error_batch(T_true, T_end)
        done = (fp < proto.converged_position_m) & (fr < proto.converged_rotation_rad)
        last = k == proto.steps - 1
        rec = np.ones_like(done) if last else done
        g = idx[rec]
        out_p[g], out_r[g], conv[g], steps[g] = fp[rec], fr[rec], done[rec], k + 1
        if last:
            break
        if done.any():
            keep = np.flatnonzero(~done)
            if keep.size == 0:
                break
            idx, q, bias = idx[keep], q[keep], bias[keep]
            T_start, T_end = T_start[keep], T_end[keep]
            ctrl.select(keep)
    n_steps = np.maximum(steps, 1)
    return RolloutResult(
        1e3 * out_p,
        np.degrees(out_r),
        1e3 * np.sqrt(sum_p / n_steps),
        np.degrees(np.sqrt(sum_r / n_steps)),
        conv,
        steps,
        total,
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("study", "method"),
    [("out_of_view", "rr"), ("full", "rr"), ("out_of_view", "ik"), ("full", "baseline")],
)
def test_fast_rollout_equals_reference(study: str, method: str) -> None:
    kin = PsmKinematics.from_config()
    proto = dataclasses.replace(ProtocolConfig.from_yaml(), steps=120)
    ctrl = ControllerConfig.from_yaml()
    limits = SafetyLimits.from_yaml(kin)
    eps = make_episodes(kin, proto, study, [0.0, 50.0, 90.0, 100.0], 3)
    a = rollout(kin, study, proto.method(method), eps, proto, ctrl, limits)
    b = reference_rollout(kin, study, proto.method(method), eps, proto, ctrl, limits)
    assert a.controller_steps == b.controller_steps
    for f in dataclasses.fields(RolloutResult):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name), err_msg=f.name)
    # The comparison means something: some episodes converge early, some run to the end.
    assert a.converged.any() and (a.steps == proto.steps).any()
