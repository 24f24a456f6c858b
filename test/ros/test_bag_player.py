"""Online bag player over real DDS: every message republished in order with /clock; a
use_sim_time node follows bag time; rcm-replay (online, separate process) and offline CLI."""

import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState

from rcm_control.bag.replay_cli import main as replay_main
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.nodes.bag_player_node import BagPlayerNode
from rcm_control.nodes.launch import ros_env

pytestmark = pytest.mark.ros
TS = default_typestore()
T = TS.types
T0 = 1_700_000_000 * 10**9
N_JS, N_IMG = 200, 10
CONFIG = str(
    Path(__file__).resolve().parents[2] / "config" / "bag_player.yaml"
)  # 1 s at 200 Hz, images at 10 Hz


def header(t):
    stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="f")


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("player") / "b"
    with BagWriter(path, dataclasses.replace(BagWriterConfig.from_yaml())) as w:
        w.add_topic("/PSM1/measured_js", "sensor_msgs/msg/JointState")
        w.add_topic("/endoscope/left/image_raw", "sensor_msgs/msg/Image")
        for i in range(N_JS):
            t = T0 + i * 5_000_000
            m = T["sensor_msgs/msg/JointState"](
                header=header(t),
                name=["a"],
                position=np.array([float(i)]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            w.write("/PSM1/measured_js", t, TS.serialize_cdr(m, m.__msgtype__))
            if i % 20 == 0:
                img = T["sensor_msgs/msg/Image"](
                    header=header(t),
                    height=4,
                    width=5,
                    encoding="bgr8",
                    is_bigendian=0,
                    step=15,
                    data=np.full(60, i // 20, np.uint8),
                )
                w.write("/endoscope/left/image_raw", t, TS.serialize_cdr(img, img.__msgtype__))
    return path


def probe_subscriptions(node, got):
    node.create_subscription(JointState, "/PSM1/measured_js", got["js"].append, 500)
    node.create_subscription(Image, "/endoscope/left/image_raw", got["img"].append, 50)
    node.create_subscription(Clock, "/clock", got["clock"].append, 500)


def test_player_republishes_everything_with_clock(ros_context, executor, spin_until, bag):
    got = {"js": [], "img": [], "clock": []}
    probe = rclpy_node(ros_context, "probe")
    sim = rclpy_node(
        ros_context,
        "sim_timed",
        parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)],
    )
    probe_subscriptions(probe, got)
    t_created = time.monotonic()
    player = BagPlayerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("bag", Parameter.Type.STRING, str(bag)),
            Parameter("rate", Parameter.Type.DOUBLE, 2.0),
            Parameter("exit_when_done", Parameter.Type.BOOL, False),
            Parameter("wait_for_subscribers_s", Parameter.Type.DOUBLE, 10.0),
        ],
    )
    for n in (probe, sim, player):
        executor.add_node(n)
    assert spin_until(executor, lambda: player.done, 20)
    assert spin_until(executor, lambda: len(got["js"]) == N_JS and len(got["img"]) == N_IMG, 10)
    assert [m.position[0] for m in got["js"]] == list(range(N_JS))  # all, in order
    assert [m.data[0] for m in got["img"]] == list(range(N_IMG))
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got["js"]]
    assert stamps == [T0 + i * 5_000_000 for i in range(N_JS)]
    assert spin_until(executor, lambda: len(got["clock"]) > 10, 10)
    now = sim.get_clock().now().nanoseconds  # the use_sim_time node runs on bag time
    # /clock is bag time: from the bag's start (also while waiting for subscribers), advancing
    # at most `rate` times the wall time since the player was created (it keeps running after
    # the last message, so a fixed bound would depend on how busy the machine is)
    latest = T0 + 2.0 * (time.monotonic() - t_created) * 1e9
    clock = [c.clock.sec * 10**9 + c.clock.nanosec for c in got["clock"]]
    assert clock == sorted(clock)
    assert T0 <= clock[0] and clock[-1] <= latest
    assert T0 <= now <= latest
    assert player.counts == {"/PSM1/measured_js": N_JS, "/endoscope/left/image_raw": N_IMG}


@pytest.mark.slow
def test_rcm_replay_online_process(ros_context, executor, spin_until, bag, domain_id):
    got = {"js": [], "img": [], "clock": []}
    probe = rclpy_node(ros_context, "probe2")
    probe_subscriptions(probe, got)
    executor.add_node(probe)
    code = "from rcm_control.nodes.bag_player_node import main; raise SystemExit(main())"
    cli = [str(bag), "--rate", "4", "--topics", "/PSM1/measured_js"]
    # the player starts once the probe has matched (30 s is only the cap for a slow discovery;
    # messages published before the match would be lost)
    ros = ["--ros-args", "--params-file", CONFIG, "-p", "wait_for_subscribers_s:=30.0"]
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *cli, *ros],
        env=ros_env(domain_id),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        assert spin_until(executor, lambda: proc.poll() is not None, 60)
        out = proc.stdout.read().decode()
        assert proc.returncode == 0, out
        assert spin_until(executor, lambda: len(got["js"]) == N_JS, 5), out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert got["img"] == []  # topic selection
    assert [m.position[0] for m in got["js"]] == list(range(N_JS))


def test_rcm_replay_offline(bag, capsys):
    assert replay_main(["rcm-replay", str(bag), "--check"]) == 0
    out = capsys.readouterr().out
    assert f"{N_JS + N_IMG} messages" in out and "x real time" in out
    assert replay_main(["rcm-replay", str(bag / "missing"), "--check"]) == 1


def rclpy_node(ctx, name, **kw):
    from rclpy.node import Node

    return Node(name, context=ctx, **kw)
