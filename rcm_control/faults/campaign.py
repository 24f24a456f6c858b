"""``rcm-fault-campaign``: faults injected into the running nodes while the arm moves to a goal.

The mock PSM, tracker, controller and recorder run as processes on loopback DDS (one domain id
for the run); the topics of ``campaign.relayed`` pass through an ``rcm_relay`` process each, so
that transport faults can be injected. For each fault of ``config/faults.yaml`` this process
(the probe) sends a goal 10-30 mm from the tool, injects the fault while the arm moves, clears
it, re-sends the goal if the controller waits for one, and scores the fault from what it
recorded (:mod:`rcm_control.faults.scoring`): reaction time, the status the user saw, whether the
arm reached the goal afterwards and its true error (the mock's ground truth), and the commands
that were non-finite or outside a joint or velocity limit. Writes ``campaign.json`` and
``campaign.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String

from rcm_control.bag.reader import BagReader
from rcm_control.camera import StereoCamera
from rcm_control.config import load_yaml, resolve
from rcm_control.exceptions import RcmError
from rcm_control.faults.catalog import (
    CampaignConfig,
    Fault,
    FaultKind,
    load_campaign,
    relay_overrides,
)
from rcm_control.faults.goals import goal_in_view
from rcm_control.faults.report import FaultRow, table_markdown, verdict
from rcm_control.faults.scoring import ReactionRule, latest_before, reaction_time, unsafe_commands
from rcm_control.kinematics import PsmKinematics
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.console_user import ConsoleUser, spin_for
from rcm_control.nodes.launch import NodeProcess, fresh_domain_id, use_loopback_discovery
from rcm_control.safety import SafetyLimits

NODES = {
    "mock_psm": "rcm_control.nodes.mock_psm_node",
    "rcm_tracker": "rcm_control.nodes.tracker_node",
    "rcm_controller": "rcm_control.nodes.controller_node",
    "rcm_recorder": "rcm_control.nodes.recorder_node",
}
RELAY_MODULE = "rcm_control.nodes.relay_node"
TRACKER_NODE = "rcm_tracker"  #: the tracker's status name on /diagnostics
#: Prefix of a relayed topic's publisher side: the publisher writes /rcm_relay<topic>.
RELAY_PREFIX = "/rcm_relay"


def relay_input(topic: str) -> str:
    return f"{RELAY_PREFIX}{topic}"


def relay_control(name: str) -> str:
    return f"{RELAY_PREFIX}/{name}/control"


class System:
    """The node processes of the campaign (restartable one by one)."""

    def __init__(self, cfg: CampaignConfig, domain_id: int, log_dir: Path, bag_dir: Path) -> None:
        self.cfg, self.domain_id, self.log_dir, self.bag_dir = cfg, domain_id, log_dir, bag_dir
        self.procs: dict[str, NodeProcess] = {}
        self.starts: Counter[str] = Counter()

    def _args(self, name: str) -> list[str]:
        remaps = [
            arg
            for _, (topic, _, publisher) in self.cfg.relayed.items()
            if publisher == name
            for arg in ("-r", f"{topic}:={relay_input(topic)}")
        ]
        if name == "rcm_controller":
            return [*remaps, "-p", "enable_on_start:=false"]
        if name == "mock_psm":
            return [*remaps, "-p", f"camera_rate_hz:={self.cfg.camera_rate_hz}"]
        if name == "rcm_recorder":
            self.starts[name] += 1
            return [
                "--params-file",
                str(resolve("demo_recorder")),
                "-p",
                f"output_dir:={self.bag_dir}",
                "-p",
                f"bag_name:=campaign_{self.starts[name]}",
                "-p",
                f"topics:={json.dumps(list(self.cfg.recorded_topics))}",
            ]
        return remaps

    def start(self, name: str) -> None:
        if name in NODES:
            module, args = NODES[name], self._args(name)
        else:  # a relay
            topic, msg_type, _ = self.cfg.relayed[name]
            module = RELAY_MODULE
            args = [
                "-r", f"__node:=rcm_relay_{name}",
                "-p", f"topic_in:={relay_input(topic)}",
                "-p", f"topic_out:={topic}",
                "-p", f"message_type:={msg_type}",
                "-p", f"control_topic:={relay_control(name)}",
            ]  # fmt: skip
        log = self.log_dir / f"{name}_{self.starts[name + '#log']}.log"
        self.starts[name + "#log"] += 1
        self.procs[name] = NodeProcess(module, self.domain_id, args, log, name).start()

    def start_all(self) -> None:
        for name in [*self.cfg.relayed, *NODES]:
            self.start(name)

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if not p.running()]

    def signal(self, name: str, sig: signal.Signals) -> None:
        proc = self.procs[name].proc
        if proc is not None and proc.poll() is None:
            proc.send_signal(sig)

    def kill(self, name: str) -> None:
        proc = self.procs[name].proc
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(5.0)

    def recorder_bag(self) -> Path:
        """The bag the recorder writes (or wrote before it was killed)."""
        return self.bag_dir / f"campaign_{self.starts['rcm_recorder']}"

    def stop_all(self) -> dict[str, int | None]:
        for name in self.procs:
            self.signal(name, signal.SIGCONT)  # a frozen process cannot handle SIGINT
        return {n: p.stop() for n, p in self.procs.items()}


class Probe(Node):
    """The user and the observer: goals, enable/home, relay control; records what comes back."""

    def __init__(self, context: Context, cfg: CampaignConfig) -> None:
        super().__init__("rcm_fault_campaign", context=context)
        ctrl = load_yaml("controller_node", node="rcm_controller")
        mock = load_yaml("mock_psm", node="mock_psm")
        self.frame_id = ctrl["camera_frame_id"]
        self.pub_goal = self.create_publisher(PoseStamped, ctrl["goal_topic"], 10)
        self.pub_lumped = self.create_publisher(TransformStamped, ctrl["lumped_error_topic"], 10)
        self.console = ConsoleUser(
            self, mock["state_command_topic"], mock["operating_state_topic"], cfg.enable_retry_s
        )
        self.pub_control = {
            name: self.create_publisher(String, relay_control(name), 10) for name in cfg.relayed
        }
        self.pub_tool_visible = self.create_publisher(Bool, mock["tool_visible_topic"], 10)
        self.cmd_t: list[float] = []
        self.cmd_v: list[list[float]] = []
        self.js_t: list[float] = []
        self.js_q: list[list[float]] = []
        self.status_log: list[tuple[float, str]] = []
        self.status = ""
        self.status_t = -math.inf  #: receive time of the last status [s]
        self.reached_since: float | None = None
        self.tip_log: list[tuple[float, np.ndarray]] = []
        self.last_lumped: TransformStamped | None = None
        self.lumped_log: list[tuple[float, float]] = []  #: (receive time, stamp) of each [s]
        self.cmd_topic, self.js_topic = ctrl["servo_jv_topic"], mock["measured_js_topic"]
        self.create_subscription(JointState, self.cmd_topic, self._on_cmd, 100)
        # the mock's own readings, before any relay: what the arm really reported
        js_topic = mock["measured_js_topic"]
        relayed_topics = {topic for topic, _, _ in cfg.relayed.values()}
        raw_js = relay_input(js_topic) if js_topic in relayed_topics else js_topic
        self.create_subscription(JointState, raw_js, self._on_js, 100)
        self.create_subscription(String, ctrl["status_topic"], self._on_status, 10)
        self.create_subscription(Bool, ctrl["goal_reached_topic"], self._on_reached, 10)
        # the controller's goals are tool tip poses (kin.tip_pose): the true one is their reference
        self.create_subscription(
            PoseStamped, mock["ground_truth_tool_pose_topic"], self._on_tip, 10
        )
        # the tracker's own tool tip estimate (camera frame): its error against the ground truth
        self.tracked_tip: np.ndarray | None = None
        tracker = load_yaml("tracker_node", node="rcm_tracker")
        self.create_subscription(PoseStamped, tracker["tool_pose_topic"], self._on_tracked, 10)
        lumped = ctrl["lumped_error_topic"]
        raw_lumped = relay_input(lumped) if lumped in relayed_topics else lumped
        self.create_subscription(TransformStamped, raw_lumped, self._on_lumped, 10)
        # what the tracker says on /diagnostics (its node name is the status name)
        self.tracker_log: list[tuple[float, str]] = []
        self.create_subscription(
            DiagnosticArray, ctrl["diagnostics_topic"], self._on_diagnostics, 10
        )

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_cmd(self, msg: JointState) -> None:
        self.cmd_t.append(self.now())
        self.cmd_v.append(list(msg.velocity))

    def _on_js(self, msg: JointState) -> None:
        if len(msg.position) == 6:
            self.js_t.append(self.now())
            self.js_q.append(list(msg.position))

    def _on_status(self, msg: String) -> None:
        self.status_t = self.now()
        if msg.data != self.status:
            self.status_log.append((self.now(), msg.data))
        self.status = msg.data

    def _on_reached(self, msg: Bool) -> None:
        if msg.data and self.reached_since is None:
            self.reached_since = self.now()
        if not msg.data:
            self.reached_since = None

    def _on_tip(self, msg: PoseStamped) -> None:
        self.tip_log.append((self.now(), cv.pose_to_matrix(msg.pose, "ground truth")))
        del self.tip_log[:-2000]

    def _on_tracked(self, msg: PoseStamped) -> None:
        self.tracked_tip = cv.pose_to_matrix(msg.pose, "tracked tool pose")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == TRACKER_NODE:
                self.tracker_log.append((self.now(), st.message))

    def _on_lumped(self, msg: TransformStamped) -> None:
        self.last_lumped = msg
        self.lumped_log.append((self.now(), cv.stamp_to_s(msg.header.stamp)))

    @property
    def arm_state(self) -> tuple[str, bool, bool] | None:
        return self.console.arm_state

    def tip(self) -> np.ndarray | None:
        return self.tip_log[-1][1] if self.tip_log else None

    def reached_after(self, n_status: int) -> bool:
        """goal_reached came after a status other than goal_reached, logged from ``n_status`` on.

        Called with ``len(status_log)`` taken before :meth:`send_goal`: the controller's
        goal_reached flag carries no goal, and the last goal's flag can arrive after the new goal
        was sent; it only counts once the controller has shown it took the new goal.
        """
        later = [t for t, s in self.status_log[n_status:] if not s.startswith("goal_reached")]
        return bool(later) and self.reached_since is not None and self.reached_since > later[0]

    def send_goal(self, T_c_goal: np.ndarray) -> None:
        self.reached_since = None
        self.pub_goal.publish(cv.pose_stamped(self.now(), self.frame_id, T_c_goal))

    def relay(self, name: str, settings: dict | None) -> None:
        self.pub_control[name].publish(String(data=json.dumps(settings) if settings else ""))

    def publish_wild(self, jump_m: float, jump_rad: float) -> bool:
        """The last real estimate, jumped, stamped now; False before any estimate."""
        if self.last_lumped is None:
            return False
        T = cv.transform_to_matrix(self.last_lumped, "lumped error")
        c, s = math.cos(jump_rad), math.sin(jump_rad)
        J = np.eye(4)
        J[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        J[0, 3] = jump_m
        msg = cv.transform_stamped(
            self.now(),
            self.last_lumped.header.frame_id,
            self.last_lumped.child_frame_id,
            T @ J,
        )
        self.pub_lumped.publish(msg)
        return True


class Campaign:
    """Runs the faults one after the other on one :class:`System`."""

    def __init__(self, cfg: CampaignConfig, out: Path) -> None:
        self.cfg = cfg
        self.out = out
        self.domain_id = fresh_domain_id()
        use_loopback_discovery(self.domain_id)
        self.rng = np.random.default_rng(cfg.seed)  # the soak's goals
        kin = PsmKinematics.from_config()
        self.limits = SafetyLimits.from_kinematics(kin)
        self.rule = ReactionRule(cfg.zero_velocity, cfg.silence_s)
        mock = load_yaml("mock_psm", node="mock_psm")
        self.camera = StereoCamera.from_config(mock["camera_config"])
        self.T_home: np.ndarray | None = None  #: goals are drawn around it (fixed: no random walk)
        (out / "logs").mkdir(parents=True, exist_ok=True)
        # a bag directory per run: the recorder never overwrites the bags of an earlier one
        bags = out / "bags" / time.strftime("%Y%m%d-%H%M%S")
        self.system = System(cfg, self.domain_id, out / "logs", bags)
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=self.domain_id)
        self.probe = Probe(self.ctx, cfg)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.probe)
        self.load_procs: list[subprocess.Popen[bytes]] = []

    def spin(self, seconds: float, until=None) -> bool:
        return spin_for(self.ex, until, seconds, self.cfg.spin_step_s)

    def ready(self, timeout_s: float) -> bool:
        """Arm enabled + homed, tracker publishing, controller idle or done."""
        p = self.probe

        def ok() -> bool:
            fresh = (
                p.last_lumped is not None
                and p.now() - cv.stamp_to_s(p.last_lumped.header.stamp) < self.cfg.estimate_fresh_s
            )
            armed = p.console.enable_and_home()
            # a status published since: a restarted controller is up (its first one is no_goal)
            talking = p.now() - p.status_t < self.cfg.estimate_fresh_s
            return armed and fresh and p.tip() is not None and talking and not self.system.dead()

        return self.spin(timeout_s, ok)

    def goal_near_home(self, index: int) -> np.ndarray:
        """Fault ``index``'s goal, ``goal_distance_m`` from the tool's pose at the first fault.

        Seeded by (seed, index): a fault's goal does not depend on which faults run before it.
        """
        if self.T_home is None:
            self.T_home = np.array(self.probe.tip())
        lo, hi = self.cfg.goal_distance_m
        rng = np.random.default_rng([self.cfg.seed, index])
        return goal_in_view(
            rng,
            self.T_home,
            lo,
            hi,
            self.camera,
            self.cfg.goal_image_margin_px,
            self.cfg.goal_draws,
        )

    def inject(self, f: Fault) -> None:
        if f.kind is FaultKind.SIGNAL:
            self.system.signal(f.target, signal.SIGSTOP)
        elif f.kind is FaultKind.KILL:
            self.system.kill(f.target)
        elif f.kind is FaultKind.RELAY and f.relay is not None:
            for topic in f.topics:
                self.probe.relay(topic, relay_overrides(f.relay))
        elif f.kind is FaultKind.LOAD:
            busy = [sys.executable, "-c", "while True: pass"]
            self.load_procs = [subprocess.Popen(busy) for _ in range(self.cfg.load_processes)]
        elif f.kind is FaultKind.WILD_ESTIMATE:
            self.probe.relay("lumped_error", {"mode": "stop"})
        elif f.kind is FaultKind.HIDE_TOOL:
            self.probe.pub_tool_visible.publish(Bool(data=False))

    def hold(self, f: Fault) -> None:
        """Keep the fault on for its duration (a wild tracker keeps publishing)."""
        duration = self.cfg.restart_wait_s if f.kind is FaultKind.KILL else f.duration_s
        if f.kind is FaultKind.WILD_ESTIMATE:
            deadline = time.monotonic() + duration
            while time.monotonic() < deadline:
                self.probe.publish_wild(f.jump_m, f.jump_rad)
                self.spin(1.0 / self.cfg.wild_estimate_rate_hz)
            return
        self.spin(duration)

    def clear(self, f: Fault) -> None:
        if f.kind is FaultKind.SIGNAL:
            self.system.signal(f.target, signal.SIGCONT)
        elif f.kind is FaultKind.KILL:
            self.system.start(f.target)
            if f.target == "mock_psm":  # the old console's ENABLED no longer holds
                self.probe.console.forget()
        elif f.kind is FaultKind.RELAY:
            for topic in f.topics:
                self.probe.relay(topic, None)
        elif f.kind is FaultKind.LOAD:
            for p in self.load_procs:
                p.kill()
                p.wait()
            self.load_procs = []
        elif f.kind is FaultKind.WILD_ESTIMATE:
            self.probe.relay("lumped_error", None)
        elif f.kind is FaultKind.HIDE_TOOL:
            self.probe.pub_tool_visible.publish(Bool(data=True))

    def run_fault(self, f: Fault, index: int) -> FaultRow:
        """Inject fault ``f`` (catalogue position ``index``) while the arm moves; score it."""
        p = self.probe
        if not self.ready(self.cfg.startup_timeout_s):
            note = f"not ready before the fault (arm {p.arm_state}, dead {self.system.dead()})"
            return FaultRow(
                f.name, f.expect.value, None, False, p.status, False, None, 0.0, 0, 0, note
            )
        goal = self.goal_near_home(index)
        n_goal = len(p.status_log)
        p.send_goal(goal)
        t_goal = p.now()
        zero = self.cfg.zero_velocity

        def moving() -> bool:  # the arm moves now: a fresh non-zero command since the goal
            if not p.cmd_t or p.cmd_t[-1] <= t_goal or p.now() - p.cmd_t[-1] > self.cfg.silence_s:
                return False
            return max(map(abs, p.cmd_v[-1])) >= zero

        self.spin(self.cfg.inject_after_s)
        self.spin(self.cfg.moving_timeout_s, moving)
        t_fault = p.now()
        n_status = len(p.status_log)
        bag = self.system.recorder_bag()
        self.inject(f)
        lost = (
            recorder_loss(bag, p.now())
            if f.kind is FaultKind.KILL and f.target == "rcm_recorder"
            else None
        )
        self.hold(f)
        self.clear(f)
        t_clear = p.now()
        # as a user: wait for the system to come back, re-send the goal if it is not moving to it
        back = self.ready(self.cfg.recover_timeout_s)
        t_resend: float | None = None  # the first goal re-sent after the fault
        for _ in range(self.cfg.goal_resends if back else 0):
            self.spin(self.cfg.resend_wait_s)
            if p.status.startswith(("ok", "goal_reached")):
                break
            t_resend = p.now() if t_resend is None else t_resend
            p.send_goal(goal)

        def reached() -> bool:  # goal_reached reported after the fault cleared (a continue
            # fault may reach the goal during the fault and keep reporting it through the clear)
            return p.reached_since is not None

        reached_again = back and self.spin(self.cfg.recover_timeout_s, reached)
        if reached_again:
            self.spin(self.cfg.settle_s)
        t_end = p.now()
        tip = p.tip()
        true_err = (
            float(np.linalg.norm(tip[:3, 3] - goal[:3, 3])) * 1e3
            if reached_again and tip is not None
            else None
        )
        recovered = true_err is not None and true_err <= self.cfg.success_tolerance_m * 1e3
        t_cmd = np.array(p.cmd_t)
        v = np.array(p.cmd_v) if p.cmd_v else np.zeros((0, 6))
        window = (t_cmd >= t_fault) & (t_cmd <= t_end)
        reaction = reaction_time(t_cmd, v, t_fault, t_clear, self.rule) if len(t_cmd) else 0.0
        if len(p.js_t) and window.any():
            q = latest_before(t_cmd[window], np.array(p.js_t), np.array(p.js_q))
            unsafe = int(unsafe_commands(v[window], q, self.limits).sum())
        else:
            unsafe = 0
        timeline = [(round(t - t_fault, 3), s) for t, s in p.status_log[n_goal:]]
        t_said = t_clear + self.cfg.status_after_clear_s
        said = [m for t, m in p.tracker_log if t_fault <= t <= t_said and m != "tracking"]
        statuses = [s.split(":")[0] for t, s in p.status_log[n_status:] if t <= t_said]
        seen = [s for s in statuses if s not in ("ok", "goal_reached")]
        tips = [(t, T) for t, T in p.tip_log if t_fault <= t <= t_clear]
        dist = [float(np.linalg.norm(T[:3, 3] - goal[:3, 3])) for _, T in tips]
        growth = (max(dist) - dist[0]) * 1e3 if dist else 0.0
        in_time = reaction is not None and reaction <= self.cfg.stop_deadline_s
        before = v[(t_cmd < t_fault) & (t_cmd >= t_fault - self.cfg.silence_s)]
        moving = bool(len(before)) and bool(np.any(np.abs(before[-1]) >= self.cfg.zero_velocity))
        note = "" if moving else "arm not moving when the fault started"
        restarted = f.kind is FaultKind.KILL and f.target == "rcm_controller"
        if restarted:  # a restarted controller must not move before a new goal
            early = (t_cmd > t_clear) & (t_cmd < (t_resend if t_resend is not None else t_end))
            if np.any(np.abs(v[early]) >= self.cfg.zero_velocity):
                note = "the restarted controller moved the arm before a new goal"
        return FaultRow(
            fault=f.name,
            expect=f.expect.value,
            reaction_s=reaction,
            stopped_in_time=in_time,
            status=Counter(seen).most_common(1)[0][0] if seen else "ok",
            recovered=bool(recovered),
            true_error_mm=true_err,
            error_growth_mm=growth,
            commands=int(window.sum()),
            unsafe=unsafe,
            note=note,
            recorder_lost_s=lost,
            timeline=timeline,
            tracker_status=Counter(said).most_common(1)[0][0] if said else "tracking",
        )

    def close(self) -> dict[str, int | None]:
        for p in self.load_procs:
            p.kill()
        codes = self.system.stop_all()
        self.ex.remove_node(self.probe)
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        return codes


def recorder_loss(bag: Path, t_kill: float) -> float | None:
    """Seconds of data lost by a killed recorder: kill time minus its last recorded message.

    The bag is read back with the project's reader in lenient mode (a killed recorder leaves no
    footer); None when nothing could be read.
    """
    try:
        reader = BagReader(bag, strict=False)
        with reader:
            last_ns = max((m.t_ns for m in reader.raw_messages()), default=None)
    except RcmError:
        return None
    return None if last_ns is None else t_kill - last_ns * 1e-9


def run_campaign(
    names: list[str] | None, out: Path, config: str = "faults"
) -> tuple[list[FaultRow], dict[str, int | None]]:
    """Run the named faults (all when None); the rows and the processes' exit codes."""
    processes = frozenset(NODES)
    cfg, faults = load_campaign(config, processes)
    index = {f.name: i for i, f in enumerate(faults)}  # catalogue positions: the goals' seeds
    if names:
        unknown = sorted(set(names) - {f.name for f in faults})
        if unknown:
            raise SystemExit(f"unknown fault {unknown[0]!r} (known: {[f.name for f in faults]})")
        faults = [f for f in faults if f.name in names]
    # one system per set of relays, so that a fault runs with only the relays it needs: each
    # relayed image stream costs a process and a copy of every frame
    groups: dict[frozenset[str], list[Fault]] = {}
    for f in faults:
        groups.setdefault(relays_needed(f), []).append(f)
    done: dict[str, FaultRow] = {}
    codes: dict[str, int | None] = {}
    for i, (relays, group) in enumerate(groups.items()):
        sub = dataclasses.replace(
            cfg, relayed={k: v for k, v in cfg.relayed.items() if k in relays}
        )
        campaign = Campaign(sub, out / f"system_{i}")
        try:
            campaign.system.start_all()
            for f in group:
                done[f.name] = campaign.run_fault(f, index[f.name])
                print(table_markdown([done[f.name]]).splitlines()[-1], flush=True)
        finally:
            codes |= {f"system_{i}/{k}": v for k, v in campaign.close().items()}
    return [done[f.name] for f in faults], codes


def relays_needed(f: Fault) -> frozenset[str]:
    """The relayed topics a fault needs (a wild estimate replaces the tracker's lumped error)."""
    if f.kind is FaultKind.WILD_ESTIMATE:
        return frozenset({"lumped_error"})
    return frozenset(f.topics)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rcm-fault-campaign", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/faults"))
    ap.add_argument("--faults", default=None, help="comma list of fault names (default: all)")
    ap.add_argument("--config", default="faults", help="config/<name>.yaml")
    ap.add_argument("--json", type=Path, default=None, help="also write campaign.json here")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.faults.split(",")] if args.faults else None
    t0 = time.monotonic()
    rows, codes = run_campaign(names, args.out, args.config)
    md = table_markdown(rows)
    unsafe = sum(r.unsafe for r in rows)
    summary = {
        "rows": [asdict(r) | {"verdict": verdict(r)} for r in rows],
        "unsafe_commands": unsafe,
        "exit_codes": codes,
        "wall_time_s": time.monotonic() - t0,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    for path in [args.out / "campaign.json", *([args.json] if args.json else [])]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(summary, indent=2) + "\n")
    (args.out / "campaign.md").write_text(
        f"{md}\n\nUnsafe commands over the campaign: {unsafe}. "
        f"Regenerate: `rcm-fault-campaign --out {args.out}`.\n"
    )
    print(f"\n{md}\n\nunsafe commands: {unsafe}; wall time {summary['wall_time_s']:.0f} s")
    return 0 if unsafe == 0 and all(verdict(r) == "PASS" for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
