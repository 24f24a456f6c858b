"""``rcm-demo``, the main job: mock PSM, tracker and controller as processes, a thread-grasp trial.

For each controller of ``config/demo.yaml`` the three nodes are started on localhost (DDS on
loopback, one domain id for the run), this process enables and homes the arm on its
``state_command`` as a user does (the mock starts DISABLED, as a console), sends the approach and
grasp goals of 20 thread points, scores every grasp from the mock's ground truth, and stops the
nodes with SIGINT. Writes ``report.json`` and ``report.md`` and the nodes' logs to ``--out``.

The report's real-time figures per trial (:mod:`rcm_control.demo.timing`): the tracker's
processed frame rate and frames dropped over the goals (its ``/diagnostics``, the camera's
``camera_info`` count), the mock's ``measured_js`` gaps and the controller's ``measured_js`` ->
``servo_jv`` latency, both from the header stamps in the recorded bag (the gaps from this
process's subscription when not recording; no latency then).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import Counter
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Bool, String

from rcm_control.bag.reader import BagReader
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import load_yaml, resolve
from rcm_control.demo.thread_trial import (
    GoalResult,
    GraspGoal,
    ThreadTrialConfig,
    TrialReport,
    grasp_error,
    make_goals,
)
from rcm_control.demo.timing import gap_figures, latency_figures, tracker_figures
from rcm_control.kinematics import PsmKinematics
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.console_user import ConsoleUser, spin_for
from rcm_control.nodes.launch import NodeProcess, fresh_domain_id, use_loopback_discovery

#: Name of the tracker node's status in /diagnostics.
TRACKER_DIAGNOSTICS = "rcm_tracker"
#: [messages] queue of this process's measured_js subscription: deep, so that its own stalls do
#: not look like gaps of the mock.
JS_QUEUE_DEPTH = 1000

NODES = {
    "mock_psm": "rcm_control.nodes.mock_psm_node",
    "rcm_tracker": "rcm_control.nodes.tracker_node",
    "rcm_controller": "rcm_control.nodes.controller_node",
}


class DemoProbe(Node):
    """Sends goals to the controller and listens to its status and to the ground truth."""

    def __init__(self, context: Context, ctrl_params: dict, mock_params: dict) -> None:
        super().__init__("rcm_demo", context=context)
        self.frame_id = ctrl_params["camera_frame_id"]
        self.pub_goal = self.create_publisher(PoseStamped, ctrl_params["goal_topic"], 10)
        self.pub_jaw = self.create_publisher(JointState, ctrl_params["jaw_goal_topic"], 10)
        self.reached = False
        self.reached_since: float | None = None
        self.status = ""
        self.T_c_jaw_tip: np.ndarray | None = None
        self.create_subscription(Bool, ctrl_params["goal_reached_topic"], self._on_reached, 10)
        self.create_subscription(String, ctrl_params["status_topic"], self._on_status, 10)
        self.create_subscription(
            PoseStamped, mock_params["ground_truth_jaw_tip_topic"], self._on_gt, 10
        )
        # the user's side of the console: enable + home, then watch the arm's state
        self.console = ConsoleUser(
            self, mock_params["state_command_topic"], mock_params["operating_state_topic"]
        )
        # real-time figures: the tracker's diagnostics, camera frames, joint-state stamps
        self.diag: dict[str, str] = {}
        self.camera_frames = 0
        self.js_stamps: list[float] = []
        self.create_subscription(
            DiagnosticArray, ctrl_params["diagnostics_topic"], self._on_diag, 10
        )
        rig = mock_params["stereo_rig"].rstrip("/")
        self.create_subscription(CameraInfo, f"{rig}/left/camera_info", self._on_info, 10)
        self.create_subscription(
            JointState, mock_params["measured_js_topic"], self._on_js, JS_QUEUE_DEPTH
        )

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == TRACKER_DIAGNOSTICS:
                self.diag = {kv.key: kv.value for kv in st.values}

    def _on_info(self, msg: CameraInfo) -> None:
        self.camera_frames += 1

    def _on_js(self, msg: JointState) -> None:
        self.js_stamps.append(cv.stamp_to_s(msg.header.stamp))

    @property
    def arm_state(self) -> tuple[str, bool, bool] | None:
        return self.console.arm_state

    def enable_and_home(self) -> bool:
        """Send enable + home once the console listens; True when the arm is ready."""
        return self.console.enable_and_home()

    def _on_reached(self, msg: Bool) -> None:
        if msg.data and not self.reached:
            self.reached_since = time.monotonic()
        self.reached = msg.data
        if not msg.data:
            self.reached_since = None

    def _on_status(self, msg: String) -> None:
        self.status = msg.data

    def _on_gt(self, msg: PoseStamped) -> None:
        self.T_c_jaw_tip = cv.pose_to_matrix(msg.pose, "ground truth")

    def send(self, T_c_goal: np.ndarray, jaw: float) -> None:
        t = self.get_clock().now().nanoseconds * 1e-9
        self.reached, self.reached_since = False, None
        self.pub_jaw.publish(cv.joint_state(t, ["jaw"], [jaw]))
        self.pub_goal.publish(cv.pose_stamped(t, self.frame_id, T_c_goal))


def tracker_args(mock_params: dict) -> list[str]:
    """The mock's image topics for the tracker: its ``rig`` and ``image`` parameters."""
    rig = mock_params["stereo_rig"]
    image = mock_params["stereo_image"]
    return [
        "-p",
        f"rig:={rig}",
        "-p",
        f"image:={image}",
    ]


def run_trial(
    name: str,
    goals: list[GraspGoal],
    cfg: ThreadTrialConfig,
    domain_id: int,
    log_dir: Path,
    bag_dir: Path | None = None,
) -> tuple[list[GoalResult], str, dict]:
    """One controller's trial (recorded into ``bag_dir/<name>`` unless None).

    Returns the results, a note if start-up failed or a process exited with an error, and the
    trial's live real-time figures (the bag's are added by :func:`bag_timing`).
    """
    ctrl_params = load_yaml("controller_node", node="rcm_controller")
    mock_params = load_yaml("mock_psm", node="mock_psm")
    timing: dict = {}
    procs = [
        NodeProcess(
            mod,
            domain_id,
            {
                "rcm_controller": [
                    "-p",
                    f"controller:={name}",
                    "-p",
                    f"rate_hz:={cfg.controller_rate_hz}",
                ],
                "mock_psm": ["-p", f"camera_rate_hz:={cfg.camera_rate_hz}"],
                "rcm_tracker": tracker_args(mock_params),
            }.get(key, []),
            log_dir / f"{name}_{key}.log",
            key,
        )
        for key, mod in NODES.items()
    ]
    if bag_dir is not None:
        rec_args = [
            "--params-file",
            str(resolve("demo_recorder")),
            "-p",
            f"output_dir:={bag_dir}",
            "-p",
            f"bag_name:={name}",
        ]
        procs.insert(
            0,
            NodeProcess(
                "rcm_control.nodes.recorder_node",
                domain_id,
                rec_args,
                log_dir / f"{name}_recorder.log",
                "rcm_recorder",
            ),
        )
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    results: list[GoalResult] = []
    note = ""
    try:
        for p in procs:
            p.start()
        probe = DemoProbe(ctx, ctrl_params, mock_params)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(probe)
        ready = spin_for(
            ex,
            lambda: (
                probe.enable_and_home()
                and probe.T_c_jaw_tip is not None
                and probe.status.startswith("no_goal")
            ),
            cfg.startup_timeout_s,
        )
        if not ready:
            dead = [p.name for p in procs if not p.running()]
            return (
                [],
                (
                    f"{name}: nodes not ready after {cfg.startup_timeout_s} s "
                    f"(arm {probe.arm_state}, status {probe.status!r}, exited: {dead})"
                ),
                timing,
            )
        diag_start, frames_start, t_start = dict(probe.diag), probe.camera_frames, time.monotonic()
        wall_start = probe.get_clock().now().nanoseconds * 1e-9
        probe.js_stamps.clear()
        for g in goals:
            t0 = time.monotonic()

            def settled() -> bool:
                return (
                    probe.reached_since is not None
                    and time.monotonic() - probe.reached_since >= cfg.settle_s
                )

            probe.send(g.T_c_approach, cfg.jaw_opening)
            approach = spin_for(ex, settled, cfg.approach_timeout_s)
            probe.send(g.T_c_grasp, cfg.jaw_opening)
            grasp = spin_for(ex, settled, cfg.reach_timeout_s)
            err = grasp_error(probe.T_c_jaw_tip, g.point_c)
            results.append(
                GoalResult(
                    name,
                    g.index,
                    err <= cfg.success_tolerance_m,
                    err * 1e3,
                    approach,
                    grasp,
                    time.monotonic() - t0,
                    probe.status.split(":")[0],
                )
            )
            print(
                f"  {name:8s} goal {g.index:2d}: grasp error {err * 1e3:6.2f} mm "
                f"{'OK ' if results[-1].success else 'MISS'} ({results[-1].final_status})",
                flush=True,
            )
        timing["tracker"] = tracker_figures(
            diag_start,
            probe.diag,
            probe.camera_frames - frames_start,
            time.monotonic() - t_start,
        )
        timing["measured_js"] = {"source": "live", **gap_figures(probe.js_stamps)}
        # the goals' window on the nodes' clock: the bag's figures cover the same span
        timing["window"] = (wall_start, probe.get_clock().now().nanoseconds * 1e-9)
        ex.remove_node(probe)
        probe.destroy_node()
    finally:
        codes = {p.name: p.stop() for p in procs}
        rclpy.try_shutdown(context=ctx)
        bad = {k: v for k, v in codes.items() if v not in (0, None)}
        if bad:
            note = (note + " " if note else "") + f"{name}: non-zero exit codes {bad}"
    return results, note, timing


def fresh_run_dir(parent: Path) -> Path:
    """A new directory ``parent/<UTC time>[-k]`` for this run's bags (the recorder never overwrites)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    path, k = parent / stamp, 1
    while path.exists():
        path, k = parent / f"{stamp}-{k}", k + 1
    path.mkdir(parents=True)
    return path


def bag_summary(
    bag_dir: Path, controllers: tuple[str, ...], timing: dict[str, dict] | None = None
) -> list[str]:
    """One line per recorded bag, read back with the bag reader: messages per topic.

    Also puts each bag's ``measured_js`` gaps and ``measured_js`` -> ``servo_jv`` latency over
    the trial's goals (``timing[controller]["window"]``, taken out) into ``timing[controller]``
    (see the module docstring).
    """
    mock = load_yaml("mock_psm", node="mock_psm")
    js_topic, jv_topic = mock["measured_js_topic"], mock["servo_jv_topic"]
    lines = []
    for name in controllers:
        path = bag_dir / name
        if not path.exists():
            lines.append(f"bag {path}: missing")
            continue
        reader = BagReader(path, strict=False)  # a damaged bag is reported, never fatal
        counts: Counter[str] = Counter()
        js_stamps, jv_stamps = [], []
        with reader:
            for m in reader.messages():
                counts[m.topic] += 1
                if m.topic == js_topic:
                    js_stamps.append(cv.stamp_to_s(m.msg.header.stamp))
                elif m.topic == jv_topic:
                    jv_stamps.append(cv.stamp_to_s(m.msg.header.stamp))
        if timing is not None and name in timing and "window" in timing[name]:
            t = timing[name]
            t0, t1 = t.pop("window")
            js = [x for x in js_stamps if t0 <= x <= t1]
            t["measured_js"] = {"source": "bag", **gap_figures(js)}
            t["controller"] = latency_figures(js, [x for x in jv_stamps if t0 <= x <= t1])
        if reader.problems:
            lines.append(f"bag {path}: problems {[str(p) for p in reader.problems]}")
        lines.append(
            f"bag {path}: {sum(counts.values())} messages, "
            f"{counts.get('/PSM1/servo_jv', 0)} servo_jv, "
            f"{counts.get('/rcm_tracker/lumped_error', 0)} lumped_error, "
            f"{counts.get('/ground_truth/PSM1/tool_pose', 0)} ground-truth poses"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rcm-demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/demo"))
    ap.add_argument("--goals", type=int, default=None, help="override n_goals (quick runs)")
    ap.add_argument("--controllers", default=None, help="comma list, e.g. rr,ik")
    ap.add_argument("--no-record", action="store_true", help="do not record MCAP bags")
    args = ap.parse_args(argv)
    cfg = ThreadTrialConfig.from_yaml()
    if args.goals is not None:
        cfg = dataclasses.replace(cfg, n_goals=args.goals)
    controllers = tuple(args.controllers.split(",")) if args.controllers else cfg.controllers
    domain_id = fresh_domain_id()
    use_loopback_discovery(domain_id)
    kin = PsmKinematics.from_config()
    T_c_b_true, _ = load_hand_eye()
    goals = make_goals(
        kin, T_c_b_true, cfg, np.random.default_rng(cfg.seed), StereoCamera.from_config()
    )
    args.out.mkdir(parents=True, exist_ok=True)
    report = TrialReport()
    t_start = time.monotonic()
    print(
        f"thread-grasp demo: {len(goals)} goals x {list(controllers)}, ROS_DOMAIN_ID={domain_id}"
        ", discovery LOCALHOST",
        flush=True,
    )
    bag_dir = None if args.no_record else fresh_run_dir(args.out / "bags")
    failed = False
    for name in controllers:
        results, note, timing = run_trial(name, goals, cfg, domain_id, args.out, bag_dir)
        report.results += results
        report.timing[name] = timing
        if note:
            report.notes.append(note)
            print("  " + note, flush=True)
            failed = failed or "non-zero exit codes" in note
    if bag_dir is not None:
        report.notes += bag_summary(bag_dir, controllers, report.timing)
    for t in report.timing.values():
        t.pop("window", None)  # used by bag_summary only
    report.notes.append(f"wall time {time.monotonic() - t_start:.1f} s")
    report.write(args.out, controllers, cfg.success_tolerance_m)
    print("\n" + report.table_markdown(controllers))
    print(f"report: {args.out / 'report.md'}  ({report.notes[-1]})")
    if failed:
        print("a node process exited with an error (see the notes above and the logs)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
