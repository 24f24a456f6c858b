"""Benchmark of the ROS side (prints figures; quoted in the README).

1. Controller tick time (one ``ControlSupervisor.step``, in-process, no DDS) p50/p99 per law.
2. measured_js -> servo_jv latency across processes: this process plays the arm, flips the reading
   across the goal, and times the first servo_jv whose sign follows (includes the wait for the
   controller's next tick, up to one period).
3. Sustained servo_jv rate of the controller process at 200 Hz and 1 kHz.
4. Tracker node rate with live 30 Hz stereo images from the mock PSM (its diagnostics).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rcm_control.camera import load_hand_eye
from rcm_control.controllers import ControllerConfig, make_controller
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import LumpedEstimate, lumped_transform
from rcm_control.mock_psm import MockPsm, MockPsmConfig
from rcm_control.safety import SafetyLimits
from rcm_control.supervisor import ControlSupervisor, SupervisorConfig


def tick_times(name: str, ticks: int) -> tuple[float, float]:
    kin = PsmKinematics.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    from rcm_control.config import load_yaml

    mock_p = load_yaml("mock_psm", node="mock_psm")
    arm = MockPsm(
        kin, MockPsmConfig(**{k: mock_p[k] for k in MockPsmConfig.__dataclass_fields__}), T_c_b
    )
    ctrl_p = load_yaml("controller_node", node="rcm_controller")
    sup_cfg = SupervisorConfig(**{k: ctrl_p[k] for k in SupervisorConfig.__dataclass_fields__})
    dt = 1.0 / ctrl_p["rate_hz"]
    import dataclasses

    cfg = dataclasses.replace(ControllerConfig.from_yaml(), alpha=ctrl_p["gain_per_s"] * dt)
    sup = ControlSupervisor(
        kin,
        make_controller(name, kin, cfg, T_c_bminus),
        SafetyLimits.from_yaml(kin),
        sup_cfg,
        T_c_bminus,
    )
    T_bminus_b = inverse(T_c_bminus) @ T_c_b
    rng = np.random.default_rng(0)
    out_us = []
    t = 0.0
    for k in range(ticks):
        est = LumpedEstimate(
            lumped_transform(kin, arm.q_read, arm.q_true, T_bminus_b),
            arm.e[kin.n_out :],
            arm.cfg.jaw_reading_error,
        )
        sup.on_joints(arm.q_read, t)
        sup.on_estimate(est, t)
        if k % 200 == 0:  # a new goal every second of simulated time
            q_goal = arm.q_true + rng.uniform(-0.05, 0.05, kin.n) * [1, 1, 0.2, 2, 2, 2]
            sup.set_goal(T_c_b @ kin.tip_pose(kin.clip(q_goal)))
        t0 = time.perf_counter()
        cmd = sup.step(t, dt)
        out_us.append((time.perf_counter() - t0) * 1e6)
        arm.servo_jv(cmd.qdot, t)
        t += dt
        arm.step(t, dt)
    a = np.array(out_us[50:])
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--skip-dds", action="store_true", help="only the in-process tick times")
    args = ap.parse_args(argv)
    print("controller tick time (supervisor + controller + safety), in-process:")
    print(f"  {'controller':16s} {'p50 [us]':>9s} {'p99 [us]':>9s}")
    for name in ("rr", "rr_out_of_view", "ik", "baseline"):
        p50, p99 = tick_times(name, args.ticks)
        print(f"  {name:16s} {p50:9.1f} {p99:9.1f}", flush=True)
    if not args.skip_dds:
        from rcm_control.nodes.bench_dds import run_dds_benchmarks

        run_dds_benchmarks()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
