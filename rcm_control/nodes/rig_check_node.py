"""rcm-rig-check: listen to a live dVRK console and its video for a few seconds, print a checklist.

``rcm-rig-check [--ros-args --params-file config/rigs/<rig>.yaml -p key:=value]``; exits 0 when
every line is OK, 1 on any problem, 2 on an invalid configuration. The checks are in
:mod:`rcm_control.rig_check`; this part only subscribes and records (receipt time on the node
clock, header stamp, the last message's fields).
"""

from __future__ import annotations

import sys
from typing import Any

import rclpy
from crtk_msgs.msg import OperatingState
from geometry_msgs.msg import PoseStamped
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState
from std_msgs.msg import String

from rcm_control.exceptions import RcmError
from rcm_control.kinematics import PsmKinematics
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import EXIT_BAD_CONFIG, now_s
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.rig_check import (
    NODE_NAME,
    RigCheckConfig,
    RigObservation,
    TopicRecord,
    listening_done,
    report,
    run_checks,
)
from rcm_control.stereo_input import EYES

#: Message type of each arm topic name (the console's CRTK topics).
ARM_TYPES: dict[str, Any] = {
    "measured_js": JointState,
    "setpoint_js": JointState,
    "jaw/measured_js": JointState,
    "jaw/setpoint_js": JointState,
    "measured_cp": PoseStamped,
    "local/measured_cp": PoseStamped,
    "setpoint_cp": PoseStamped,
}


class RigCheckNode(Node):
    """Subscribes to everything the checklist needs and records it in :attr:`obs`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        cfg = self.cfg = declare_config(
            self, RigCheckConfig, shipped_defaults("rig_check", NODE_NAME)
        )
        self.obs = RigObservation()
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for name in cfg.arm_topics:
            kind = ARM_TYPES.get(name)
            if kind is None:
                raise RcmError(f"arm_topics: unknown topic {name!r} (known {sorted(ARM_TYPES)})")
            self._listen(
                kind, cfg.arm_topic(name), reliable, self._joint if kind is JointState else None
            )
        self._listen(OperatingState, cfg.arm_topic("operating_state"), latched, self._state)
        self._listen(
            String, cfg.arm_topic("tool_type"), latched, lambda m: {"data": m.data}, stamped=False
        )
        img_qos = QoSProfile(
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE
            if cfg.image_qos == "reliable"
            else ReliabilityPolicy.BEST_EFFORT,
        )
        img_type = CompressedImage if cfg.transport == "compressed" else Image
        for eye in EYES:
            self._listen(img_type, cfg.image_topic(eye), img_qos, self._image)
            self._listen(CameraInfo, cfg.info_topic(eye), img_qos, self._info)

    def _listen(
        self, kind: Any, topic: str, qos: QoSProfile, decode: Any, stamped: bool = True
    ) -> None:
        rec = self.obs.topics.setdefault(topic, TopicRecord())

        def cb(msg: Any) -> None:
            stamp = cv.stamp_to_s(msg.header.stamp) if stamped else None
            rec.add(now_s(self), stamp, decode(msg) if decode is not None else None)

        self.create_subscription(kind, topic, cb, qos)

    @staticmethod
    def _joint(msg: JointState) -> dict[str, Any]:
        return {"name": list(msg.name), "n_position": len(msg.position)}

    @staticmethod
    def _state(msg: OperatingState) -> dict[str, Any]:
        return {"state": msg.state, "is_homed": msg.is_homed, "is_busy": msg.is_busy}

    @staticmethod
    def _image(msg: Any) -> dict[str, Any]:
        if isinstance(msg, CompressedImage):
            return {"format": msg.format}
        return {"size": (msg.width, msg.height), "encoding": msg.encoding}

    @staticmethod
    def _info(msg: CameraInfo) -> dict[str, Any]:
        return {
            "width": msg.width,
            "height": msg.height,
            "k": list(msg.k),
            "d": list(msg.d),
            "r": list(msg.r),
            "p": list(msg.p),
            "distortion_model": msg.distortion_model,
            "frame_id": msg.header.frame_id,
        }


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args if args is not None else sys.argv)
    node: RigCheckNode | None = None
    try:
        try:
            node = RigCheckNode()
            kin = PsmKinematics.from_config(node.cfg.arm, node.cfg.tool)
        except (RcmError, InvalidParameterValueException, ParameterException) as err:
            print(f"[{NODE_NAME}] invalid configuration: {err}", file=sys.stderr)
            return EXIT_BAD_CONFIG
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        cfg = node.cfg
        print(
            f"listening {cfg.listen_s:g} s (up to {cfg.discovery_timeout_s:g} s more for "
            f"discovery) to {cfg.arm_namespace} and {cfg.rig} ...",
            flush=True,
        )
        start_s = now_s(node)
        while not listening_done(node.obs, cfg, start_s, now_s(node)):
            executor.spin_once(timeout_sec=0.01)
        text, code = report(run_checks(node.obs, cfg, kin))
        print(text, flush=True)
        return code
    except KeyboardInterrupt:
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
