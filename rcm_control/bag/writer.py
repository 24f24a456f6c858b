"""Crash-safe, splitting ROS 2 bag writer in MCAP storage, on top of :class:`rosbags.rosbag2.Writer`.

Layout (the rosbag2 one)::

    <bag>/metadata.yaml        rosbag2_bagfile_information, version 9, storage mcap
    <bag>/<bag>_0.mcap         one storage file per split, ros2 profile, schemas embedded
    <bag>/<bag>_1.mcap ...

Every split file is written by its own rosbags ``Writer`` and closed with a full MCAP summary and
footer, so ``ros2 bag info``, Foxglove and the ``mcap`` tools read each file alone or the directory
through ``metadata.yaml``.

Crash safety: every ``flush_period_s`` of message time (and on :meth:`BagWriter.flush`), the pending
MCAP chunk is closed and written to the OS, then ``metadata.yaml`` is rewritten atomically with
the counts that are on disk at that moment. A crash therefore loses at most the messages of the
last flush period; the file left behind has no footer, and :func:`rcm_control.bag.reader.repair`
rewrites it into a good bag (the readers also read it with ``strict=False``). Power loss is not
covered (no ``fsync``).

This module relies on four attributes of rosbags 0.11.9's MCAP storage writer (``storage.path``,
``storage.bio``, ``storage.chunk``, ``storage.close_chunk``); they are used only in
:class:`_SplitFile` and the tests exercise all of them.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from rcm_control.config import load_yaml, require
from rcm_control.exceptions import BagError, BagMessageTypeError, ConfigError
from rcm_control.validation import require_range

#: rosbag2 metadata version written (Jazzy).
BAG_VERSION = 9
#: Name of the metadata file in a bag directory.
METADATA_FILE = "metadata.yaml"
#: Suffix of the MCAP storage files.
MCAP_SUFFIX = ".mcap"
_MIB = 2**20
_NS_PER_S = 1_000_000_000
#: Largest valid message timestamp (int64 nanoseconds, as rosbag2 stores it).
_MAX_T_NS = 2**63 - 1


def default_typestore() -> Typestore:
    """Return the rosbags type store of ROS 2 Jazzy (all common_interfaces message types)."""
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class BagWriterConfig:
    """Splitting and flushing of a :class:`BagWriter`.

    Attributes:
        max_file_size_bytes: split when a storage file grows past this [bytes]; 0 = never.
        max_file_duration_s: split when a file spans more than this message time [s]; 0 = never.
        flush_period_s: flush the pending chunk and metadata this often in message time [s] (> 0);
            bounds the data lost in a crash.
    """

    max_file_size_bytes: int
    max_file_duration_s: float
    flush_period_s: float

    def __post_init__(self) -> None:
        if isinstance(self.max_file_size_bytes, bool) or not isinstance(
            self.max_file_size_bytes, int
        ):
            raise ConfigError("max_file_size_bytes", self.max_file_size_bytes, "must be an int")
        require_range("max_file_size_bytes", self.max_file_size_bytes, 0)
        require_range("max_file_duration_s", self.max_file_duration_s, 0.0)
        require_range("flush_period_s", self.flush_period_s, 0.0, lo_open=True)

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], where: str = "rcm_recorder"
    ) -> BagWriterConfig:
        """Build from recorder parameters (``max_file_size_mb``, ``max_file_duration_s``, ...).

        Raises:
            ConfigError: a key is missing or out of range.
        """
        size_mb = require_range(
            f"{where}.max_file_size_mb", require(params, "max_file_size_mb", where), 0.0
        )
        return cls(
            max_file_size_bytes=round(size_mb * _MIB),
            max_file_duration_s=require_range(
                f"{where}.max_file_duration_s", require(params, "max_file_duration_s", where), 0.0
            ),
            flush_period_s=require_range(
                f"{where}.flush_period_s",
                require(params, "flush_period_s", where),
                0.0,
                lo_open=True,
            ),
        )

    @classmethod
    def from_yaml(cls, name: str = "recorder", node: str = "rcm_recorder") -> BagWriterConfig:
        """Build from the ``<node>: ros__parameters:`` section of ``config/<name>.yaml``."""
        return cls.from_params(load_yaml(name, node=node), node)


_MSGTYPE = re.compile(r"^[A-Za-z][\w]*/msg/[A-Za-z]\w*$")
_TOPIC = re.compile(r"^(/[A-Za-z_~{][\w{}]*)+$")


def parse_topic_list(entries: Sequence[str], where: str = "topics") -> dict[str, str | None]:
    """Parse recorder topic entries ``"/topic"`` or ``"/topic=pkg/msg/Type"``.

    Returns:
        topic name -> message type (None when it is to be discovered from the ROS graph).

    Raises:
        ConfigError: a malformed topic or type name, or a topic listed twice.
    """
    out: dict[str, str | None] = {}
    for i, entry in enumerate(entries):
        key = f"{where}[{i}]"
        topic, sep, msgtype = str(entry).strip().partition("=")
        topic, msgtype = topic.strip(), msgtype.strip()
        if not _TOPIC.match(topic):
            raise ConfigError(
                key, entry, "topic must be an absolute ROS name like /PSM1/measured_js"
            )
        if sep and not _MSGTYPE.match(msgtype):
            raise ConfigError(key, entry, "type must look like pkg/msg/Type")
        if topic in out:
            raise ConfigError(key, entry, "topic listed twice")
        out[topic] = msgtype if sep else None
    return out


@dataclass(frozen=True)
class TopicSpec:
    """One topic of a bag.

    Attributes:
        topic: topic name.
        msgtype: ROS 2 type name, ``pkg/msg/Name``.
        msgdef: message definition (ros2msg text, dependencies included).
        rihs01: RIHS01 type hash.
        offered_qos: QoS profiles of the publishers (stored for players).
    """

    topic: str
    msgtype: str
    msgdef: str
    rihs01: str
    offered_qos: tuple[Qos, ...] = ()


@dataclass(frozen=True)
class FileInfo:
    """Statistics of one storage file of a bag (as in ``metadata.yaml`` ``files``)."""

    path: str
    start_ns: int
    duration_ns: int
    message_count: int
    topic_counts: tuple[tuple[str, int], ...]


def _time_span(start_ns: int, end_ns: int, count: int) -> tuple[int, int]:
    return (start_ns, max(0, end_ns - start_ns)) if count else (0, 0)


def metadata_dict(
    topics: Sequence[TopicSpec], files: Sequence[FileInfo], *, custom_data: Mapping[str, str] = {}
) -> dict[str, Any]:
    """Return the rosbag2 (version 9, MCAP) ``metadata.yaml`` content of a bag.

    Args:
        topics: every topic of the bag.
        files: every storage file, in split order.
        custom_data: free string key/values (``custom_data``).
    """
    counts = dict.fromkeys((t.topic for t in topics), 0)
    for f in files:
        for topic, n in f.topic_counts:
            counts[topic] = counts.get(topic, 0) + n
    nonempty = [f for f in files if f.message_count]
    total = sum(f.message_count for f in files)
    start = min((f.start_ns for f in nonempty), default=0)
    end = max((f.start_ns + f.duration_ns for f in nonempty), default=0)
    start, duration = _time_span(start, end, total)
    return {
        "rosbag2_bagfile_information": {
            "version": BAG_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [f.path for f in files],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.topic,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(list(t.offered_qos)),
                        "type_description_hash": t.rihs01,
                    },
                    "message_count": counts[t.topic],
                }
                for t in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                    "duration": {"nanoseconds": f.duration_ns},
                    "message_count": f.message_count,
                }
                for f in files
            ],
            "custom_data": dict(custom_data) or None,
            "ros_distro": "jazzy",
        }
    }


def write_metadata(directory: Path, content: Mapping[str, Any]) -> None:
    """Write ``directory/metadata.yaml`` atomically (temporary file, then rename)."""
    tmp = directory / f".{METADATA_FILE}.tmp"
    tmp.write_text(yaml.safe_dump(dict(content), sort_keys=False), encoding="utf8")
    os.replace(tmp, directory / METADATA_FILE)


class _SplitFile:
    """One ``<bag>_<i>.mcap`` storage file, written by a rosbags ``Writer``.

    rosbags writes ``<dir>/<name>/<name>.mcap``; right after opening, the open file is moved to
    ``<bag>/<name>.mcap`` (POSIX rename keeps the descriptor) and the staging directory removed,
    so a crash leaves only the storage file and the bag's ``metadata.yaml``.
    """

    def __init__(self, bag_dir: Path, name: str, topics: Sequence[TopicSpec]) -> None:
        staging = bag_dir / name
        self.path = bag_dir / f"{name}{MCAP_SUFFIX}"
        if self.path.exists():
            raise BagError(str(self.path), "storage file exists already, not overwriting")
        try:
            self._writer = Writer(staging, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except WriterError as err:
            raise BagError(str(staging), str(err)) from err
        storage: Any = self._writer.storage
        os.replace(storage.path, self.path)
        storage.path = self.path
        # rosbags writes a per-file metadata.yaml at close; keep it out of the bag's own one.
        self._writer.metapath = bag_dir / f".{name}.metadata.yaml"
        staging.rmdir()
        self._conns: dict[str, Connection] = {}
        for t in topics:
            self.add(t)
        self.start_ns = _MAX_T_NS
        self.end_ns = 0
        self.count = 0

    def add(self, t: TopicSpec) -> None:
        self._conns[t.topic] = self._writer.add_connection(
            t.topic,
            t.msgtype,
            msgdef=t.msgdef,
            rihs01=t.rihs01,
            offered_qos_profiles=list(t.offered_qos),
        )

    def write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._conns[topic], t_ns, data)
        self.start_ns = min(self.start_ns, t_ns)
        self.end_ns = max(self.end_ns, t_ns)
        self.count += 1

    def size_bytes(self) -> int:
        """Bytes on disk plus the pending (not yet written) chunk."""
        storage: Any = self._writer.storage
        return int(storage.bio.tell() + storage.chunk.bio.tell())

    def flush(self) -> None:
        """Write the pending chunk (if it holds anything) and push the file buffer to the OS."""
        storage: Any = self._writer.storage
        if storage.chunk.bio.tell():
            storage.close_chunk()
        storage.bio.flush()

    def info(self) -> FileInfo:
        start, duration = _time_span(self.start_ns, self.end_ns, self.count)
        counts = tuple((c.topic, self._writer.counts[c.id]) for c in self._conns.values())
        return FileInfo(self.path.name, start, duration, self.count, counts)

    def close(self) -> FileInfo:
        info = self.info()
        self._writer.close()
        self._writer.metapath.unlink(missing_ok=True)
        return info


class BagWriter:
    """Write a ROS 2 bag (MCAP storage, rosbag2 version 9) from serialized CDR messages.

    Usage::

        with BagWriter("bags/run1", BagWriterConfig.from_yaml()) as bag:
            bag.add_topic("/PSM1/measured_js", "sensor_msgs/msg/JointState")
            bag.write("/PSM1/measured_js", t_ns, cdr_bytes)

    Args:
        path: bag directory to create; must not exist (its parent is created if needed).
        config: splitting and flushing.
        typestore: type store giving message definitions and hashes (default: ROS 2 Jazzy).
        custom_data: string key/values stored in ``metadata.yaml`` ``custom_data``.

    Raises:
        BagError: the path exists already.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        config: BagWriterConfig,
        *,
        typestore: Typestore | None = None,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(str(self.path), "exists already, not overwriting")
        self.config = config
        self._ts = typestore if typestore is not None else default_typestore()
        self._custom = dict(custom_data or {})
        self._topics: dict[str, TopicSpec] = {}
        self._closed: list[FileInfo] = []
        self._file: _SplitFile | None = None
        self._last_flush_ns: int | None = None
        self._is_closed = False
        self.path.mkdir(parents=True)
        self._open_file()

    # -- public API ---------------------------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicSpec]:
        """Topics added so far, by name."""
        return dict(self._topics)

    @property
    def files(self) -> list[Path]:
        """Storage files written so far (the open one last)."""
        names = [f.path for f in self._closed]
        if self._file is not None:
            names.append(self._file.path.name)
        return [self.path / n for n in names]

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(f.message_count for f in self._closed) + (self._file.count if self._file else 0)

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
        offered_qos: Sequence[Qos] = (),
    ) -> TopicSpec:
        """Register a topic; must precede its first :meth:`write`.

        Args:
            topic: topic name (absolute, e.g. ``/PSM1/measured_js``).
            msgtype: ``pkg/msg/Name``. Its definition comes from the type store unless ``msgdef``
                and ``rihs01`` are given.
            msgdef: ros2msg definition text, for types the type store lacks.
            rihs01: RIHS01 type hash that goes with ``msgdef``.
            offered_qos: publisher QoS profiles, stored for players.

        Raises:
            BagError: bag closed, or the topic exists with another type.
            BagMessageTypeError: the type is unknown and no definition was given.
        """
        self._check_open()
        if not topic.startswith("/"):
            raise BagError(str(self.path), f"topic {topic!r} must be absolute (start with '/')")
        if topic in self._topics:
            if self._topics[topic].msgtype != msgtype:
                raise BagError(
                    str(self.path),
                    f"topic {topic!r} already added as {self._topics[topic].msgtype}, "
                    f"not {msgtype}",
                )
            return self._topics[topic]
        if msgdef is None or rihs01 is None:
            if msgtype not in self._ts.fielddefs:
                raise BagMessageTypeError(
                    str(self.path), topic, msgtype, "not in the type store and no msgdef given"
                )
            msgdef, _ = self._ts.generate_msgdef(msgtype, ros_version=2)
            rihs01 = self._ts.hash_rihs01(msgtype)
        spec = TopicSpec(topic, msgtype, msgdef, rihs01, tuple(offered_qos))
        self._topics[topic] = spec
        current = self._current()
        current.add(spec)
        current.flush()
        self._write_metadata()
        return spec

    def write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message.

        Args:
            topic: a topic added with :meth:`add_topic`.
            t_ns: message time [ns since epoch], recorded as log and publish time.
            data: CDR bytes, e.g. from a ``raw=True`` subscription or ``Typestore.serialize_cdr``.

        Raises:
            BagError: bag closed, unknown topic, bad timestamp or empty data.
        """
        self._check_open()
        if topic not in self._topics:
            raise BagError(str(self.path), f"write to topic {topic!r} that was not added")
        if isinstance(t_ns, bool) or not isinstance(t_ns, int) or not 0 <= t_ns <= _MAX_T_NS:
            raise BagError(str(self.path), f"timestamp {t_ns!r} must be an int in [0, 2^63)")
        if len(data) == 0:
            raise BagError(str(self.path), f"empty message data on {topic!r}")
        current = self._current()
        if current.count and self._must_split(current, t_ns):
            self._rotate()
            current = self._current()
        current.write(topic, t_ns, data)
        if self._last_flush_ns is None or t_ns < self._last_flush_ns:
            self._last_flush_ns = t_ns
        elif (t_ns - self._last_flush_ns) >= self.config.flush_period_s * _NS_PER_S:
            self.flush()
            self._last_flush_ns = t_ns

    def flush(self) -> None:
        """Write the pending chunk to the OS and update ``metadata.yaml`` (crash-safe point)."""
        self._current().flush()
        self._write_metadata()

    def close(self) -> list[FileInfo]:
        """Close the open file (summary and footer) and write the final ``metadata.yaml``.

        Returns:
            statistics of every storage file. Closing twice is a no-op.
        """
        if self._is_closed:
            return list(self._closed)
        if self._file is not None:
            self._closed.append(self._file.close())
            self._file = None
        self._is_closed = True
        self._write_metadata()
        return list(self._closed)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._is_closed:
            raise BagError(str(self.path), "bag writer is closed")

    def _current(self) -> _SplitFile:
        if self._is_closed or self._file is None:
            raise BagError(str(self.path), "bag writer is closed")
        return self._file

    def _must_split(self, current: _SplitFile, t_ns: int) -> bool:
        cfg = self.config
        if cfg.max_file_size_bytes and current.size_bytes() >= cfg.max_file_size_bytes:
            return True
        return bool(cfg.max_file_duration_s) and (
            t_ns - current.start_ns >= cfg.max_file_duration_s * _NS_PER_S
        )

    def _open_file(self) -> None:
        name = f"{self.path.name}_{len(self._closed)}"
        self._file = _SplitFile(self.path, name, list(self._topics.values()))
        self._file.flush()  # header and schemas on disk: a crash right now leaves a valid prefix
        self._write_metadata()

    def _rotate(self) -> None:
        self._closed.append(self._current().close())
        self._file = None
        self._open_file()

    def _write_metadata(self) -> None:
        files = list(self._closed)
        if self._file is not None:
            files.append(self._file.info())
        content = metadata_dict(list(self._topics.values()), files, custom_data=self._custom)
        write_metadata(self.path, content)
