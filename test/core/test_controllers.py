"""Controllers of paper Section IV: batched kinematics/math, laws, convergence, Lyapunov, errors."""

import dataclasses

import numpy as np
import pytest

from rcm_control import decomposition as dec
from rcm_control import linalg as L
from rcm_control.controllers import (
    CONTROLLER_NAMES,
    ControllerConfig,
    goal_in_camera,
    make_controller,
)
from rcm_control.controllers.bilevel import bilevel_split
from rcm_control.controllers.chain import BatchChain
from rcm_control.controllers.ik import solve_ik_batch
from rcm_control.controllers.resolved_rate import body_error, d_matrix, qw_pinv
from rcm_control.decomposition import LINEAR_ROLL_ROWS
from rcm_control.exceptions import ConfigError, FrameError, InputError, NonFiniteError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.sim.oracle import OracleTracker
from rcm_control.sim.plant import KinematicPlant
from rcm_control.stability import tau_for

DT = 0.1


@pytest.fixture(scope="module")
def kin():
    return PsmKinematics.from_config()


@pytest.fixture(scope="module")
def kin5():
    return PsmKinematics.from_config("psm_classic", "single_wrist_5dof")


@pytest.fixture(scope="module")
def cfg():
    return ControllerConfig.from_yaml()


def T_cam():
    return L.make_transform(L.exp3(np.array([2.9, 0.2, -0.1])), np.array([0.01, -0.02, 0.15]))


def sample_q(kin, rng, n=1):
    lo, hi = kin.lower.copy(), kin.upper.copy()
    lo[2] = 0.08
    lo[1], hi[1] = -0.6, 0.6
    lo[3], hi[3] = -2.0, 2.0
    lo[4:], hi[4:] = 0.7 * lo[4:], 0.7 * hi[4:]
    return rng.uniform(lo, hi, size=(n, kin.n))


# ------------------------------------------------------------------ batched kinematics and math
@pytest.mark.parametrize("tool", ["lnd_400006", "single_wrist_5dof"])
def test_batch_chain_matches_pinocchio(tool):
    kin = PsmKinematics.from_config(tool=tool)
    ch = BatchChain(kin)
    q = np.random.default_rng(1).uniform(kin.lower, kin.upper, size=(8, kin.n))
    F = ch.forward(q)
    J_tip = ch.jacobian(F.links, F.tip, kin.n)
    J_nb = ch.jacobian(F.links, F.links[:, kin.n_out], kin.n_out)
    W_tip = ch.world_jacobian(F.links, F.tip, kin.n)
    for b in range(8):
        np.testing.assert_allclose(F.tip[b], kin.tip_pose(q[b]), atol=1e-12)
        np.testing.assert_allclose(F.links[b, kin.n_out], kin.nb_pose(q[b]), atol=1e-12)
        np.testing.assert_allclose(J_tip[b], kin.body_jacobian(q[b], "tool_tip"), atol=1e-12)
        np.testing.assert_allclose(J_nb[b], kin.out_of_view_jacobian(q[b]), atol=1e-12)
        R = F.tip[b, :3, :3]
        np.testing.assert_allclose(W_tip[b, :3], R @ J_tip[b, :3], atol=1e-12)
        np.testing.assert_allclose(W_tip[b, 3:], R @ J_tip[b, 3:], atol=1e-12)
    np.testing.assert_allclose(ch.paper_coordinates(q)[0], kin.paper_coordinates(q[0]))


def test_batched_so3_se3_match_single_versions():
    rng = np.random.default_rng(0)
    angles = [0.0, 1e-9, 1e-4, 0.5, 2.0, np.pi - 1e-4, np.pi - 1e-7, np.pi]
    axes = rng.normal(size=(len(angles), 3))
    w = axes / np.linalg.norm(axes, axis=1, keepdims=True) * np.array(angles)[:, None]
    Rs = np.array([L.exp3(x) for x in w])
    np.testing.assert_allclose(L.exp3_batch(w), Rs, atol=1e-12)
    wb = L.log3_batch(Rs)
    np.testing.assert_allclose(L.exp3_batch(wb), Rs, atol=1e-10)  # round trip (pi: sign ambiguous)
    np.testing.assert_allclose(wb[:5], [L.log3(R) for R in Rs[:5]], atol=1e-10)
    Ts = np.array([L.make_transform(R, rng.normal(size=3)) for R in Rs])
    Gs = Ts[::-1].copy()
    np.testing.assert_allclose(L.inverse_batch(Ts), [L.inverse(T) for T in Ts], atol=1e-12)
    np.testing.assert_allclose(L.adjoint_batch(Ts), [L.adjoint(T) for T in Ts], atol=1e-12)
    np.testing.assert_allclose(
        L.interpolate_batch(Ts[2:5], Gs[2:5], 0.3),
        [L.interpolate(a, b, 0.3) for a, b in zip(Ts[2:5], Gs[2:5], strict=True)],
        atol=1e-10,
    )
    np.testing.assert_allclose(
        L.pose_error_batch(Ts[:5], Gs[:5]),
        [L.pose_error(a, b) for a, b in zip(Ts[:5], Gs[:5], strict=True)],
        atol=1e-9,
    )


def test_left_jacobian_inverse_is_derivative_of_log3():
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(5):
        R = L.exp3(rng.normal(size=3))
        Jinv = L.left_jacobian_inverse_batch(L.log3(R)[None])[0]
        for i in range(3):
            d = np.zeros(3)
            d[i] = h
            fd = (L.log3(L.exp3(d) @ R) - L.log3(L.exp3(-d) @ R)) / (2 * h)
            np.testing.assert_allclose(fd, Jinv[:, i], atol=1e-6)


def test_qw_pinv_and_d_match_the_paper_decomposition(kin):
    q = sample_q(kin, np.random.default_rng(2), 6)
    qp = BatchChain(kin).paper_coordinates(q)
    inv = qw_pinv(qp, 1e-4)
    D = d_matrix(qp, 1e-4)
    for b in range(6):
        np.testing.assert_allclose(inv[b] @ dec.QW(qp[b]), np.eye(4), atol=1e-10)
        np.testing.assert_allclose(D[b], dec.D_matrix(qp[b]), atol=1e-12)


# ------------------------------------------------------------------ bilevel closed form
def test_bilevel_least_squares_is_optimal_and_projects_onto_the_reachable_twists():
    rng = np.random.default_rng(4)
    for m in (0, 1, 2):
        A = rng.normal(size=(5, 6, 4))
        J = rng.normal(size=(5, 6, m))
        v = rng.normal(size=(5, 6))
        v_hat, v_in, J_pinv = bilevel_split(A, J, v, 1e-10)
        for b in range(5):
            N = np.eye(6) - J[b] @ np.linalg.pinv(J[b]) if m else np.eye(6)
            x_ls = np.linalg.lstsq(N @ A[b], N @ v[b], rcond=None)[0]
            cost = np.linalg.norm(N @ (v[b] - A[b] @ v_hat[b]))
            assert cost <= np.linalg.norm(N @ (v[b] - A[b] @ x_ls)) + 1e-12
            # predicted combined twist = orthogonal projection of v onto range([A J])
            produced = A[b] @ v_hat[b] + (J[b] @ J_pinv[b] @ v_in[b] if m else 0.0)
            AJ = np.concatenate((A[b], J[b]), axis=1)
            np.testing.assert_allclose(produced, AJ @ np.linalg.pinv(AJ) @ v[b], atol=1e-9)


# ------------------------------------------------------------------ closed loop
def closed_loop(kin, name, cfg, q0, q_goal, bias, steps, dt=DT, frame=None):
    """Plant + oracle + controller; returns the final true error (m, rad) of the controlled frame."""
    T_c_b = T_cam()
    ctrl = make_controller(name, kin, cfg, T_c_b)
    frame = frame or ("link4" if ctrl.out_of_view else "tool_tip")
    plant = KinematicPlant(kin, q0, bias, T_c_b=T_c_b)
    oracle = OracleTracker(kin, T_c_b, T_c_b)
    goal = T_c_b @ kin.frame_pose(q_goal, frame)
    ctrl.reset(plant.q_read, oracle.update(0.0, plant.q_true, plant.q_read))
    for k in range(steps):
        est = oracle.update(k * dt, plant.q_true, plant.q_read)
        out = ctrl.step(plant.q_read, est, goal, dt)
        plant.step(out.qdot, dt)
    return L.position_orientation_error(plant.true_pose(frame), goal)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_controller_converges_from_zero_error(kin, cfg, name):
    """Exact readings: the resolved-rate laws remove alpha of the error per step, (1 - alpha)^120
    = 3e-10 of a start error of at most a few cm and 0.5 rad, i.e. ~1e-11 m and ~2e-10 rad; the
    bounds leave a factor 50-100 for the non-linear first steps. IK moves towards solutions
    that meet its solver tolerances, so it ends within those."""
    tight = name != "ik"
    p_max = 1e-9 if tight else cfg.ik.position_tolerance_m
    r_max = 1e-8 if tight else cfg.ik.rotation_tolerance_rad
    for seed in (5, 6, 7):
        rng = np.random.default_rng(seed)
        q0 = sample_q(kin, rng)[0]
        q_goal = q0 + rng.uniform(-0.1, 0.1, kin.n) * np.array([1, 1, 0.2, 1, 1, 1])
        p, r = closed_loop(kin, name, cfg, q0, q_goal, np.zeros(4), 120)
        assert p < p_max and r < r_max, (seed, p, r)


def test_out_of_view_law_converges_under_tau_and_lyapunov_decreases(kin, cfg):
    """Roll error 0.95 tau plus pitch/insertion errors: V = |v_nb|^2 / 2 falls every step.

    Small alpha (near continuous time) and pitch near 0, where the neglected S term
    (q1-dot sin q2, Assumption 1) vanishes, as the proof assumes. V falls by 2 % or more per
    step here (alpha = 0.02), far above its rounding (1e-16 relative), and over 300 steps to
    2e-5 of its start, so both checks have wide margins.
    """
    tau = tau_for(kin)
    rng = np.random.default_rng(6)
    small = dataclasses.replace(cfg, alpha=0.02)
    for trial in range(3):
        q_true = sample_q(kin, rng)[0]
        q_true[0], q_true[1], q_true[2] = rng.uniform(-0.5, 0.5), 0.0, rng.uniform(0.15, 0.2)
        sign = rng.choice([-1.0, 1.0], size=3)
        bias = np.array([0.0, 0.4 * sign[0], 0.05 * sign[1], 0.95 * tau * sign[2]])
        q_goal = q_true + np.array([0.1, 0.0, 0.02, 0.3, 0, 0])
        V = lyapunov_trace(kin, small, q_true, q_goal, bias, 300)
        assert np.all(np.diff(V) < 0.0), f"trial {trial}: V rose"
        assert V[-1] < 1e-2 * V[0]


def lyapunov_trace(kin, cfg, q0, q_goal, bias, steps):
    T_c_b = T_cam()
    ctrl = make_controller("rr_out_of_view", kin, cfg, T_c_b)
    plant = KinematicPlant(kin, q0, bias, T_c_b=T_c_b)
    oracle = OracleTracker(kin, T_c_b, T_c_b)
    goal = T_c_b @ kin.nb_pose(q_goal)
    V = []
    for _ in range(steps):
        T = plant.true_pose("link4")
        v, _ = body_error(T[None], goal[None])
        V.append(0.5 * float(np.sum(v[0, list(LINEAR_ROLL_ROWS)] ** 2)))
        est = oracle.update(0.0, plant.q_true, plant.q_read)
        plant.step(ctrl.step(plant.q_read, est, goal, DT).qdot, DT)
    return np.array(V)


def test_out_of_view_law_fails_where_the_hessian_is_indefinite(kin, cfg):
    """|e_4| > 90 deg makes cos e_4 < 0: the lateral error is driven away (theory: unstable).

    After a short dip V grows without bound: by 150 steps it is 30-350 times its start for
    these seeds, so "more than ten times" holds with a margin of three or more.
    """
    for seed in (7, 17, 27):
        rng = np.random.default_rng(seed)
        q_true = sample_q(kin, rng)[0]
        q_true[2] = 0.18
        bias = np.array([0.0, 0.0, 0.0, 2.6])
        q_goal = q_true + np.array([0.05, 0.05, 0.0, 0.0, 0, 0])
        V = lyapunov_trace(kin, dataclasses.replace(cfg, alpha=0.02), q_true, q_goal, bias, 150)
        assert V[-1] > 10.0 * V[0], seed


def test_bilevel_converges_with_a_biased_out_of_view_chain(kin, cfg):
    rng = np.random.default_rng(8)
    q0 = sample_q(kin, rng)[0]
    q_goal = q0 + np.array([0.2, -0.15, 0.02, 0.4, 0.3, -0.2])
    bias = np.array([0.0, 0.3, 0.05, 0.6])
    p, r = closed_loop(kin, "rr", cfg, q0, q_goal, bias, 300)
    # the exact lumped estimate makes the biased chain's law converge like the unbiased one:
    # (1 - alpha)^300 ~ 1e-24, so it ends at the rounding floor (~1e-16); the bounds sit far
    # above that floor and far below any real miss
    assert p < 1e-9 and r < 1e-8


@pytest.mark.slow
def test_five_dof_tool_runs_with_the_bilevel_controller(kin5, cfg):
    rng = np.random.default_rng(9)
    q0 = sample_q(kin5, rng)[0]
    q_goal = q0 + np.array([0.15, -0.1, 0.02, 0.3, 0.3])
    for bias in (np.zeros(4), np.array([0.0, 0.2, 0.03, 0.5])):
        p, r = closed_loop(kin5, "rr", cfg, q0, q_goal, bias, 300)
        assert p < 1e-9 and r < 1e-8  # as for the 6-DoF tool: the rounding floor is ~1e-16
    p, r = closed_loop(kin5, "ik", cfg, q0, q_goal, np.zeros(4), 200)
    assert p < cfg.ik.position_tolerance_m and r < cfg.ik.rotation_tolerance_rad


def test_baseline_ignores_estimates_after_reset(kin, cfg):
    T_c_b = T_cam()
    base = make_controller("baseline", kin, cfg, T_c_b)
    q = sample_q(kin, np.random.default_rng(10))[0]
    est0 = LumpedEstimate.identity(kin)
    est1 = LumpedEstimate(
        L.make_transform(L.exp3(np.array([0.1, 0, 0])), np.zeros(3)), np.ones(2) * 0.1
    )
    goal = T_c_b @ kin.tip_pose(q + 0.05)
    base.reset(q, est0)
    a = base.step(q, est0, goal, DT).qdot
    b = base.step(q, est1, goal, DT).qdot
    np.testing.assert_allclose(a, b)
    rr = make_controller("rr", kin, cfg, T_c_b)
    assert not np.allclose(rr.step(q, est1, goal, DT).qdot, a)


# ------------------------------------------------------------------ IK solver
def test_ik_solver_meets_its_tolerance_on_reachable_goals(kin, cfg):
    ch = BatchChain(kin)
    rng = np.random.default_rng(11)
    q_goal = sample_q(kin, rng, 6)
    T_goal = ch.forward(q_goal).tip
    x0 = q_goal + rng.uniform(-0.05, 0.05, q_goal.shape)
    x, ok, ev = solve_ik_batch(ch, x0, x0, T_goal, kin.lower, kin.upper, cfg.ik, tip=True)
    assert ok.all() and (ev <= cfg.ik.max_iterations).all()
    e = L.pose_error_batch(ch.forward(x).tip, T_goal)
    assert np.linalg.norm(e[:, :3], axis=1).max() < cfg.ik.position_tolerance_m
    assert np.linalg.norm(e[:, 3:], axis=1).max() < cfg.ik.rotation_tolerance_rad


def test_ik_reports_failure_on_an_unreachable_goal_and_hold_policy_stops(kin, cfg):
    ch = BatchChain(kin)
    q = sample_q(kin, np.random.default_rng(12), 1)
    T = ch.forward(q, 4).links[:, 4].copy()
    T[:, :3, :3] = T[:, :3, :3] @ L.exp3(
        np.array([0.3, 0.0, 0.0])
    )  # tilt the shaft: off the 4-DoF set
    x, ok, _ = solve_ik_batch(ch, q, q[:, :4], T, kin.lower[:4], kin.upper[:4], cfg.ik, tip=False)
    assert not ok[0]
    # the best fit is (to the solver's stationarity tolerance) the least-squares optimum: a far
    # tighter solve lowers the weighted residual by less than 0.1 %
    w = np.array([1, 1, 1, *[cfg.ik.rotation_weight_m_per_rad] * 3])

    def cost(xx):
        qq = q.copy()
        qq[:, :4] = xx
        return float(np.sum((L.pose_error_batch(ch.forward(qq, 4).links[:, 4], T) * w) ** 2))

    tight = dataclasses.replace(cfg.ik, max_iterations=300, stationarity_tolerance=1e-10)
    x_t, ok_t, _ = solve_ik_batch(
        ch, q, q[:, :4], T, kin.lower[:4], kin.upper[:4], tight, tip=False
    )
    assert not ok_t[0]
    assert cost(x_t) <= cost(x) <= 1.001 * cost(x_t)
    assert cost(x) > 1e-6  # really unreachable
    hold = dataclasses.replace(
        cfg, chain="out_of_view", ik=dataclasses.replace(cfg.ik, on_failure="hold")
    )
    ctrl = make_controller("ik", kin, hold, np.eye(4))
    out = ctrl.step(q[0], LumpedEstimate.identity(kin), T[0], DT)
    assert out.ik_converged is False and np.all(out.qdot == 0.0)
    best = make_controller("ik", kin, cfg.with_chain("out_of_view"), np.eye(4))
    out = best.step(q[0], LumpedEstimate.identity(kin), T[0], DT)
    assert out.ik_converged is False and np.linalg.norm(out.qdot) > 0.0


# ------------------------------------------------------------------ bad inputs
@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_bad_inputs_raise_typed_errors(kin, cfg, name):
    ctrl = make_controller(name, kin, cfg, np.eye(4))
    q = sample_q(kin, np.random.default_rng(13))[0]
    est = LumpedEstimate.identity(kin)
    goal = kin.tip_pose(q)
    with pytest.raises(NonFiniteError):
        ctrl.step(np.r_[np.nan, q[1:]], est, goal, DT)
    with pytest.raises(ShapeError):
        ctrl.step(q[:5], est, goal, DT)
    with pytest.raises(ShapeError):
        ctrl.step(q, LumpedEstimate(np.eye(4), np.zeros(3)), goal, DT)
    with pytest.raises(NonFiniteError):
        ctrl.step(q, est, np.full((4, 4), np.nan), DT)
    with pytest.raises(InputError):
        ctrl.step(q, est, 2.0 * goal, DT)  # not a rigid transform
    with pytest.raises(InputError):
        ctrl.step(q, est, goal, 0.0)
    with pytest.raises(InputError):
        ctrl.step(q, est, goal, float("nan"))
    with pytest.raises(InputError):
        ctrl.reset(q, "not an estimate")
    with pytest.raises(ShapeError):
        ctrl.step_batch(q[None, :5], np.eye(4)[None], np.zeros((1, 2)), goal[None], DT)


def test_goal_frames_and_factory_errors(kin, cfg):
    T = L.make_transform(np.eye(3), np.array([0.0, 0.0, 0.1]))
    frames = {"camera": np.eye(4), "psm_base": T}
    np.testing.assert_allclose(goal_in_camera(T, "psm_base", frames), T @ T)
    with pytest.raises(FrameError) as err:
        goal_in_camera(T, "world", frames)
    assert err.value.frame == "world"
    with pytest.raises(ConfigError):
        make_controller("pid", kin, cfg, np.eye(4))
    with pytest.raises(ShapeError):
        make_controller("rr", kin, cfg, np.eye(3))
    with pytest.raises(ConfigError):
        dataclasses.replace(cfg, alpha=1.5)
    with pytest.raises(ConfigError):
        dataclasses.replace(cfg, chain="wrist")
    with pytest.raises(ConfigError, match="missing"):
        ControllerConfig.from_dict({"controller": {"alpha": 0.1}, "ik": {}})
    with pytest.raises(ConfigError):
        ControllerConfig.from_dict({"controller": {"alpha": 0.1, "gain": 2}, "ik": {}})
    with pytest.raises(ConfigError):
        ControllerConfig.from_dict({"controller": {}, "ik": {"on_failure": "pray"}})
    with pytest.raises(ConfigError):
        ControllerConfig.from_dict({"controller": {}, "ik": {"max_iterations": 0}})
