"""rcm_bag_source (``rcm_bag_source``): the mock PSM's replay mode, serving a recorded session.

Stands in for the mock PSM node (and a dVRK with its endoscope): it publishes, from a bag, the
stereo images and joint states on the mock PSM's topics (``config/mock_psm.yaml``), so the live
``rcm_tracker`` and ``rcm_controller`` run unchanged on recorded data:

- ``<rig>/{left,right}/<stereo_image>`` (the mock's image name, ``image_rect_color``) as
  ``sensor_msgs/Image``, decoded (bgr8) from the bag's ``.../compressed`` (JPEG/PNG,
  :mod:`rcm_control.bag.images`) or passed through when the bag has uncompressed images; the bag
  may hold them under that name or the older ``image_raw``; ``<rig>/{left,right}/camera_info``
  from the bag, or built from the camera config at each image stamp when the bag has none;
- ``measured_js``, ``setpoint_js``, ``jaw/measured_js``, ``measured_cp``, ``local/measured_cp``
  and (``serve_ground_truth``) the ground-truth topics, whichever the bag holds; a bag of one
  other arm (``/PSM2/...``) is served on the mock's topics.

The bag may be any format :class:`rcm_control.bag.reader.BagReader` reads (ROS 1 ``.bag``,
ROS 2 ``.db3``, MCAP); a ROS 1 bag's messages are served in their ROS 2 form.

Start, pacing at ``rate`` times real time on the steady clock, finish and ``/clock``:
:class:`rcm_control.nodes.playback.PlaybackNode` (ready topics: both image topics). Stamps:
``stamps: wall`` maps every header stamp affinely onto the node clock
(``t_start + (stamp - bag_start) / rate``: left/right pairs and image/joint offsets are kept, and
nodes on the wall clock accept the data as fresh); ``stamps: bag`` keeps the recorded stamps and
publishes ``/clock`` for nodes with ``use_sim_time:=true``. The arm does not react to commands:
servo_jv sent to it is ignored (recorded motion).

Parameters: ``config/bag_source.yaml`` (``rcm_bag_source: ros__parameters:``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from rcm_control.bag.arm import arm_namespaces, retarget
from rcm_control.bag.images import (
    COMPRESSED_IMAGE_MSGTYPE,
    COMPRESSED_SUFFIX,
    decode_compressed,
    image_topic_candidates,
)
from rcm_control.bag.reader import IMAGE_MSGTYPE, BagMessage
from rcm_control.camera import StereoCamera
from rcm_control.config import load_yaml, param, require
from rcm_control.exceptions import BagError, ConfigError, RcmError
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.nodes.playback import NS_PER_S, PlaybackNode, PlaybackParams, stamp_msg
from rcm_control.nodes.recorder_node import msg_class

NODE_NAME = "rcm_bag_source"
STAMP_MODES = ("wall", "bag")
EYES = ("left", "right")
#: mock_psm parameters naming the non-image topics served when the bag has them.
JOINT_TOPIC_KEYS = (
    "measured_js_topic",
    "setpoint_js_topic",
    "jaw_measured_js_topic",
    "measured_cp_topic",
    "local_measured_cp_topic",
)
GROUND_TRUTH_TOPIC_KEYS = (
    "ground_truth_js_topic",
    "ground_truth_tool_pose_topic",
    "ground_truth_jaw_tip_topic",
)


def image_topic(mock: dict[str, Any], eye: str, where: str) -> str:
    """The mock's image topic of ``eye``: ``<stereo_rig>/<eye>/<stereo_image>``."""
    rig = str(require(mock, "stereo_rig", where)).rstrip("/")
    return f"{rig}/{eye}/{require(mock, 'stereo_image', where)}"


@dataclass(frozen=True)
class BagSourceParams(PlaybackParams):
    """Parameters of the bag source (config/bag_source.yaml); /clock only with stamps 'bag'."""

    stamps: str = param("'wall': restamp onto the node clock; 'bag': recorded stamps + /clock")
    mock_psm_config: str = param("config file with the mock PSM's topics and camera config")
    serve_ground_truth: bool = param("also serve the ground-truth topics")

    def __post_init__(self) -> None:
        if self.stamps not in STAMP_MODES:
            raise ConfigError(f"{NODE_NAME}.stamps", self.stamps, f"must be one of {STAMP_MODES}")


@dataclass(frozen=True)
class _Route:
    """How one bag topic is served: output topic, message class, and whether to decode."""

    out_topic: str
    cls: Any
    decode_jpeg: bool = False
    eye: str = ""


def _stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


class BagSourceNode(PlaybackNode):
    """Serves a bag's images and joint states on the mock PSM's topics."""

    params: BagSourceParams

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_config(self, BagSourceParams, shipped_defaults("bag_source", NODE_NAME))
        where = f"{p.mock_psm_config}.mock_psm"
        mock = load_yaml(p.mock_psm_config, node="mock_psm")
        self.cam = StereoCamera.from_config(str(require(mock, "camera_config", where)))
        self.open_bag(p)
        try:
            self.routes = self._routes(mock, where)
        except BaseException:
            self.reader.close()
            raise
        outs = {r.out_topic: Image if r.decode_jpeg else r.cls for r in self.routes.values()}
        rig = str(require(mock, "stereo_rig", where)).rstrip("/")
        self.info_topics = {e: f"{rig}/{e}/camera_info" for e in EYES}
        self.make_info = {e: t not in self.reader.topics for e, t in self.info_topics.items()}
        for e, t in self.info_topics.items():
            if self.make_info[e]:
                outs[t] = CameraInfo
        qos = self.reliable_qos()
        pubs = {t: self.create_publisher(cls, t, qos) for t, cls in outs.items()}
        images = [image_topic(mock, e, where) for e in EYES]
        self.start_playback(pubs, list(self.routes), ready=images, clock=p.stamps == "bag")
        served = ", ".join(f"{b} -> {r.out_topic}" for b, r in self.routes.items())
        self.get_logger().info(f"serving {p.bag} at rate {p.rate}, stamps {p.stamps}: {served}")

    # -- set-up -------------------------------------------------------------------------------
    def _routes(self, mock: dict[str, Any], where: str) -> dict[str, _Route]:
        """Bag topic -> route; the images and measured_js are required."""
        p, available = self.params, self.reader.topics
        rig = str(require(mock, "stereo_rig", where)).rstrip("/")
        routes: dict[str, _Route] = {}
        for eye in EYES:
            out = image_topic(mock, eye, where)
            for recorded in image_topic_candidates(out):
                packed = recorded.endswith(COMPRESSED_SUFFIX)
                kind = COMPRESSED_IMAGE_MSGTYPE if packed else IMAGE_MSGTYPE
                if recorded in available and available[recorded].msgtype == kind:
                    cls = CompressedImage if packed else Image
                    routes[recorded] = _Route(out, cls, decode_jpeg=packed, eye=eye)
                    break
            else:
                raise BagError(
                    p.bag,
                    f"no {eye} images: none of {image_topic_candidates(out)} "
                    "(Image, or CompressedImage for .../compressed)",
                )
            info = f"{rig}/{eye}/camera_info"
            if info in available:
                routes[info] = _Route(info, CameraInfo)
        keys = JOINT_TOPIC_KEYS + (GROUND_TRUTH_TOPIC_KEYS if p.serve_ground_truth else ())
        # the bag's arm (/PSM2/... of a real console) is served on the mock's topics (/PSM1/...)
        names = arm_namespaces(available)
        arm = names[0] if len(names) == 1 else None
        for key in keys:
            topic = str(require(mock, key, where))
            recorded = topic if topic in available or arm is None else retarget(topic, arm)
            if recorded in available:
                routes[recorded] = _Route(topic, msg_class(available[recorded].msgtype))
        measured = str(require(mock, "measured_js_topic", where))
        if measured not in {r.out_topic for r in routes.values()}:
            raise BagError(p.bag, f"no {measured} topic (joint states); PSMs in the bag: {names}")
        return routes

    def out_stamp_ns(self, stamp_ns: int) -> int:
        """The published stamp of a recorded stamp [ns] (identity with stamps 'bag')."""
        sched = self.schedule
        if self.params.stamps == "bag" or sched is None:
            return stamp_ns
        return self.started_node_ns + round((stamp_ns - sched.bag_start_ns) / sched.rate)

    # -- serving ------------------------------------------------------------------------------
    def serve(self, m: BagMessage) -> None:
        route = self.routes[m.topic]
        try:
            msg = deserialize_message(bytes(m.msg), route.cls)
            stamp = stamp_msg(self.out_stamp_ns(_stamp_ns(msg.header.stamp)))
            if route.decode_jpeg:
                img = decode_compressed(msg, m.topic, self.params.bag)
                frame = msg.header.frame_id
                msg = cv.array_to_image(0.0, frame, img)
            msg.header.stamp = stamp
        except (RcmError, ValueError, TypeError, RuntimeError) as err:  # RMWError: bad CDR
            report_dropped(self, m.topic, err)
            return
        self.publish(route.out_topic, msg)
        if route.eye and self.make_info[route.eye]:
            self._publish_info(route.eye, msg.header)

    def _publish_info(self, eye: str, header: Any) -> None:
        c = self.cam
        info = cv.camera_info(0.0, header.frame_id, c.width, c.height, c.K, c.P(eye), c.D, c.R)
        info.header.stamp = header.stamp
        self.publish(self.info_topics[eye], info)


def main(args: list[str] | None = None) -> int:
    return run(BagSourceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
