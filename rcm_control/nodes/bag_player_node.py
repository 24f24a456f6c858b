"""rcm_bag_player (``rcm_bag_player BAG --rate R``): online replay of a bag with ``/clock``.

Republishes the bag's topics paced at ``R`` times real time, with ``/clock``
(rosgraph_msgs/Clock) carrying bag time, so nodes started with ``use_sim_time:=true`` run on the
recorded time line. Messages go out as the recorded CDR bytes (no re-serialization). Start, pacing,
finish and ``/clock``: :class:`rcm_control.nodes.playback.PlaybackNode`. The offline replay
(tracker and controller over a bag, no DDS) is ``rcm-replay`` (:mod:`rcm_control.bag.replay_cli`).

Parameters: config/bag_player.yaml (``rcm_bag_player: ros__parameters:``); the command-line
options override them and extra ``--ros-args`` after the command are passed on.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from rcm_control.bag.reader import BagMessage
from rcm_control.config import param
from rcm_control.exceptions import BagError
from rcm_control.nodes.common import run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.nodes.playback import PlaybackNode, PlaybackParams
from rcm_control.nodes.recorder_node import msg_class

NODE_NAME = "rcm_bag_player"


@dataclass(frozen=True)
class PlayerParams(PlaybackParams):
    """Parameters of the bag player (config/bag_player.yaml); ready topics: every topic played."""

    all_topics: bool = param("republish every topic of the bag")
    topics: tuple[str, ...] = param("topics to republish when all_topics is false")


class BagPlayerNode(PlaybackNode):
    """Republishes a bag's messages at ``rate`` with ``/clock``."""

    params: PlayerParams

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_config(self, PlayerParams, shipped_defaults("bag_player", NODE_NAME))
        available = self.open_bag(p).topics
        names = list(available) if p.all_topics else list(p.topics)
        missing = [t for t in names if t not in available]
        if missing and p.strict:
            self.reader.close()
            raise BagError(p.bag, f"missing topics {missing}; bag has {sorted(available)}")
        pubs: dict[str, Any] = {}
        for topic in (t for t in names if t in available):
            try:
                cls = msg_class(available[topic].msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().error(f"not playing {topic}: no {available[topic].msgtype}")
                continue
            pubs[topic] = self.create_publisher(cls, topic, self.reliable_qos())
        self.start_playback(pubs, list(pubs))
        self.get_logger().info(
            f"playing {len(pubs)} topics of {p.bag} at rate {p.rate} "
            f"({self.reader.message_count} messages)"
        )

    def serve(self, m: BagMessage) -> None:
        self.publish(m.topic, bytes(m.msg))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="rcm_bag_player",
        description="Republish a bag's topics at --rate times real time, with /clock.",
    )
    ap.add_argument("bag", nargs="?", help="bag directory or .mcap file (default: the config's)")
    ap.add_argument("--rate", type=float, help="multiple of real time (default: the config's)")
    ap.add_argument("--topics", nargs="+", help="topics to republish (default: all)")
    ap.add_argument("--start", type=float, help="skip this much bag time [s]")
    ap.add_argument("--duration", type=float, help="play this much bag time [s]")
    ap.add_argument("--loop", action="store_true", help="loop forever")
    ap.add_argument("--lenient", action="store_true", help="play truncated/damaged bags")
    return ap


def overrides(args: argparse.Namespace) -> list[Parameter]:
    """The parameters the command-line options set."""
    out: list[Parameter] = []
    if args.bag is not None:
        out.append(Parameter("bag", Parameter.Type.STRING, args.bag))
    if args.rate is not None:
        out.append(Parameter("rate", Parameter.Type.DOUBLE, float(args.rate)))
    if args.lenient:
        out.append(Parameter("strict", Parameter.Type.BOOL, False))
    if args.topics:
        out += [
            Parameter("all_topics", Parameter.Type.BOOL, False),
            Parameter("topics", Parameter.Type.STRING_ARRAY, list(args.topics)),
        ]
    if args.start is not None:
        out.append(Parameter("start_offset_s", Parameter.Type.DOUBLE, float(args.start)))
    if args.duration is not None:
        out.append(Parameter("duration_s", Parameter.Type.DOUBLE, float(args.duration)))
    if args.loop:
        out.append(Parameter("loop", Parameter.Type.BOOL, True))
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = _parser().parse_args(remove_ros_args(argv)[1:])
    ros_args = argv[argv.index("--ros-args") :] if "--ros-args" in argv else []
    return run(BagPlayerNode, [argv[0], *ros_args], parameter_overrides=overrides(args))


if __name__ == "__main__":
    raise SystemExit(main())
