"""Bag I/O: MCAP, ROS 2 sqlite3 and ROS 1 bags without rclpy: writer, reader and repair, deterministic replay.

>>> with BagWriter("bags/run1", BagWriterConfig.from_yaml()) as bag:
...     bag.add_topic("/PSM1/measured_js", "sensor_msgs/msg/JointState")
...     bag.write("/PSM1/measured_js", t_ns, cdr_bytes)
>>> for topic, msgtype, t_ns, msg in read_messages("bags/run1"):
...     ...

Offline tracking (:mod:`rcm_control.bag.offline`), synthetic sessions
(:mod:`rcm_control.bag.synthetic`) and the sample bag generator (:mod:`rcm_control.bag.make_sample`)
are not imported here: they pull in the tracker. Nor is :mod:`rcm_control.bag.images`
(CompressedImage <-> BGR), the package's only ``cv2`` user.
"""

from rcm_control.bag.reader import (
    BagMessage,
    BagReader,
    TopicInfo,
    image_array,
    read_messages,
    repair,
)
from rcm_control.bag.replay import PlaybackSchedule, ReplayStats, ReplayWindow, replay
from rcm_control.bag.writer import BagWriter, BagWriterConfig, parse_topic_list

__all__ = [
    "BagMessage",
    "BagReader",
    "BagWriter",
    "BagWriterConfig",
    "PlaybackSchedule",
    "ReplayStats",
    "ReplayWindow",
    "TopicInfo",
    "image_array",
    "parse_topic_list",
    "read_messages",
    "repair",
    "replay",
]
