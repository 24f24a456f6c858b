"""The mock console: the last servo command sent sets the mode whatever order they arrive in."""

import numpy as np
import pytest

from rcm_control.kinematics import PsmKinematics
from rcm_control.mock_psm import MockPsm, MockPsmConfig

KIN = PsmKinematics.from_config()
Q0 = (0.0, 0.0, 0.12, 0.0, 0.0, 0.0)
DT = 0.01
YAW_V = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])


def make_arm():
    cfg = MockPsmConfig(
        initial_q=Q0,
        initial_jaw=0.3,
        reading_error=(0.0,) * 6,
        jaw_reading_error=0.0,
        command_timeout_s=0.05,
        max_step_s=0.02,
    )
    return MockPsm(KIN, cfg, np.eye(4))


def stream_jp(arm, goal, t0, seconds):
    """servo_jp at 100 Hz, sent and received at the same time; returns the end time."""
    t = t0
    for _ in range(round(seconds / DT)):
        t += DT
        assert arm.servo_jp(goal, sent=t)
        arm.step(t, DT)
    return t


def test_servo_jp_then_servo_jv_with_late_servo_jp_moves_at_the_velocity():
    """A servo_jp queued behind the switch to servo_jv arrives after the first velocities."""
    arm = make_arm()
    t = stream_jp(arm, Q0, 0.0, 3.0)
    last_jp_sent = t
    for k in range(100):
        t += DT
        assert arm.servo_jv(YAW_V, t, sent=t)
        if k < 5:  # the backlog of servo_jp, sent before the switch, delivered after it
            assert not arm.servo_jp(Q0, sent=last_jp_sent - DT * (4 - k))
        arm.step(t, DT)
    assert arm.mode == "servo_jv"
    assert arm.q_read[0] == pytest.approx(0.05, abs=1e-9)
    assert arm.stale_commands == 5


def test_without_send_times_the_late_servo_jp_undoes_the_velocity():
    """Why the send time is needed: the same deliveries without it pin the arm at the old goal."""
    arm = make_arm()
    t = stream_jp(arm, Q0, 0.0, 3.0)
    for _ in range(100):
        t += DT
        arm.servo_jv(YAW_V, t)
        arm.servo_jp(Q0)  # stale, but nothing says so
        arm.step(t, DT)
    assert arm.q_read[0] == pytest.approx(0.0, abs=1e-12)


def test_servo_jv_then_servo_jp_reaches_the_position_with_late_servo_jv_ignored():
    arm = make_arm()
    t = 0.0
    for _ in range(50):
        t += DT
        arm.servo_jv(YAW_V, t, sent=t)
        arm.step(t, DT)
    last_jv_sent = t
    goal = np.array([-0.02, 0.01, 0.12, 0.0, 0.0, 0.0])
    for k in range(100):
        t += DT
        assert arm.servo_jp(goal, sent=t)
        if k < 3:
            assert not arm.servo_jv(YAW_V, t, sent=last_jv_sent - DT * k)
        arm.step(t, DT)
    assert arm.mode == "servo_jp"
    np.testing.assert_allclose(arm.q_read, goal, atol=1e-12)
    # and back to velocities: the arm leaves the position goal at once
    y = arm.q_read[0]
    for _ in range(20):
        t += DT
        assert arm.servo_jv(YAW_V, t, sent=t)
        arm.step(t, DT)
    assert arm.q_read[0] - y == pytest.approx(0.05 * 0.2, abs=1e-9)


def test_equal_send_times_are_not_stale():
    """Two commands in the same clock tick (coarse clocks) are both taken, in arrival order."""
    arm = make_arm()
    assert arm.servo_jp(Q0, sent=1.0)
    assert arm.servo_jv(YAW_V, 1.0, sent=1.0)
    assert arm.mode == "servo_jv"


# ---------------------------------------------------------------------- the console state machine
from rcm_control.exceptions import ConfigError  # noqa: E402
from rcm_control.mock_psm import ConsoleConfig, MockConsole  # noqa: E402

TOL = (0.2, 0.2, 0.02, 0.6, 0.6, 0.6)


def make_console(state="DISABLED", homed=False, homing_s=0.5, disc_names=False):
    cfg = ConsoleConfig(
        console_initial_state=state,
        console_initial_homed=homed,
        console_homing_time_s=homing_s,
        console_tracking_error_tolerance=TOL,
        console_tool_type="LARGE_NEEDLE_DRIVER:400006",
        console_disc_names_until_homed=disc_names,
    )
    return MockConsole(make_arm(), cfg)


def run(con, t, seconds, qdot=None):
    for _ in range(round(seconds / DT)):
        t += DT
        if qdot is not None:
            con.servo_jv(qdot, t, sent=t)
        con.step(t, DT)
    return t


def test_disabled_at_start_refuses_servo_with_one_warning():
    con = make_console()
    assert (con.state, con.is_homed, con.is_busy) == ("DISABLED", False, False)
    msgs = con.servo_jv(YAW_V, 0.0)
    assert msgs and msgs[0][0] == "warning" and "not ready" in msgs[0][1]
    assert con.servo_jv(YAW_V, 0.01) == []  # one warning per state, the refusal counted
    assert con.refused_commands == 2
    run(con, 0.0, 0.5, YAW_V)
    assert con.arm.q_read[0] == 0.0


def test_enable_home_takes_time_then_servo_moves():
    con = make_console(homing_s=0.5)
    assert con.command("enable", 0.0) == []
    assert con.state == "ENABLED" and not con.ready
    con.command("home", 0.0)
    assert con.is_busy and not con.ready
    t = run(con, 0.0, 0.4, YAW_V)
    assert con.is_busy and con.arm.q_read[0] == 0.0
    t = run(con, t, 0.11)
    assert con.ready and con.is_homed and not con.is_busy
    run(con, t, 1.0, YAW_V)
    assert con.arm.q_read[0] == pytest.approx(0.05, abs=1e-9)


def test_home_from_disabled_enables_first():
    con = make_console(homing_s=0.0)
    con.command("home", 0.0)
    run(con, 0.0, 0.02)
    assert con.ready


@pytest.mark.parametrize("stop", ["pause", "disable"])
def test_pause_and_disable_stop_the_arm_and_only_resume_or_enable_bring_it_back(stop):
    con = make_console("ENABLED", True)
    t = run(con, 0.0, 0.2, YAW_V)
    y = con.arm.q_read[0]
    assert y == pytest.approx(0.01, abs=1e-9)
    con.command(stop, t)
    assert con.state == ("PAUSED" if stop == "pause" else "DISABLED")
    t = run(con, t, 0.5, YAW_V)
    assert con.arm.q_read[0] == y
    back = "resume" if stop == "pause" else "enable"
    con.command(back, t)
    run(con, t, 0.2, YAW_V)
    assert con.arm.q_read[0] == pytest.approx(y + 0.01, abs=1e-9)


def test_resume_refused_unless_paused_and_unknown_command_warns():
    con = make_console("ENABLED", True)
    assert con.command("resume", 0.0)[0][0] == "warning"
    assert "unknown" in con.command("fly", 0.0)[0][1]
    assert con.state == "ENABLED"


def test_servo_jp_jump_trips_fault_with_an_error_naming_the_joint():
    con = make_console("ENABLED", True)
    goal = np.array(Q0)
    goal[1] += 0.19  # inside the pitch tolerance
    assert con.servo_jp(goal, sent=0.0) == []
    run(con, 0.0, 0.5)
    np.testing.assert_allclose(con.arm.q_read, goal, atol=1e-12)
    goal[3] += 0.7  # roll jumps past its 0.6 rad tolerance
    msgs = con.servo_jp(goal, sent=0.6)
    assert con.state == "FAULT"
    assert msgs[0][0] == "error" and "roll" in msgs[0][1] and "0.7" in msgs[0][1]
    q = con.arm.q_read.copy()
    run(con, 0.6, 0.3, YAW_V)
    np.testing.assert_array_equal(con.arm.q_read, q)
    con.command("enable", 1.0)
    assert con.ready  # homing survives the fault


def test_pre_engage_disc_names_until_homing_completes_then_the_model_joints():
    con = make_console(disc_names=True, homing_s=0.5)
    names, pos, vel = con.joint_state()
    assert names == ("yaw", "pitch", "insertion", "disc_1", "disc_2", "disc_3", "disc_4")
    assert pos.shape == vel.shape == (7,)
    np.testing.assert_array_equal(pos[:6], con.arm.q_read)
    assert pos[6] == con.arm.jaw_read
    con.command("home", 0.0)
    t = run(con, 0.0, 0.3)
    assert con.is_busy and con.joint_state()[0][3] == "disc_1"  # engaging: still the discs
    t = run(con, t, 0.3)
    names, pos, _ = con.joint_state()
    assert con.is_homed and names == con.arm.kin.joint_names and pos.shape == (6,)
    con.command("unhome", t)
    con.command("disable", t)
    assert con.joint_state()[0] == con.arm.kin.joint_names  # the tool stays engaged


def test_disc_names_off_or_homed_at_start_publish_the_model_joints():
    assert make_console().joint_state()[0] == make_console().arm.kin.joint_names
    con = make_console("ENABLED", homed=True, disc_names=True)
    assert con.joint_state()[0] == con.arm.kin.joint_names


def test_initial_state_must_be_disabled_or_enabled():
    with pytest.raises(ConfigError, match="console_initial_state"):
        make_console("FAULT")


# ---------------------------------------------------------------------- the controller's gate
from rcm_control.controllers import ControllerConfig, make_controller  # noqa: E402
from rcm_control.lumped_error import LumpedEstimate  # noqa: E402
from rcm_control.safety import SafetyLimits  # noqa: E402
from rcm_control.supervisor import (  # noqa: E402
    ArmStateGate,
    ControlSupervisor,
    Status,
    SupervisorConfig,
)

# the shipped supervisor with short timeouts and divergence window: tests step few cycles
SUP_CFG = SupervisorConfig.from_yaml(
    joint_state_timeout_s=0.05,
    tracker_timeout_s=0.2,
    goal_tolerance_rad=0.01,
    divergence_cycles=20,
)
QS = np.array([0.1, -0.1, 0.12, 0.2, 0.1, -0.1])
GOAL = KIN.tip_pose(QS + np.array([0.05, -0.03, 0.01, 0.1, 0.05, 0.05]))


def gated(require=True):
    ctrl = make_controller("rr", KIN, ControllerConfig.from_yaml(), np.eye(4))
    gate = ArmStateGate(require)
    sup = ControlSupervisor(KIN, ctrl, SafetyLimits.from_kinematics(KIN), SUP_CFG, np.eye(4), gate)
    return sup, gate


def tick(sup, t):
    sup.on_joints(QS, t)
    sup.on_estimate(LumpedEstimate.identity(KIN), t)
    return sup.step(t, 0.005)


def test_no_motion_before_enabled_and_homed():
    sup, gate = gated()
    sup.set_goal(GOAL)
    out = tick(sup, 0.0)
    assert out.status is Status.ARM_NOT_READY and not out.qdot.any()
    assert "no operating_state" in out.reason
    for state, homed, busy, why in (
        ("DISABLED", False, False, "arm DISABLED, not homed"),
        ("ENABLED", False, False, "arm ENABLED, not homed"),
        ("ENABLED", True, True, "arm ENABLED, busy"),
    ):
        gate.on_operating_state(state, homed, busy)
        out = tick(sup, 0.01)
        assert out.status is Status.ARM_NOT_READY and not out.qdot.any()
        assert out.reason.startswith(why), out.reason
    gate.on_operating_state("ENABLED", True, False)
    assert tick(sup, 0.02).status is Status.NO_GOAL  # the goal sent before was dropped
    sup.set_goal(GOAL)
    out = tick(sup, 0.03)
    assert out.status is Status.OK and out.qdot.any()


@pytest.mark.parametrize(
    "event",
    [
        ("state", "DISABLED"),
        ("state", "PAUSED"),
        ("state", "FAULT"),
        ("busy", None),
        ("error", "PSM1: tracking error"),
    ],
)
def test_stops_on_the_next_cycle_and_needs_a_new_goal_after_the_arm_is_back(event):
    sup, gate = gated()
    gate.on_operating_state("ENABLED", True, False)
    sup.set_goal(GOAL)
    assert tick(sup, 0.0).qdot.any()
    kind, value = event
    if kind == "state":
        gate.on_operating_state(value, True, False)
    elif kind == "busy":
        gate.on_operating_state("ENABLED", True, True)
    else:
        gate.on_error(value)
    out = tick(sup, 0.005)  # the very next cycle
    assert out.status is Status.ARM_NOT_READY and not out.qdot.any()
    assert "goal dropped" in out.reason
    if kind == "error":
        assert "console error: PSM1: tracking error" in out.reason
    gate.on_operating_state("ENABLED", True, False)
    out = tick(sup, 0.01)
    assert out.status is Status.NO_GOAL and not out.qdot.any()
    sup.set_goal(GOAL)
    assert tick(sup, 0.015).qdot.any()


def test_error_holds_until_a_ready_operating_state_comes():
    sup, gate = gated()
    gate.on_operating_state("ENABLED", True, False)
    gate.on_error("PSM1: something")
    assert tick(sup, 0.0).status is Status.ARM_NOT_READY
    gate.on_operating_state("FAULT", True, False)
    assert tick(sup, 0.01).status is Status.ARM_NOT_READY
    gate.on_operating_state("ENABLED", True, False)
    assert tick(sup, 0.02).status is Status.NO_GOAL


def test_without_operating_state_the_switch_decides():
    sup, _ = gated(require=False)
    sup.set_goal(GOAL)
    assert tick(sup, 0.0).status is Status.OK


# ---------------------------------------------------------------------- bags with the console state
from rcm_control.bag.messages import operating_state, with_crtk_types  # noqa: E402
from rcm_control.bag.reader import BagReader  # noqa: E402
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore  # noqa: E402
from rcm_control.exceptions import InputError  # noqa: E402


def test_console_state_topics_are_written_and_decoded(tmp_path):
    ts = with_crtk_types(default_typestore())
    T = ts.types
    cfg = BagWriterConfig.from_yaml()
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=5, nanosec=0), frame_id=""
    )
    with BagWriter(tmp_path / "bag", cfg, typestore=ts) as bag:
        bag.add_topic("/PSM1/operating_state", "crtk_msgs/msg/OperatingState")
        bag.add_topic("/PSM1/state_command", "crtk_msgs/msg/StringStamped")
        for i, (state, homed, busy) in enumerate(
            [("DISABLED", False, False), ("ENABLED", True, True)]
        ):
            m = T["crtk_msgs/msg/OperatingState"](
                header=header, state=state, is_homed=homed, is_busy=busy
            )
            bag.write(
                "/PSM1/operating_state",
                10 + i,
                ts.serialize_cdr(m, "crtk_msgs/msg/OperatingState"),
            )
        cmd = T["crtk_msgs/msg/StringStamped"](header=header, string="home")
        bag.write("/PSM1/state_command", 20, ts.serialize_cdr(cmd, "crtk_msgs/msg/StringStamped"))
    # a reader without the CRTK types registers them from the bag's embedded definitions
    with BagReader(tmp_path / "bag") as r:
        got = list(r.messages())
    states = [operating_state(m.msg) for m in got if m.topic == "/PSM1/operating_state"]
    assert states == [("DISABLED", False, False), ("ENABLED", True, True)]
    assert [m.msg.string for m in got if m.topic == "/PSM1/state_command"] == ["home"]


def test_operating_state_decoder_rejects_unknown_states():
    class Msg:
        state, is_homed, is_busy = "ON", True, False

    with pytest.raises(InputError, match="'ON'"):
        operating_state(Msg())
