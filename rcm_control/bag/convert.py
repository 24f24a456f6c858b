"""``rcm-bag convert IN --output OUT``: any bag the reader reads -> a ROS 2 MCAP bag.

The input may be a ROS 1 ``.bag``, a ROS 2 sqlite3 bag (``.db3`` or its directory) or MCAP. The
output is a rosbag2 directory of MCAP files written by :class:`rcm_control.bag.writer.BagWriter`
(splitting per ``config/recorder.yaml``): ROS 2 types and CDR, ROS 1 types mapped to their
ROS 2 equivalents (``std_msgs/Header`` without ``seq``), each message at its original log time
with its header stamps unchanged, and every schema embedded, so an independent reader (``mcap``
with ``mcap_ros2``, ``ros2 bag``) decodes it.
"""

from __future__ import annotations

import os
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

from rcm_control.bag.reader import BagReader, copy_bag
from rcm_control.bag.writer import BagWriterConfig


@dataclass(frozen=True)
class ConvertReport:
    """What :func:`convert` wrote.

    Attributes:
        output: the new bag directory; source_formats: storage formats of the input files;
        message_count: messages written; topics: topic -> ROS 2 type written;
        problems: problems met while reading (lenient reads).
    """

    output: Path
    source_formats: tuple[str, ...]
    message_count: int
    topics: dict[str, str]
    problems: tuple[str, ...]


def convert(
    source: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    topics: Collection[str] | None = None,
    strict: bool = True,
    config: BagWriterConfig | None = None,
) -> ConvertReport:
    """Write the messages of ``source`` (all, or ``topics``) into a new MCAP bag ``output``.

    Raises:
        BagNotFoundError: no such input.
        BagError: the output exists; input errors (strict).
        BagTopicError: requested topics are missing (strict).
    """
    with BagReader(source, strict=strict) as reader:
        count = copy_bag(
            reader,
            output,
            config,
            typestore=reader.typestore,
            topics=topics,
            custom_data={"source": str(source)},
        )
        kept = set(topics) if topics is not None else set(reader.topics)
        written = {t: i.msgtype for t, i in sorted(reader.topics.items()) if t in kept}
        return ConvertReport(
            Path(output),
            tuple(reader.formats),
            count,
            written,
            tuple(str(p) for p in reader.problems),
        )
