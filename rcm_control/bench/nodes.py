"""``rcm-bench-nodes``: benchmark of the ROS side (prints figures; quoted in the README).

1. Controller tick time (one ``ControlSupervisor.step``, in-process, no DDS) p50/p99 per law.
2. measured_js -> servo_jv latency across processes: this process plays the arm, flips the reading
   across the goal, and times the first servo_jv whose sign follows. ``mode: timer`` (the command
   waits for the controller's next tick, up to one period) and ``mode: event`` (a step on each
   measured_js), side by side, with the controller's own step time from its diagnostics.
3. Sustained servo_jv rate of the controller process: timer at 200 Hz and 1 kHz, event with
   measured_js published at 200 Hz and 1 kHz (the rate this process managed to publish is printed).
4. Tracker node rate with live 30 Hz stereo images from the mock PSM (its diagnostics).

2-4 run real processes with DDS on loopback (``--skip-dds`` leaves them out). ``--json PATH`` also
writes the figures (:mod:`rcm_control.bench.record`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from rcm_control.bench.record import write_json
from rcm_control.camera import load_hand_eye
from rcm_control.config import from_mapping, load_yaml
from rcm_control.controllers import ControllerConfig, make_controller
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import LumpedEstimate, lumped_transform
from rcm_control.mock_psm import MockPsm, MockPsmConfig
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.launch import NodeProcess, fresh_domain_id, use_loopback_discovery
from rcm_control.safety import SafetyLimits
from rcm_control.supervisor import (
    ArmStateGate,
    ConfidenceConfig,
    ConfidenceGate,
    ControlSupervisor,
    SupervisorConfig,
)

PROG = "rcm-bench-nodes"
#: Seconds per measurement window, seconds between reading flips.
WINDOW_S, FLIP_S = 6.0, 0.1
#: [rad] the synthetic arm's yaw reading flips between q_mid -/+ this (a step the controller answers)
FLIP_RAD = 0.05
#: Seconds a started node may take to be ready (ticking and matched, or tracking its first frame).
STARTUP_TIMEOUT_S = 60.0
#: Controller ticks left out of the tick-time percentiles (caches, first allocations).
WARMUP_TICKS = 50
#: Seconds between two tracker estimates the arm process publishes (the tracker's role, 50 Hz).
ESTIMATE_PERIOD_S = 0.02
#: Controller processes measured: (JSON key, mode, rate_hz, measured_js rate [Hz]).
RUNS = (
    ("timer_200_hz", "timer", 200.0, 200.0),
    ("timer_1000_hz", "timer", 1000.0, 1000.0),
    ("event_js_200_hz", "event", 200.0, 200.0),
    ("event_js_1000_hz", "event", 200.0, 1000.0),
)
RATE_KEYS = (
    "latency_p50_ms",
    "latency_p99_ms",
    "servo_jv_rate_hz",
    "measured_js_rate_hz",
    "step_p50_us",
    "step_p99_us",
)
#: The control laws timed in-process.
CONTROLLERS = ("rr", "rr_out_of_view", "ik", "baseline")


def tick_times(name: str, ticks: int) -> dict[str, float]:
    """Step times [us] of the node's supervisor (arm and confidence gates included).

    Returns p50/p99 of the whole step, the p50 of the control law alone
    (``Controller.step_batch``) and the p50 of the rest (supervisor, gates, safety stage).
    """
    kin = PsmKinematics.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    mock_p = load_yaml("mock_psm", node="mock_psm")
    arm = MockPsm(
        kin, MockPsmConfig(**{k: mock_p[k] for k in MockPsmConfig.__dataclass_fields__}), T_c_b
    )
    ctrl_p = load_yaml("controller_node", node="rcm_controller")
    sup_cfg = SupervisorConfig(**{k: ctrl_p[k] for k in SupervisorConfig.__dataclass_fields__})
    dt = 1.0 / ctrl_p["rate_hz"]
    cfg = dataclasses.replace(ControllerConfig.from_yaml(), alpha=ctrl_p["gain_per_s"] * dt)
    ctrl = make_controller(name, kin, cfg, T_c_bminus)
    conf_cfg = from_mapping(
        ConfidenceConfig,
        {f.name: ctrl_p[f.name] for f in dataclasses.fields(ConfidenceConfig)},
        "controller_node",
    )
    confidence = ConfidenceGate(conf_cfg)
    arm_gate = ArmStateGate(require_operating_state=True)
    arm_gate.on_operating_state("ENABLED", True, False)
    sup = ControlSupervisor(
        kin, ctrl, SafetyLimits.from_yaml(kin), sup_cfg, T_c_bminus, arm_gate, confidence
    )
    law_us: list[float] = []
    step_batch = ctrl.step_batch

    def timed_law(*args: Any) -> Any:
        t0 = time.perf_counter()
        out = step_batch(*args)
        law_us.append((time.perf_counter() - t0) * 1e6)
        return out

    ctrl.step_batch = timed_law  # type: ignore[method-assign]
    converged = np.diag([1e-8] * 3 + [1e-6] * 3)  # 0.1 mm, 1 mrad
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
        confidence.on_covariance(converged, t)
        if k % 200 == 0:  # a new goal every second of simulated time
            q_goal = arm.q_true + rng.uniform(-0.05, 0.05, kin.n) * [1, 1, 0.2, 2, 2, 2]
            sup.set_goal(T_c_b @ kin.tip_pose(kin.clip(q_goal)))
        n_law = len(law_us)
        t0 = time.perf_counter()
        cmd = sup.step(t, dt)
        out_us.append((time.perf_counter() - t0) * 1e6)
        if len(law_us) == n_law:  # no law this step (a stop): nothing to split
            law_us.append(float("nan"))
        arm.servo_jv(cmd.qdot, t)
        t += dt
        arm.step(t, dt)
    a = np.array(out_us[WARMUP_TICKS:])
    law = np.array(law_us[WARMUP_TICKS:])
    ok = np.isfinite(law)
    return {
        "p50_us": float(np.percentile(a, 50)),
        "p99_us": float(np.percentile(a, 99)),
        "law_p50_us": float(np.percentile(law[ok], 50)) if ok.any() else float("nan"),
        "rest_p50_us": float(np.percentile(a[ok] - law[ok], 50)) if ok.any() else float("nan"),
    }


def _spin(ex: SingleThreadedExecutor, seconds: float, tick=None, until=None) -> bool:
    """Spin for ``seconds``, or until ``until()`` holds (then True); ``tick()`` after each spin."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if until is not None and until():
            return True
        ex.spin_once(timeout_sec=0.001)
        if tick is not None:
            tick()
    return until is not None and bool(until())


def _not_ready(what: str) -> None:
    print(f"{PROG}: {what} not ready after {STARTUP_TIMEOUT_S:g} s: no figures", file=sys.stderr)


def controller_latency_and_rate(
    rate_hz: float,
    domain_id: int,
    window_s: float = WINDOW_S,
    mode: str = "timer",
    js_rate_hz: float = 200.0,
) -> dict[str, float]:
    """Latency, rates and step time of one controller process.

    Returns latency p50/p99 [ms], servo_jv rate [Hz], the measured_js rate sent [Hz] and the
    controller's step time p50/p99 [us] (from its diagnostics).
    """
    kin = PsmKinematics.from_config()
    _, T_c_bminus = load_hand_eye()
    proc = NodeProcess(
        "rcm_control.nodes.controller_node",
        domain_id,
        [
            "-p",
            f"rate_hz:={rate_hz}",
            "-p",
            "joint_state_timeout_s:=0.5",
            "-p",
            "divergence_cycles:=100000",
            "-p",
            "require_operating_state:=false",  # this script plays the arm, without a console
            "-p",
            f"mode:={mode}",
            "-p",
            "diagnostics_period_s:=0.5",
            "-p",  # this script's arm jumps its yaw reading by 2 x FLIP_RAD: plausible here
            f"reading_slack_rad:={3 * FLIP_RAD}",
        ],
    ).start()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node("bench_arm", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    q_mid = np.array([0.0, 0.0, 0.12, 0.0, 0.0, 0.0])
    step = np.array([FLIP_RAD, 0.0, 0.0, 0.0, 0.0, 0.0])
    q_a, q_b = q_mid - step, q_mid + step
    state = {"q": q_a, "flip_t": None, "sign": 1.0, "lat": [], "n": 0, "js": 0}
    diag: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith("rcm_controller"):
                diag.update({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)

    def on_jv(msg: JointState) -> None:
        state["n"] += 1
        v = msg.velocity[0] if len(msg.velocity) else 0.0
        if state["flip_t"] is not None and v * state["sign"] > 0:
            state["lat"].append(time.monotonic() - state["flip_t"])
            state["flip_t"] = None

    node.create_subscription(JointState, "/PSM1/servo_jv", on_jv, 100)
    pub_js = node.create_publisher(JointState, "/PSM1/measured_js", 10)
    pub_l = node.create_publisher(TransformStamped, "/rcm_tracker/lumped_error", 10)
    pub_c = node.create_publisher(JointState, "/rcm_tracker/in_view_correction", 10)
    pub_g = node.create_publisher(PoseStamped, "/rcm_controller/goal", 10)
    names = list(kin.joint_names)

    def now() -> float:
        return node.get_clock().now().nanoseconds * 1e-9

    def publish_estimate() -> None:
        t = now()
        pub_c.publish(cv.corrections_to_msg(t, kin, np.zeros(kin.n_in), 0.0))
        pub_l.publish(cv.transform_stamped(t, "b_minus", "b_plus", np.eye(4)))

    def publish_state() -> None:
        pub_js.publish(cv.joint_state(now(), names, state["q"]))
        state["js"] += 1

    last = {"pub": 0.0, "est": 0.0, "flip": time.monotonic()}
    js_period = 1.0 / js_rate_hz

    def tick() -> None:
        m = time.monotonic()
        if m - last["est"] >= ESTIMATE_PERIOD_S:
            last["est"] = m
            publish_estimate()
        if m - last["pub"] >= js_period:
            last["pub"] = m
            publish_state()
        if m - last["flip"] >= FLIP_S and state["flip_t"] is None:
            last["flip"] = m
            state["q"], state["sign"] = (q_b, -1.0) if state["sign"] > 0 else (q_a, 1.0)
            publish_state()
            state["flip_t"] = time.monotonic()

    try:
        # the controller ticks and has matched the goal publisher: the one goal message arrives
        ready = _spin(
            ex,
            STARTUP_TIMEOUT_S,
            tick,
            until=lambda: state["n"] > 0 and pub_g.get_subscription_count() > 0,
        )
        if not ready:
            _not_ready(f"controller ({mode}, {rate_hz:g} Hz)")
            nan = float("nan")
            return dict.fromkeys(RATE_KEYS, nan)
        pub_g.publish(
            cv.pose_stamped(now(), "/endoscope/left_frame", T_c_bminus @ kin.tip_pose(q_mid))
        )
        _spin(ex, 1.0, tick)
        state["lat"].clear()
        state["n"] = state["js"] = 0
        t0 = time.monotonic()
        _spin(ex, window_s, tick)
        elapsed = time.monotonic() - t0
        rate, js_rate = state["n"] / elapsed, state["js"] / elapsed
        _spin(ex, 1.0)  # the next diagnostics (step times of the window)
    finally:
        proc.stop()
        rclpy.try_shutdown(context=ctx)
    lat = np.array(state["lat"]) * 1e3
    nan = float("nan")

    def num(key: str) -> float:
        try:
            return float(diag[key])
        except (KeyError, ValueError):
            return nan

    return {
        "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else nan,
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else nan,
        "servo_jv_rate_hz": rate,
        "measured_js_rate_hz": js_rate,
        "step_p50_us": num("step_us_p50"),
        "step_p99_us": num("step_us_p99"),
    }


def tracker_rate(domain_id: int, window_s: float = WINDOW_S) -> dict[str, str]:
    """The tracker node's own diagnostics after a window of live 30 Hz images from the mock."""
    procs = [
        NodeProcess(f"rcm_control.nodes.{m}", domain_id).start()
        for m in ("mock_psm_node", "tracker_node")
    ]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node("bench_tracker", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    diag: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == "rcm_tracker":
                diag.clear()
                diag.update({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    try:
        if _spin(ex, STARTUP_TIMEOUT_S, until=lambda: int(diag.get("frames", "0")) > 0):
            _spin(ex, 2 * window_s)  # the node's rate counts from its first frame
        else:
            _not_ready("tracker node")
    finally:
        for p in procs:
            p.stop()
        rclpy.try_shutdown(context=ctx)
    return diag


def run_dds_benchmarks(window_s: float = WINDOW_S) -> dict[str, Any]:
    """Print and return the figures across processes (controller at 200 Hz and 1 kHz, tracker)."""
    domain_id = fresh_domain_id()
    use_loopback_discovery(domain_id)  # this process's own participants too
    print(f"\nacross processes (DDS on loopback, domain {domain_id}):")
    print(
        f"  {'mode':22s} {'latency p50':>12s} {'latency p99':>12s} {'servo_jv rate':>14s} "
        f"{'js sent':>10s} {'step p50':>9s} {'step p99':>9s}"
    )
    processes: dict[str, dict[str, float]] = {}
    for key, mode, rate, js_rate in RUNS:
        r = controller_latency_and_rate(rate, domain_id, window_s, mode, js_rate)
        label = f"{mode} {rate:.0f} Hz" if mode == "timer" else f"event, js {js_rate:.0f} Hz"
        print(
            f"  {label:22s} {r['latency_p50_ms']:9.2f} ms {r['latency_p99_ms']:9.2f} ms "
            f"{r['servo_jv_rate_hz']:11.1f} Hz {r['measured_js_rate_hz']:7.1f} Hz "
            f"{r['step_p50_us']:6.0f} us {r['step_p99_us']:6.0f} us",
            flush=True,
        )
        processes[key] = r
    d = tracker_rate(domain_id, window_s)
    print(
        f"\ntracker node with live 30 Hz stereo images: {d.get('rate_hz', 'n/a')} Hz over "
        f"{d.get('frames', '0')} frames, features {d.get('features', 'n/a')}, "
        f"lost {d.get('lost', 'n/a')}"
    )
    return {"controller_process": processes, "tracker_node": tracker_figures(d)}


def tracker_figures(diag: dict[str, str]) -> dict[str, Any]:
    """The tracker's diagnostics as numbers (``None`` where it published none)."""

    def num(key: str, kind: type) -> Any:
        try:
            return kind(diag[key])
        except (KeyError, ValueError):
            return None

    lost = diag.get("lost")
    return {
        "rate_hz": num("rate_hz", float),
        "frames": num("frames", int),
        "features": num("features", int),
        "confidence": num("confidence", float),
        "lost": None if lost is None else lost == "True",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000, help="controller ticks timed per law")
    ap.add_argument("--skip-dds", action="store_true", help="only the in-process tick times")
    ap.add_argument(
        "--window", type=float, default=WINDOW_S, help="seconds per measurement window (DDS part)"
    )
    ap.add_argument("--json", metavar="PATH", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.ticks <= WARMUP_TICKS:
        ap.error(f"--ticks must exceed the {WARMUP_TICKS} warm-up ticks, got {args.ticks}")
    if args.window <= 0.0:
        ap.error(f"--window must be positive, got {args.window}")
    print("controller step time (supervisor + gates + controller + safety), in-process:")
    print(
        f"  {'controller':16s} {'p50 [us]':>9s} {'p99 [us]':>9s} {'law p50':>9s} {'rest p50':>9s}"
    )
    ticks: dict[str, dict[str, float]] = {}
    for name in CONTROLLERS:
        r = tick_times(name, args.ticks)
        print(
            f"  {name:16s} {r['p50_us']:9.1f} {r['p99_us']:9.1f} {r['law_p50_us']:9.1f} "
            f"{r['rest_p50_us']:9.1f}",
            flush=True,
        )
        ticks[name] = r
    figures: dict[str, Any] = {"controller_tick": ticks}
    if not args.skip_dds:
        figures.update(run_dds_benchmarks(args.window))
    if args.json:
        settings = {
            "ticks": args.ticks,
            "warmup_ticks": WARMUP_TICKS,
            "dds": not args.skip_dds,
            "window_s": args.window,
            "flip_s": FLIP_S,
            "rmw": rclpy.get_rmw_implementation_identifier(),
        }
        write_json(args.json, PROG, argv, settings, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
