"""``rcm-bench-mock``: does the mock PSM's camera delay its joint states? (prints figures).

Runs the mock PSM, the tracker and the controller as processes (DDS on loopback), enables and
homes the arm as a user does, sends the demo's thread-point goals one after another, and measures
over ``--duration`` seconds: the gaps between consecutive ``measured_js`` (header stamps, the time
the mock's physics step ran, and arrival times in this process) p50/p99/max, the stereo frame
rate (its camera_info), the tracker's processed rate (its diagnostics) and the controller's
``servo_jv`` rate, and the CPU time of each node process (the mock's with its render process,
in cores) with the load average at the start: on a shared machine the gaps follow the load.
With ``--compare`` the same run is made twice: the renderer in the mock's own
process (``render_process: false``, as before the render worker) and in its render process.

``--memory`` measures instead the mock's resident memory: the mock alone at its shipped defaults
(camera and render process on, nothing subscribed), its RSS and its render process's sampled
every :data:`MEMORY_SAMPLE_S` over ``--duration`` seconds after :data:`MEMORY_WARMUP_S`; the
figures are the growth (last minus first sample), the least-squares slope per minute and that
slope over the soak's 30 minutes.
``--json PATH`` writes the figures (:mod:`rcm_control.bench.record`).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import CameraInfo, JointState

from rcm_control.bench.record import write_json
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import load_yaml
from rcm_control.demo.thread_trial import ThreadTrialConfig, make_goals
from rcm_control.faults.soak import rss_mb
from rcm_control.kinematics import PsmKinematics
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.console_user import ConsoleUser
from rcm_control.nodes.launch import NodeProcess, fresh_domain_id, use_loopback_discovery

PROG = "rcm-bench-mock"
#: Seconds the nodes may take to come up (arm homed, first tracker frame).
STARTUP_TIMEOUT_S = 90.0
#: Seconds between two goals (approach and grasp poses of the demo's thread points in turn).
GOAL_PERIOD_S = 2.0
#: Percentiles of the gap figures.
PERCENTILES = (50.0, 99.0)
#: Seconds between two resident-memory samples (``--memory``).
MEMORY_SAMPLE_S = 10.0
#: Seconds of the mock's start (imports, first frames, DDS discovery) left out of ``--memory``.
MEMORY_WARMUP_S = 30.0
#: Minutes of the soak (config/faults.yaml ``soak.minutes``) the slope is projected over.
SOAK_MINUTES = 30.0


def mock_topics() -> dict[str, str]:
    """The mock's image and joint topics from its shipped parameters."""
    p = load_yaml("mock_psm", node="mock_psm")
    rig = p["stereo_rig"].rstrip("/")
    return {
        "measured_js": p["measured_js_topic"],
        "state_command": p["state_command_topic"],
        "operating_state": p["operating_state_topic"],
        "left": f"{rig}/left/{p['stereo_image']}",
        "right": f"{rig}/right/{p['stereo_image']}",
        "left_info": f"{rig}/left/camera_info",
        "rig": p["stereo_rig"],
        "image": p["stereo_image"],
    }


def cpu_s(pid: int) -> float:
    """CPU time [s] of a process and its living children (Linux /proc; utime + stime)."""
    tick = os.sysconf("SC_CLK_TCK")

    def own(p: int) -> float:
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return 0.0
        return (int(fields[11]) + int(fields[12])) / tick  # utime, stime

    return own(pid) + sum(own(k) for k in children(pid))


def children(pid: int) -> list[int]:
    """PIDs of the living children of a process (Linux /proc; the mock's render process)."""
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(k) for k in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def gap_figures(stamps: list[float]) -> dict[str, float | None]:
    """p50/p99/max [ms] of the gaps between consecutive times [s] (None if fewer than 2)."""
    if len(stamps) < 2:
        return {"gap_p50_ms": None, "gap_p99_ms": None, "gap_max_ms": None}
    gaps = np.diff(np.asarray(stamps)) * 1e3
    p50, p99 = np.percentile(gaps, PERCENTILES)
    return {"gap_p50_ms": float(p50), "gap_p99_ms": float(p99), "gap_max_ms": float(gaps.max())}


class Probe:
    """This process's node: user commands, goals, and the topics measured."""

    def __init__(self, ctx: Context, topics: dict[str, str]) -> None:
        ctrl = load_yaml("controller_node", node="rcm_controller")
        n = self.node = rclpy.create_node("bench_mock", context=ctx)
        self.frame_id = ctrl["camera_frame_id"]
        self.js_stamp: list[float] = []
        self.js_arrival: list[float] = []
        self.image_stamp: list[float] = []
        self.image_arrival: list[float] = []
        self.jv = 0
        self.diag: dict[str, str] = {}
        n.create_subscription(JointState, topics["measured_js"], self._on_js, 100)
        # camera_info, one per stereo frame with the images' stamp: counts frames without this
        # process taking 2 MB per frame off the wire
        n.create_subscription(CameraInfo, topics["left_info"], self._on_image, 10)
        n.create_subscription(JointState, ctrl["servo_jv_topic"], self._on_jv, 100)
        n.create_subscription(DiagnosticArray, ctrl["diagnostics_topic"], self._on_diag, 10)
        self.console = ConsoleUser(n, topics["state_command"], topics["operating_state"])
        self.pub_goal = n.create_publisher(PoseStamped, ctrl["goal_topic"], 10)

    def _on_js(self, m: JointState) -> None:
        self.js_stamp.append(cv.stamp_to_s(m.header.stamp))
        self.js_arrival.append(time.monotonic())

    def _on_image(self, m: CameraInfo) -> None:
        self.image_stamp.append(cv.stamp_to_s(m.header.stamp))
        self.image_arrival.append(time.monotonic())

    def _on_jv(self, m: JointState) -> None:
        self.jv += 1

    def _on_diag(self, m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name == "rcm_tracker":
                self.diag = {kv.key: kv.value for kv in st.values}

    def ready(self) -> bool:
        armed = self.console.enable_and_home()
        return armed and int(self.diag.get("frames", "0")) > 0

    def clear(self) -> None:
        for a in (self.js_stamp, self.js_arrival, self.image_stamp, self.image_arrival):
            a.clear()
        self.jv = 0

    def goal(self, T_c_goal: np.ndarray) -> None:
        t = self.node.get_clock().now().nanoseconds * 1e-9
        self.pub_goal.publish(cv.pose_stamped(t, self.frame_id, T_c_goal))


def spin(ex: SingleThreadedExecutor, seconds: float, until: Any = None, tick: Any = None) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if until is not None and until():
            return True
        ex.spin_once(timeout_sec=0.005)
        if tick is not None:
            tick()
    return until is not None and bool(until())


def run_once(
    render_process: bool,
    duration_s: float,
    camera_rate_hz: float,
    controller_rate_hz: float,
    domain_id: int,
    log_dir: Path | None,
) -> tuple[dict[str, Any], bool]:
    """One run of mock + tracker + controller.

    Returns:
        The figures (``None`` where not measured), and whether the nodes came up and exited
        cleanly.
    """
    topics = mock_topics()
    load_start = os.getloadavg()[0]
    mode = "render_process" if render_process else "render_in_node"
    nodes = {
        "mock_psm": (
            "rcm_control.nodes.mock_psm_node",
            [
                "-p",
                f"camera_rate_hz:={camera_rate_hz}",
                "-p",
                f"render_process:={str(render_process).lower()}",
            ],
        ),
        # the tracker on the mock's rig and image names
        "rcm_tracker": (
            "rcm_control.nodes.tracker_node",
            [
                "-p",
                f"rig:={topics['rig']}",
                "-p",
                f"image:={topics['image']}",
            ],
        ),
        "rcm_controller": (
            "rcm_control.nodes.controller_node",
            ["-p", f"rate_hz:={controller_rate_hz}"],
        ),
    }
    procs = [
        NodeProcess(mod, domain_id, args, log_dir / f"{mode}_{k}.log" if log_dir else None, k)
        for k, (mod, args) in nodes.items()
    ]
    kin = PsmKinematics.from_config()
    T_c_b, _ = load_hand_eye()
    trial = ThreadTrialConfig.from_yaml()
    goals = make_goals(
        kin, T_c_b, trial, np.random.default_rng(trial.seed), StereoCamera.from_config()
    )
    poses = [T for g in goals for T in (g.T_c_approach, g.T_c_grasp)]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        for p in procs:
            p.start()
        probe = Probe(ctx, topics)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(probe.node)
        ready = spin(ex, STARTUP_TIMEOUT_S, until=probe.ready)
        if not ready:
            print(
                f"{PROG}: not ready after {STARTUP_TIMEOUT_S:g} s (arm {probe.console.arm_state}, "
                f"tracker {probe.diag}, exited {[p.name for p in procs if not p.running()]})"
            )
        sent = {"k": 0, "t": 0.0}

        def next_goal() -> None:
            if time.monotonic() - sent["t"] >= GOAL_PERIOD_S:
                probe.goal(poses[sent["k"] % len(poses)])
                sent["k"] += 1
                sent["t"] = time.monotonic()

        spin(ex, 1.0, tick=next_goal)
        probe.clear()
        cpu0 = {p.name: cpu_s(p.pid) for p in procs}
        t0 = time.monotonic()
        spin(ex, duration_s, tick=next_goal)
        window = time.monotonic() - t0
        cpu1 = {p.name: cpu_s(p.pid) for p in procs}
        diag = dict(probe.diag)
        js = {
            "stamp": gap_figures(probe.js_stamp),
            "arrival": gap_figures(probe.js_arrival),
            "rate_hz": len(probe.js_stamp) / window,
        }
        camera = {
            "rate_hz": len(probe.image_stamp) / window,
            "stamp": gap_figures(probe.image_stamp),
        }
        ex.remove_node(probe.node)
        probe.node.destroy_node()
    finally:
        codes = {p.name: p.stop(10.0) for p in procs}
        rclpy.try_shutdown(context=ctx)

    def num(key: str) -> float | None:
        try:
            return float(diag[key])
        except (KeyError, ValueError):
            return None

    figures = {
        "measured_js": js,
        "camera": camera,
        "tracker": {"rate_hz": num("rate_hz"), "frames": num("frames")},
        "controller_servo_jv_rate_hz": probe.jv / window,
        "goals_sent": sent["k"],
        # CPU time per second of wall time [-] (1 = one core), with the children (render process)
        "cpu_cores": {k: (cpu1[k] - cpu0[k]) / window for k in cpu0},
        "load_avg_1min_start": load_start,
    }
    bad = {k: c for k, c in codes.items() if c != 0}
    if bad:
        print(f"{PROG}: {mode}: non-zero exit codes {bad}")
    return figures, ready and not bad


def memory_figures(t_s: list[float], rss: list[float | None]) -> dict[str, float | None]:
    """Growth [MB] and least-squares slope [MB/min] of resident memory samples (None if < 2)."""
    pts = np.array([(t, r) for t, r in zip(t_s, rss, strict=True) if r is not None], float)
    if len(pts) < 2:
        keys = ("start_mb", "end_mb", "growth_mb", "slope_mb_per_min", "soak_projection_mb")
        return dict.fromkeys(keys)
    slope = float(np.polyfit(pts[:, 0] / 60.0, pts[:, 1], 1)[0])
    return {
        "start_mb": float(pts[0, 1]),
        "end_mb": float(pts[-1, 1]),
        "growth_mb": float(pts[-1, 1] - pts[0, 1]),
        "slope_mb_per_min": slope,
        "soak_projection_mb": slope * SOAK_MINUTES,
    }


def run_memory(duration_s: float, domain_id: int, log_dir: Path | None) -> tuple[dict, bool]:
    """The mock alone: its and its render process's resident memory over ``duration_s``."""
    proc = NodeProcess(
        "rcm_control.nodes.mock_psm_node",
        domain_id,
        (),
        log_dir / "memory_mock_psm.log" if log_dir else None,
        "mock_psm",
    ).start()
    load_start = os.getloadavg()[0]
    t: list[float] = []
    rss: dict[str, list[float | None]] = {"mock_psm": [], "render_worker": []}
    try:
        time.sleep(MEMORY_WARMUP_S)
        t0 = time.monotonic()
        while proc.running():
            kids = children(proc.pid)
            t.append(time.monotonic() - t0)
            rss["mock_psm"].append(rss_mb(proc.pid))
            rss["render_worker"].append(rss_mb(kids[0]) if kids else None)
            if t[-1] >= duration_s:
                break
            time.sleep(MEMORY_SAMPLE_S)
        alive = proc.running()
    finally:
        code = proc.stop(10.0)
    figures = {name: memory_figures(t, r) for name, r in rss.items()}
    figures["samples"] = len(t)
    figures["load_avg_1min_start"] = load_start
    ok = alive and code == 0 and len(t) >= 2
    if not ok:
        print(f"{PROG}: --memory: mock alive {alive}, exit code {code}, {len(t)} samples")
    return figures, ok


def print_memory(f: dict[str, Any]) -> None:
    for name in ("mock_psm", "render_worker"):
        m = f[name]
        if m["growth_mb"] is None:
            print(f"  {name:14s} resident memory not measured")
            continue
        print(
            f"  {name:14s} resident memory {m['start_mb']:.1f} -> {m['end_mb']:.1f} MB "
            f"({m['growth_mb']:+.1f} MB), slope {m['slope_mb_per_min']:+.3f} MB/min, "
            f"{m['soak_projection_mb']:+.1f} MB over {SOAK_MINUTES:g} min",
            flush=True,
        )
    print(
        f"  {'':14s} {f['samples']} samples; load average at start {f['load_avg_1min_start']:.1f}"
    )


def print_figures(mode: str, f: dict[str, Any]) -> None:
    def ms(x: float | None) -> str:
        return "   n/a" if x is None else f"{x:6.1f}"

    s, a = f["measured_js"]["stamp"], f["measured_js"]["arrival"]
    print(
        f"  {mode:15s} measured_js {f['measured_js']['rate_hz']:5.1f} Hz, gaps (stamps) "
        f"p50 {ms(s['gap_p50_ms'])} p99 {ms(s['gap_p99_ms'])} max {ms(s['gap_max_ms'])} ms, "
        f"(arrival) p99 {ms(a['gap_p99_ms'])} max {ms(a['gap_max_ms'])} ms; "
        f"camera {f['camera']['rate_hz']:5.1f} Hz; tracker {f['tracker']['rate_hz']} Hz; "
        f"servo_jv {f['controller_servo_jv_rate_hz']:6.1f} Hz",
        flush=True,
    )
    cores = ", ".join(f"{k} {v:.2f}" for k, v in f["cpu_cores"].items())
    print(f"  {'':15s} CPU [cores]: {cores}; load average at start {f['load_avg_1min_start']:.1f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds measured per run")
    ap.add_argument("--camera-rate", type=float, default=30.0, help="mock camera rate [Hz]")
    ap.add_argument("--controller-rate", type=float, default=200.0, help="controller rate [Hz]")
    ap.add_argument(
        "--compare", action="store_true", help="also run with the renderer in the mock's process"
    )
    ap.add_argument(
        "--memory",
        action="store_true",
        help="measure the mock's resident memory growth instead (the mock alone)",
    )
    ap.add_argument("--logs", type=Path, default=None, help="directory for the nodes' logs")
    ap.add_argument("--json", metavar="PATH", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.duration <= 0.0:
        ap.error(f"--duration must be positive, got {args.duration}")
    if args.logs:
        args.logs.mkdir(parents=True, exist_ok=True)
    domain_id = fresh_domain_id()
    use_loopback_discovery(domain_id)
    if args.memory:
        print(
            f"mock PSM alone, resident memory every {MEMORY_SAMPLE_S:g} s for {args.duration:g} s "
            f"after {MEMORY_WARMUP_S:g} s (domain {domain_id}):"
        )
        mem, ok = run_memory(args.duration, domain_id, args.logs)
        print_memory(mem)
        if args.json:
            settings = {
                "duration_s": args.duration,
                "sample_s": MEMORY_SAMPLE_S,
                "warmup_s": MEMORY_WARMUP_S,
                "rmw": rclpy.get_rmw_implementation_identifier(),
            }
            write_json(args.json, PROG, argv, settings, {"memory": mem})
        return 0 if ok else 1
    print(
        f"mock PSM + tracker + controller processes, camera {args.camera_rate:g} Hz, controller "
        f"{args.controller_rate:g} Hz, {args.duration:g} s per run (domain {domain_id}):"
    )
    figures: dict[str, Any] = {}
    ok = True
    modes = ((False, "render_in_node"),) if args.compare else ()
    for render_process, mode in (*modes, (True, "render_process")):
        figures[mode], fine = run_once(
            render_process,
            args.duration,
            args.camera_rate,
            args.controller_rate,
            domain_id,
            args.logs,
        )
        print_figures(mode, figures[mode])
        ok = ok and fine
    if args.json:
        settings = {
            "duration_s": args.duration,
            "camera_rate_hz": args.camera_rate,
            "controller_rate_hz": args.controller_rate,
            "goal_period_s": GOAL_PERIOD_S,
            "rmw": rclpy.get_rmw_implementation_identifier(),
        }
        write_json(args.json, PROG, argv, settings, figures)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
