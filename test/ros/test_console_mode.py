"""The mock PSM node across processes: switching between servo_jp and servo_jv as a CRTK client does.

Unstamped JointState commands with names, at 100 Hz, as CRTK Python clients send them.
"""

import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from crtk_msgs.msg import OperatingState, StringStamped
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

from rcm_control.interfaces.build import HERE
from rcm_control.nodes.launch import NodeProcess, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]
NAMES = ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"]
MOCK_ARGS = ["-p", "camera_rate_hz:=0.0", "-p", "console_initial_state:=ENABLED"]
MOCK_ARGS += ["-p", "console_initial_homed:=true"]


@pytest.fixture
def mock(domain_id, tmp_path):
    proc = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id, MOCK_ARGS, tmp_path / "mock.log"
    ).start()
    yield proc
    proc.stop()


class Client:
    """A CRTK-style client: latest measured_js, servo_jp / servo_jv streamed at a fixed rate."""

    def __init__(self, ctx, executor):
        self.node = rclpy.create_node("console_mode_client", context=ctx)
        self.ex = executor
        executor.add_node(self.node)
        self.q = None
        self.node.create_subscription(JointState, "/PSM1/measured_js", self._on_js, 10)
        self.jp = self.node.create_publisher(JointState, "/PSM1/servo_jp", 10)
        self.jv = self.node.create_publisher(JointState, "/PSM1/servo_jv", 10)

    def _on_js(self, msg):
        self.q = np.array(msg.position)

    def spin_for(self, seconds, publish=None, rate_hz=100.0):
        t_next, end = time.monotonic(), time.monotonic() + seconds
        while time.monotonic() < end:
            if publish and time.monotonic() >= t_next:
                publish()
                t_next += 1.0 / rate_hz
            self.ex.spin_once(timeout_sec=max(0.0, min(0.002, t_next - time.monotonic())))

    def ready(self, timeout_s=30.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not (
            self.q is not None
            and self.jp.get_subscription_count() > 0
            and self.jv.get_subscription_count() > 0
        ):
            self.ex.spin_once(timeout_sec=0.05)
        return self.q is not None

    def servo_jp(self, q):
        return lambda: self.jp.publish(JointState(name=NAMES, position=[float(x) for x in q]))

    def servo_jv(self, v):
        return lambda: self.jv.publish(JointState(name=NAMES, velocity=[float(x) for x in v]))


def test_servo_jp_then_servo_jv_then_servo_jp(mock, ros_context, executor):
    c = Client(ros_context, executor)
    assert c.ready(), "no measured_js from the mock"
    q0 = c.q.copy()
    c.spin_for(3.0, c.servo_jp(q0))
    y0 = c.q[0]
    c.spin_for(1.0, c.servo_jv([0.05, 0, 0, 0, 0, 0]))
    c.spin_for(0.1)
    moved = c.q[0] - y0
    # 0.05 rad expected. A lost mode switch moves nothing (the arm holds the servo_jp goal, or a
    # late servo_jp pulls it back there); a loaded 2-core machine can stall commands past the
    # 0.05 s command timeout and lose part of the motion (0.021 rad seen), never all of it
    assert 0.005 < moved < 0.07, f"yaw moved {moved:.4f} rad under 1 s of 0.05 rad/s"
    goal = c.q.copy()
    goal[0] -= 0.03
    c.spin_for(1.0, c.servo_jp(goal))
    c.spin_for(0.1)
    np.testing.assert_allclose(c.q, goal, atol=1e-6)
    assert mock.running()


# ---------------------------------------------------------------------- crtk_msgs in the venv
PUBLISHER = """
import sys, rclpy
from rclpy.qos import QoSProfile, DurabilityPolicy
from crtk_msgs.msg import OperatingState
rclpy.init()
n = rclpy.create_node("crtk_pub")
qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = n.create_publisher(OperatingState, "/crtk_test/operating_state", qos)
m = OperatingState(state="ENABLED", is_homed=True, is_busy=False)
m.header.frame_id = "PSM1"
m.header.stamp.sec = 42
pub.publish(m)
rclpy.spin(n)
"""


def test_crtk_messages_round_trip_across_processes_with_the_spec_type_hash(
    domain_id, ros_context, executor, spin_until, tmp_path
):
    assert StringStamped(string="enable").string == "enable"
    script = tmp_path / "pub.py"
    script.write_text(PUBLISHER)
    proc = subprocess.Popen([sys.executable, str(script)], env=ros_env(domain_id))
    try:
        node = rclpy.create_node("crtk_sub", context=ros_context)
        executor.add_node(node)
        got = []
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(OperatingState, "/crtk_test/operating_state", got.append, qos)
        assert spin_until(executor, lambda: got, 30), "no OperatingState from the other process"
        m = got[0]
        assert (m.state, m.is_homed, m.is_busy) == ("ENABLED", True, False)
        assert (m.header.frame_id, m.header.stamp.sec) == ("PSM1", 42)
        info = node.get_publishers_info_by_topic("/crtk_test/operating_state")
        assert info and info[0].topic_type == "crtk_msgs/msg/OperatingState"
        rclpy_hash = str(info[0].topic_type_hash)
    finally:
        proc.terminate()
        try:  # the round trip is the test, not how fast a loaded machine tears DDS down
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
    # the hash of the CRTK definition computed independently (rosbags)
    ts = get_typestore(Stores.ROS2_JAZZY)
    for name in ("OperatingState", "StringStamped"):
        text = (HERE / "crtk_msgs" / "msg" / f"{name}.msg").read_text()
        ts.register(get_types_from_msg(text, f"crtk_msgs/msg/{name}"))
    assert rclpy_hash == ts.hash_rihs01("crtk_msgs/msg/OperatingState"), rclpy_hash


# ---------------------------------------------------------------------- console mode, end to end
CTRL_ARGS = ["-p", "rate_hz:=100.0", "-p", "enable_on_start:=false"]
CYCLES = 2  # the controller must stop within this many control cycles of a state change
MOVING = ("ok", "goal_reached")  # controller statuses that move the arm


class User:
    """Plays the user and the tracker: goals, state commands, an exact (identity) estimate."""

    def __init__(self, ctx, executor):
        from geometry_msgs.msg import TransformStamped
        from std_msgs.msg import String

        from rcm_control.camera import load_hand_eye
        from rcm_control.kinematics import PsmKinematics
        from rcm_control.nodes import conversions as cv

        self.cv, self.kin = cv, PsmKinematics.from_config()
        self.T_c_b = load_hand_eye()[1]
        n = self.node = rclpy.create_node("console_user", context=ctx)
        self.ex = executor
        executor.add_node(n)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.q, self.state, self.status, self.errors, self.jv = None, None, "", [], []
        n.create_subscription(JointState, "/PSM1/measured_js", self._on_js, 10)
        n.create_subscription(OperatingState, "/PSM1/operating_state", self._on_state, latched)
        n.create_subscription(String, "/PSM1/error", lambda m: self.errors.append(m.data), latched)
        n.create_subscription(
            String, "/rcm_controller/status", lambda m: setattr(self, "status", m.data), 10
        )
        n.create_subscription(JointState, "/PSM1/servo_jv", self._on_jv, 100)
        self.pub_goal = n.create_publisher(
            __import__("geometry_msgs.msg").msg.PoseStamped, "/rcm_controller/goal", 10
        )
        self.pub_cmd = n.create_publisher(StringStamped, "/PSM1/state_command", 10)
        self.pub_jp = n.create_publisher(JointState, "/PSM1/servo_jp", 10)
        self.pub_jv = n.create_publisher(JointState, "/PSM1/servo_jv", 10)
        self.pub_lumped = n.create_publisher(TransformStamped, "/rcm_tracker/lumped_error", 10)
        self.pub_corr = n.create_publisher(JointState, "/rcm_tracker/in_view_correction", 10)
        n.create_timer(0.02, self._estimate)

    def _on_js(self, m):
        self.q = np.array(m.position)

    def _on_state(self, m):
        self.state = (m.state, m.is_homed, m.is_busy, self.cv.stamp_to_s(m.header.stamp))

    def _on_jv(self, m):
        self.jv.append((self.cv.stamp_to_s(m.header.stamp), float(np.abs(m.velocity).max())))

    def _estimate(self):
        t = time.time()
        self.pub_lumped.publish(self.cv.transform_stamped(t, "b-", "b+", np.eye(4)))
        self.pub_corr.publish(
            self.cv.corrections_to_msg(t, self.kin, np.zeros(self.kin.n_in), 0.0)
        )

    def spin(self, seconds=None, until=None, timeout=30.0):
        end = time.monotonic() + (seconds if seconds is not None else timeout)
        while time.monotonic() < end:
            if until is not None and until():
                return True
            self.ex.spin_once(timeout_sec=0.005)
        return until() if until is not None else True

    def command(self, *cmds):
        for c in cmds:
            self.pub_cmd.publish(StringStamped(string=c))

    def goal(self, dq):
        q = self.q + np.asarray(dq)
        self.pub_goal.publish(
            self.cv.pose_stamped(0.0, "/endoscope/left_frame", self.T_c_b @ self.kin.tip_pose(q))
        )

    def moving_commands_after(self, t_state):
        return sum(1 for t, v in self.jv if t > t_state and v > 0.0)

    def still(self, seconds):
        q = self.q.copy()
        self.spin(seconds)
        return float(np.abs(self.q - q).max())


@pytest.fixture
def console_rig(domain_id, tmp_path):
    procs = [
        NodeProcess(
            "rcm_control.nodes.mock_psm_node",
            domain_id,
            ["-p", "camera_rate_hz:=0.0"],
            tmp_path / "mock.log",
        ),
        NodeProcess(
            "rcm_control.nodes.controller_node", domain_id, CTRL_ARGS, tmp_path / "ctrl.log"
        ),
    ]
    for p in procs:
        p.start()
    yield procs
    for p in procs:
        p.stop()


def stop_reaction(u, trigger, expect_state):
    """Trigger a stop while the arm moves; returns the moving commands sent after the change."""
    assert u.spin(until=lambda: u.jv and u.jv[-1][1] > 0.0, timeout=10), u.status
    trigger()
    assert u.spin(until=lambda: u.state and u.state[0] == expect_state, timeout=5), u.state
    t_change = u.state[3]
    u.spin(0.3)
    assert u.still(0.3) < 1e-9, "the arm moved after the stop"
    return u.moving_commands_after(t_change)


def test_controller_moves_only_when_the_console_lets_it(console_rig, ros_context, executor):
    u = User(ros_context, executor)
    assert u.spin(until=lambda: u.q is not None and u.state is not None, timeout=30)
    assert u.state[:3] == ("DISABLED", False, False)
    assert u.spin(until=lambda: u.status.startswith("arm_not_ready"), timeout=30), u.status
    dq = [0.15, -0.1, 0.01, 0.3, 0.2, -0.2]
    # a goal while DISABLED: nothing moves, and the goal does not survive
    u.goal(dq)
    assert u.still(1.0) == 0.0
    assert u.status.startswith("arm_not_ready: arm DISABLED"), u.status
    u.command("enable", "home")
    assert u.spin(until=lambda: u.state[:3] == ("ENABLED", False, True), timeout=5), u.state
    assert u.spin(until=lambda: u.state[:3] == ("ENABLED", True, False), timeout=5), u.state
    assert u.spin(until=lambda: u.status.startswith("no_goal"), timeout=5), u.status
    assert u.still(0.5) == 0.0 and not u.status.startswith(MOVING), u.status
    reactions = {}
    # pause, then resume: still until a new goal
    u.goal(dq)
    reactions["pause"] = stop_reaction(u, lambda: u.command("pause"), "PAUSED")
    u.command("resume")
    assert u.spin(until=lambda: u.state[0] == "ENABLED", timeout=5)
    assert u.still(0.5) == 0.0 and not u.status.startswith(MOVING), u.status
    # a servo_jp jump trips the mock's FAULT (with an error) and stops the controller
    u.goal(dq)
    jump = u.q + np.array([0.0, 0.0, 0.0, 0.7, 0.0, 0.0])  # roll 0.7 rad > 0.6 rad tolerance
    reactions["fault"] = stop_reaction(
        u, lambda: u.pub_jp.publish(JointState(name=NAMES, position=jump.tolist())), "FAULT"
    )
    assert u.spin(until=lambda: u.errors, timeout=5)
    assert "tracking error on roll" in u.errors[-1]
    assert u.status.startswith("arm_not_ready"), u.status
    u.command("enable")
    assert u.spin(until=lambda: u.state[0] == "ENABLED", timeout=5)
    assert u.still(0.5) == 0.0 and not u.status.startswith(MOVING), u.status
    # disable
    u.goal(dq)
    reactions["disable"] = stop_reaction(u, lambda: u.command("disable"), "DISABLED")
    print("moving commands after the state change:", reactions)
    assert all(n <= CYCLES for n in reactions.values()), reactions
    assert all(p.running() for p in console_rig)


def test_recorder_records_the_console_state(domain_id, ros_context, executor, tmp_path):
    from rcm_control.bag.messages import operating_state
    from rcm_control.bag.reader import BagReader

    topics = "[/PSM1/operating_state, /PSM1/state_command, /PSM1/tool_type, /PSM1/warning]"
    procs = [
        NodeProcess(
            "rcm_control.nodes.mock_psm_node", domain_id, ["-p", "camera_rate_hz:=0.0"]
        ).start(),
        NodeProcess(
            "rcm_control.nodes.recorder_node",
            domain_id,
            [
                "-p",
                f"output_dir:={tmp_path}",
                "-p",
                "bag_name:=console",
                "-p",
                f"topics:={topics}",
            ],
            tmp_path / "recorder.log",
        ).start(),
    ]
    try:
        u = User(ros_context, executor)
        assert u.spin(until=lambda: u.state is not None, timeout=30)
        log = tmp_path / "recorder.log"

        def recording(*topics):
            text = log.read_text() if log.exists() else ""
            return all(f"recording {t} " in text for t in topics)

        # the recorder subscribes to each topic once it sees a publisher
        assert u.spin(
            until=lambda: recording("/PSM1/operating_state", "/PSM1/warning"), timeout=30
        )
        assert u.spin(until=lambda: u.pub_cmd.get_subscription_count() >= 2, timeout=30)
        assert u.spin(until=lambda: u.pub_jv.get_subscription_count() >= 1, timeout=30)
        # the recorder's operating_state subscription matched too (this user's and the
        # recorder's), so the latched DISABLED reaches it before the first state command
        assert u.spin(
            until=lambda: u.node.count_subscribers("/PSM1/operating_state") >= 2, timeout=30
        )
        u.spin(1.0)
        u.pub_jv.publish(JointState(name=NAMES, velocity=[0.0] * 6))  # refused: DISABLED
        u.spin(0.3)
        u.command("enable", "home")
        assert u.spin(until=lambda: u.state[:3] == ("ENABLED", True, False), timeout=10)
        u.spin(1.0)
    finally:
        codes = [p.stop(10.0) for p in reversed(procs)]
    assert codes == [0, 0], codes
    with BagReader(tmp_path / "console") as r:
        got = list(r.messages())
    states = [operating_state(m.msg) for m in got if m.topic == "/PSM1/operating_state"]
    # the first recorded state is DISABLED or, when the latched DISABLED was superseded before
    # the recorder matched (seen once in a fresh-clone run), the homing ENABLED; the last the homed
    assert states[0] in (("DISABLED", False, False), ("ENABLED", False, False)), states
    assert states[-1] == ("ENABLED", True, False), states
    assert ("ENABLED", False, True) in states  # homing: busy
    assert [m.msg.string for m in got if m.topic == "/PSM1/state_command"] == ["enable", "home"]
    assert [m.msg.data for m in got if m.topic == "/PSM1/tool_type"] == [
        "LARGE_NEEDLE_DRIVER:400006"
    ]
    warnings = [m.msg.data for m in got if m.topic == "/PSM1/warning"]
    assert warnings and "servo_jv refused, arm not ready (state DISABLED" in warnings[0], warnings


def start_rig(domain_id, tmp_path, mock_args):
    procs = [
        NodeProcess(
            "rcm_control.nodes.mock_psm_node",
            domain_id,
            ["-p", "camera_rate_hz:=0.0", *mock_args],
            tmp_path / "mock.log",
        ),
        NodeProcess(
            "rcm_control.nodes.controller_node", domain_id, CTRL_ARGS, tmp_path / "ctrl.log"
        ),
    ]
    for p in procs:
        p.start()
    return procs


WRONG_TOOL = "LARGE_NEEDLE_DRIVER:420006"  # the configured tool file is lnd_400006


def test_tool_type_mismatch_refuses_to_command_and_names_both_tools(
    domain_id, ros_context, executor, tmp_path
):
    ready = ["-p", "console_initial_state:=ENABLED", "-p", "console_initial_homed:=true"]
    procs = start_rig(domain_id, tmp_path, [*ready, "-p", f"console_tool_type:={WRONG_TOOL}"])
    try:
        u = User(ros_context, executor)
        assert u.spin(until=lambda: u.q is not None and u.state is not None, timeout=30)
        assert u.state[:3] == ("ENABLED", True, False)  # the arm itself is ready
        assert u.spin(until=lambda: u.status.startswith("tool_mismatch"), timeout=30), u.status
        assert WRONG_TOOL in u.status and "lnd_400006" in u.status, u.status
        u.goal([0.15, -0.1, 0.01, 0.3, 0.2, -0.2])
        n = len(u.jv)
        assert u.still(2.0) == 0.0, "the arm moved with the wrong tool"
        assert len(u.jv) > n and u.moving_commands_after(0.0) == 0
        assert u.status.startswith("tool_mismatch"), u.status
        log = (tmp_path / "ctrl.log").read_text()
        assert WRONG_TOOL in log and "lnd_400006" in log, log
        assert all(p.running() for p in procs)
    finally:
        for p in procs:
            p.stop()


TOOL_NOT_ENGAGED = "tool not engaged (disc_* joint names)"  # shared_interfaces.md 3


def test_pre_engage_disc_names_hold_the_controller_until_the_tool_is_engaged(
    domain_id, ros_context, executor, tmp_path
):
    procs = start_rig(domain_id, tmp_path, ["-p", "console_disc_names_until_homed:=true"])
    try:
        u = User(ros_context, executor)
        assert u.spin(until=lambda: u.q is not None and u.state is not None, timeout=30)
        assert len(u.q) == 7  # yaw, pitch, insertion, disc_1..disc_4
        assert u.spin(until=lambda: TOOL_NOT_ENGAGED in u.status, timeout=30), u.status
        u.command("enable")
        assert u.spin(until=lambda: u.state[:3] == ("ENABLED", False, False), timeout=5)
        u.spin(0.5)
        assert TOOL_NOT_ENGAGED in u.status, u.status
        assert u.moving_commands_after(0.0) == 0
        assert all(p.running() for p in procs), "a node exited on the disc_* names"
        u.command("home")
        assert u.spin(until=lambda: u.state[:3] == ("ENABLED", True, False), timeout=10)
        assert u.spin(until=lambda: len(u.q) == 6, timeout=5)
        assert u.spin(until=lambda: u.status.startswith("no_goal"), timeout=10), u.status
        u.goal([0.15, -0.1, 0.01, 0.3, 0.2, -0.2])
        assert u.spin(until=lambda: u.moving_commands_after(0.0) > 0, timeout=10), u.status
        assert all(p.running() for p in procs)
    finally:
        for p in procs:
            p.stop()
