"""Read ROS 1 and ROS 2 bags as one time-ordered stream of decoded ROS 2 messages; repair them.

A bag is a rosbag2 directory (``metadata.yaml`` plus ``*.mcap`` or ``*.db3`` files, as
:class:`rcm_control.bag.writer.BagWriter` or ``ros2 bag record`` write it), a single ``.mcap``
or ``.db3`` file, or a ROS 1 ``.bag`` file. Complete storage files are read through rosbags'
``AnyReader`` with the message definitions the bag carries. Messages of a ROS 1 bag are turned
into ROS 2 CDR on reading (``std_msgs/Header`` loses ``seq``; renamed types such as
``tf/tfMessage`` get their ROS 2 names), so every consumer sees ROS 2 messages whatever the
format. An MCAP file that ends without its footer (a crash while recording) is scanned record by
record instead: everything up to the last complete top-level record is kept (with
:class:`BagWriter`, all but the last flush period).

Errors are typed (:mod:`rcm_control.exceptions`): :class:`BagNotFoundError`,
:class:`BagTruncatedError`, :class:`BagTopicError`, :class:`BagMessageTypeError`,
:class:`ImageEncodingError`, :class:`BagError`. With ``strict=True`` (default) they are raised;
with ``strict=False`` they are collected in :attr:`BagReader.problems` and whatever could be read
is still returned.

Usage::

    for topic, msgtype, t_ns, msg in read_messages("bags/run1", ["/PSM1/measured_js"]):
        q = msg.position
"""

from __future__ import annotations

import heapq
import os
import re
import shutil
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel as McapChannel
from mcap.records import Message as McapMessage
from mcap.records import Schema as McapSchema
from mcap.stream_reader import StreamReader
from rosbags.convert.converter import STATIC_MSGTYPE_RENAMES, is_same_wireformat, migrate_bytes
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

from rcm_control.bag.writer import (
    MCAP_SUFFIX,
    METADATA_FILE,
    BagWriter,
    BagWriterConfig,
    FileInfo,
    TopicSpec,
    _SplitFile,
    default_typestore,
    metadata_dict,
    write_metadata,
)
from rcm_control.exceptions import (
    BagError,
    BagMessageTypeError,
    BagNotFoundError,
    BagTopicError,
    BagTruncatedError,
    ImageEncodingError,
)

#: MCAP magic bytes (start and end of a complete file) and opcodes used by the scanner.
_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER = 0x02
_RECORD_HEADER = 9  # opcode (1 byte) + record length (8 bytes)
#: Channels per pixel of the uncompressed sensor_msgs/Image encodings understood here.
IMAGE_CHANNELS: dict[str, tuple[int, type[np.generic]]] = {
    "mono8": (1, np.uint8),
    "mono16": (1, np.uint16),
    "bgr8": (3, np.uint8),
    "rgb8": (3, np.uint8),
    "bgra8": (4, np.uint8),
    "rgba8": (4, np.uint8),
}
IMAGE_MSGTYPE = "sensor_msgs/msg/Image"
#: Suffix given by :func:`repair` to a truncated file it replaced.
TRUNCATED_SUFFIX = ".truncated"
_SPLIT_INDEX = re.compile(r"_(\d+)\.(?:mcap|db3)$")
#: Storage file suffixes read: MCAP and sqlite3 (ROS 2), rosbag1 (ROS 1).
DB3_SUFFIX = ".db3"
ROS1_SUFFIX = ".bag"
STORAGE_SUFFIXES = (MCAP_SUFFIX, DB3_SUFFIX, ROS1_SUFFIX)
#: rosbag2 ``storage_identifier`` -> suffix of its files.
_STORAGE_IDS = {"mcap": MCAP_SUFFIX, "sqlite3": DB3_SUFFIX}
Converter = Callable[[bytes | memoryview], bytes | memoryview]


class BagMessage(NamedTuple):
    """One message of a bag: ``topic, msgtype, t_ns, msg`` (``msg`` decoded, or CDR bytes)."""

    topic: str
    msgtype: str
    t_ns: int
    msg: Any


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: its type, its message count, its definition and type hash."""

    topic: str
    msgtype: str
    count: int
    msgdef: str
    rihs01: str


@dataclass
class _FileSource:
    """One storage file: its connections, statistics and, for truncated files, its messages."""

    path: Path
    topics: dict[str, TopicInfo]
    start_ns: int
    end_ns: int
    count: int
    truncated: bool
    recovered: list[tuple[int, int, str, bytes]] = field(default_factory=list)
    detail: str = ""

    def info(self) -> FileInfo:
        duration = max(0, self.end_ns - self.start_ns) if self.count else 0
        counts = tuple((t.topic, t.count) for t in self.topics.values())
        return FileInfo(self.path.name, self.start_ns, duration, self.count, counts)


def _natural_key(p: Path) -> tuple[int, str]:
    m = _SPLIT_INDEX.search(p.name)
    return (int(m.group(1)) if m else -1, p.name)


def storage_files(path: Path, problems: list[BagError] | None = None) -> list[Path]:
    """Return the storage files of a bag directory (or ``[path]`` for a single file).

    Files named in ``metadata.yaml`` come first, in its order; other storage files of the same
    format in the directory (a crashed split) follow in split order. A single file must be
    ``.mcap``, ``.db3`` or a ROS 1 ``.bag``.

    Raises:
        BagNotFoundError: the path does not exist, is a file of another kind, or is a directory
            holding no storage file.
        BagError: ``metadata.yaml`` is unreadable or names a missing file (only when
            ``problems`` is None; otherwise the problem is appended there).
    """

    def problem(err: BagError) -> None:
        if problems is None:
            raise err
        problems.append(err)

    if not path.exists():
        raise BagNotFoundError(str(path))
    if path.is_file():
        if path.suffix not in STORAGE_SUFFIXES:
            kinds = ", ".join(STORAGE_SUFFIXES)
            raise BagNotFoundError(str(path), f"not a bag file (suffix {path.suffix!r}; {kinds})")
        return [path]
    listed: list[Path] = []
    suffixes: tuple[str, ...] = (MCAP_SUFFIX, DB3_SUFFIX)
    meta = path / METADATA_FILE
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            storage = info.get("storage_identifier")
            listed = [path / Path(p).name for p in info["relative_file_paths"]]
        except (yaml.YAMLError, KeyError, TypeError, AttributeError) as err:
            problem(BagError(str(meta), f"unreadable metadata ({err!r})"))
        else:
            if storage in _STORAGE_IDS:
                suffixes = (_STORAGE_IDS[storage],)
            else:
                known = sorted(_STORAGE_IDS)
                problem(BagError(str(path), f"storage {storage!r} is not one of {known}"))
        for p in listed:
            if not p.is_file():
                problem(BagError(str(p), "listed in metadata.yaml but missing"))
    present = [p for p in listed if p.is_file()]
    if present:
        suffixes = (present[0].suffix,)
    found = (p for sfx in suffixes for p in path.glob(f"*{sfx}"))
    extra = sorted((p for p in found if p not in present), key=_natural_key)
    files = present + extra
    if not files:
        raise BagNotFoundError(str(path), "no .mcap or .db3 storage file in the directory")
    if len({p.suffix for p in files}) > 1:
        problem(BagError(str(path), "the directory mixes .mcap and .db3 files"))
        files = [p for p in files if p.suffix == files[0].suffix]
    return files


class _Bounded:
    """Read-only view of the first ``limit`` bytes of a binary file (for the MCAP scanner)."""

    def __init__(self, f: Any, limit: int) -> None:
        self._f, self._left = f, limit

    def read(self, n: int = -1) -> bytes:
        n = self._left if n < 0 else min(n, self._left)
        data = self._f.read(n) if n else b""
        self._left -= len(data)
        return bytes(data)


def _complete_prefix(path: Path) -> tuple[int, bool]:
    """Return (bytes of complete top-level records incl. magic, footer found)."""
    size = path.stat().st_size
    with path.open("rb") as f:
        magic = f.read(len(_MAGIC))
        if magic != _MAGIC[: len(magic)] or not magic:
            raise BagError(str(path), "not an MCAP file (bad magic)")
        if len(magic) < len(_MAGIC):
            return 0, False  # crashed before the header reached the disk
        pos = len(_MAGIC)
        while True:
            head = f.read(_RECORD_HEADER)
            if len(head) < _RECORD_HEADER:
                return pos, False
            length = int.from_bytes(head[1:], "little")
            end = pos + _RECORD_HEADER + length
            if end > size:
                return pos, False
            if head[0] == _OP_FOOTER:
                return end, True
            f.seek(end)
            pos = end


def _scan_file(path: Path) -> _FileSource:
    """Read a footerless MCAP file record by record, keeping all complete records."""
    prefix, footer = _complete_prefix(path)
    if prefix == 0:
        return _FileSource(path, {}, 0, 0, 0, truncated=True, detail="no MCAP header")
    schemas: dict[int, McapSchema] = {}
    channels: dict[int, McapChannel] = {}
    msgs: list[tuple[int, int, str, bytes]] = []
    seq = 0
    detail = f"no footer; {path.stat().st_size - prefix} bytes after the last complete record"
    with path.open("rb") as f:
        f.seek(len(_MAGIC))
        bounded = _Bounded(f, prefix - len(_MAGIC))
        reader = StreamReader(bounded, skip_magic=True, record_size_limit=None)
        try:
            for rec in reader.records:
                if isinstance(rec, McapSchema):
                    schemas[rec.id] = rec
                elif isinstance(rec, McapChannel):
                    channels[rec.id] = rec
                elif isinstance(rec, McapMessage) and rec.channel_id in channels:
                    msgs.append((rec.log_time, seq, channels[rec.channel_id].topic, rec.data))
                    seq += 1
        except EndOfFile:
            pass  # the normal end of a footerless file: the bound after the last record
        except (McapError, ValueError, OSError) as err:
            detail = f"scan stopped: {err!r}"
    if footer:
        detail = "footer present but the index is unreadable"
    msgs.sort(key=lambda m: (m[0], m[1]))
    counts: dict[str, int] = {}
    for _, _, topic, _ in msgs:
        counts[topic] = counts.get(topic, 0) + 1
    topics = {}
    for ch in channels.values():
        sc = schemas.get(ch.schema_id)
        topics[ch.topic] = TopicInfo(
            ch.topic,
            sc.name if sc else "",
            counts.get(ch.topic, 0),
            sc.data.decode("utf8", "replace") if sc else "",
            "",
        )
    return _FileSource(
        path,
        topics,
        msgs[0][0] if msgs else 0,
        msgs[-1][0] if msgs else 0,
        len(msgs),
        truncated=True,
        recovered=msgs,
        detail=detail,
    )


@dataclass
class _Storage:
    """An open storage file: rosbags' reader and, per message type, the bytes -> CDR step."""

    reader: AnyReader
    converters: dict[str, Converter]
    msgtypes: dict[str, str]  # bag type name -> ROS 2 type name

    def close(self) -> None:
        self.reader.close()


def _ros1_converters(reader: AnyReader, ts: Typestore, path: Path) -> dict[str, Converter]:
    """ROS 1 bytes -> ROS 2 CDR per bag type, registering types ``ts`` lacks from the bag."""
    out: dict[str, Converter] = {}
    cache: dict[str, object] = {}
    for c in reader.connections:
        src = c.msgtype
        if src in out:
            continue
        dst = STATIC_MSGTYPE_RENAMES.get(src, src)
        try:
            if dst not in ts.fielddefs:
                text, _ = reader.typestore.generate_msgdef(src, ros_version=2)
                types = get_types_from_msg(text, dst)
                types.pop("std_msgs/msg/Header", None)
                ts.register(types)
            if is_same_wireformat(reader.typestore, ts, src, dst):
                out[src] = lambda raw, dst=dst: ts.ros1_to_cdr(raw, dst)
            else:
                out[src] = lambda raw, src=src, dst=dst: migrate_bytes(
                    reader.typestore, ts, src, dst, cache, raw, src_is2=False, dst_is2=True
                )
        except Exception as err:  # rosbags' parser and type store raise several types
            raise BagMessageTypeError(
                str(path), c.topic, src, f"no ROS 2 equivalent ({err})"
            ) from err
    return out


def _open_file(path: Path, ts: Typestore) -> tuple[_FileSource, _Storage | None]:
    """Open one storage file with rosbags' AnyReader, or scan an MCAP file that is truncated.

    Raises:
        BagError: a ``.db3`` or ``.bag`` file rosbags cannot read.
        BagMessageTypeError: a ROS 1 type that has no ROS 2 form.
    """
    try:
        reader = AnyReader([path])
        reader.open()
    except AnyReaderError as err:
        if path.suffix == MCAP_SUFFIX:
            return _scan_file(path), None
        raise BagError(str(path), f"unreadable {path.suffix} file ({err})") from err
    try:
        if reader.is2:
            converters: dict[str, Converter] = {}
            msgtypes = {c.msgtype: c.msgtype for c in reader.connections}
            topics = {
                c.topic: TopicInfo(c.topic, c.msgtype, c.msgcount, c.msgdef.data, c.digest)
                for c in reader.connections
            }
        else:
            converters = _ros1_converters(reader, ts, path)
            msgtypes = {
                c.msgtype: STATIC_MSGTYPE_RENAMES.get(c.msgtype, c.msgtype)
                for c in reader.connections
            }
            topics = {}
            for c in reader.connections:
                dst = msgtypes[c.msgtype]
                prev = topics.get(c.topic)
                n = c.msgcount + (prev.count if prev else 0)
                msgdef, _ = ts.generate_msgdef(dst, ros_version=2)
                topics[c.topic] = TopicInfo(c.topic, dst, n, msgdef, ts.hash_rihs01(dst))
    except BaseException:
        reader.close()
        raise
    count = reader.message_count
    src = _FileSource(
        path,
        topics,
        reader.start_time if count else 0,
        reader.end_time - 1 if count else 0,
        count,
        truncated=False,
    )
    return src, _Storage(reader, converters, msgtypes)


def image_array(msg: Any, *, topic: str = "", path: str = "") -> npt.NDArray[Any]:
    """Return a ``sensor_msgs/Image`` as an array (H, W) or (H, W, C), a view of its data.

    Raises:
        ImageEncodingError: unsupported encoding (see :data:`IMAGE_CHANNELS`), big-endian
            16-bit data, or a step/size inconsistent with height, width and encoding.
    """
    enc = str(msg.encoding)
    if enc not in IMAGE_CHANNELS:
        raise ImageEncodingError(path, topic, enc, f"supported: {sorted(IMAGE_CHANNELS)}")
    channels, dtype = IMAGE_CHANNELS[enc]
    itemsize = np.dtype(dtype).itemsize
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if itemsize > 1 and msg.is_bigendian:
        raise ImageEncodingError(path, topic, enc, "big-endian data is not supported")
    row = w * channels * itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < row or data.size != h * step:
        raise ImageEncodingError(
            path, topic, enc, f"{h}x{w} with step {step} does not fit {data.size} data bytes"
        )
    rows = data.reshape(h, step)[:, :row]
    img = (
        rows.view(dtype).reshape(h, w, channels) if itemsize > 1 else rows.reshape(h, w, channels)
    )
    return img[:, :, 0] if channels == 1 else img


class BagReader:
    """Time-ordered reader of a bag: rosbag2 directory, ``.mcap``, ``.db3`` or ROS 1 ``.bag``.

    Every message comes out as ROS 2 (CDR bytes from :meth:`raw_messages`, decoded with the
    ROS 2 type store from :meth:`messages`), whatever the format of the bag.

    Args:
        path: bag directory, ``.mcap``, ``.db3`` or ``.bag`` file.
        strict: raise on any problem (default); with False, collect problems in
            :attr:`problems` and read whatever can be read.
        typestore: rosbags type store for decoding (default: ROS 2 Jazzy). Types the store
            lacks are registered from the definitions embedded in the bag (a ROS 1 bag's
            definitions in their ROS 2 form).

    Raises (from :meth:`open`):
        BagNotFoundError: no such bag.
        BagTruncatedError: an MCAP file lacks its footer (strict only).
        BagMessageTypeError: a ROS 1 type with no ROS 2 form (strict only).
        BagError: unreadable metadata or files (strict only).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        strict: bool = True,
        typestore: Typestore | None = None,
    ) -> None:
        self.path = Path(path)
        self.strict = strict
        self.problems: list[BagError] = []
        self._ts = typestore if typestore is not None else default_typestore()
        self._sources: list[_FileSource] = []
        self._readers: list[_Storage | None] = []
        self._types_checked: dict[str, BagMessageTypeError | None] = {}
        self._is_open = False

    # -- opening ------------------------------------------------------------------------------

    def open(self) -> BagReader:
        """Open every storage file (scanning truncated ones). Returns self."""
        if self._is_open:
            return self
        files = storage_files(self.path, None if self.strict else self.problems)
        try:
            for p in files:
                try:
                    src, reader = _open_file(p, self._ts)
                except BagError as err:
                    self._problem(err)
                    continue
                self._sources.append(src)
                self._readers.append(reader)
                if src.truncated:
                    self._problem(BagTruncatedError(str(p), src.count, src.detail))
        except BaseException:
            self.close()
            raise
        self._is_open = True
        return self

    def close(self) -> None:
        """Close all storage files."""
        for r in self._readers:
            if r is not None:
                r.close()
        self._readers.clear()
        self._sources.clear()
        self._is_open = False

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- metadata -----------------------------------------------------------------------------

    @property
    def typestore(self) -> Typestore:
        """The type store messages are decoded with (holds the types registered from the bag)."""
        return self._ts

    @property
    def formats(self) -> list[str]:
        """Storage format of each file read: ``mcap``, ``sqlite3`` or ``rosbag1``."""
        names = {MCAP_SUFFIX: "mcap", DB3_SUFFIX: "sqlite3", ROS1_SUFFIX: "rosbag1"}
        return [names.get(s.path.suffix, s.path.suffix) for s in self._sources]

    @property
    def files(self) -> list[Path]:
        """Storage files read."""
        return [s.path for s in self._sources]

    @property
    def truncated_files(self) -> list[Path]:
        """Storage files that lacked their footer (read by scanning)."""
        return [s.path for s in self._sources if s.truncated]

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics over all files (counts summed), by name."""
        out: dict[str, TopicInfo] = {}
        for s in self._sources:
            for name, t in s.topics.items():
                if name in out:
                    prev = out[name]
                    out[name] = TopicInfo(
                        name, prev.msgtype, prev.count + t.count, prev.msgdef, prev.rihs01
                    )
                else:
                    out[name] = t
        return out

    @property
    def message_count(self) -> int:
        """Number of readable messages."""
        return sum(s.count for s in self._sources)

    @property
    def start_ns(self) -> int:
        """Time of the first message [ns] (0 if empty)."""
        return min((s.start_ns for s in self._sources if s.count), default=0)

    @property
    def end_ns(self) -> int:
        """Time of the last message [ns] (0 if empty)."""
        return max((s.end_ns for s in self._sources if s.count), default=0)

    def file_infos(self) -> list[FileInfo]:
        """Statistics per storage file, as in ``metadata.yaml``."""
        return [s.info() for s in self._sources]

    # -- messages -----------------------------------------------------------------------------

    def raw_messages(
        self,
        topics: Collection[str] | None = None,
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Yield ``BagMessage(topic, msgtype, t_ns, cdr_bytes)`` in time order.

        Args:
            topics: topics to read (None = all).
            start_ns: first time to yield [ns], inclusive.
            stop_ns: time to stop at [ns], exclusive.

        Raises:
            BagTopicError: requested topics are missing (strict only; otherwise recorded).
        """
        self._check_open()
        wanted = self._wanted(topics)
        lo = -1 if start_ns is None else start_ns
        hi = 2**63 - 1 if stop_ns is None else stop_ns  # sqlite3 takes int64
        streams = [
            self._file_stream(i, s, wanted, lo, hi)
            for i, s in enumerate(self._sources)
            if any(t in wanted for t in s.topics)
        ]
        for t_ns, _, _, topic, msgtype, raw in heapq.merge(*streams):
            yield BagMessage(topic, msgtype, t_ns, raw)

    def messages(
        self,
        topics: Collection[str] | None = None,
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
        image_encodings: Collection[str] | None = None,
    ) -> Iterator[BagMessage]:
        """Yield decoded ``BagMessage(topic, msgtype, t_ns, msg)`` in time order.

        Args:
            topics: topics to read (None = all).
            start_ns: first time to yield [ns], inclusive.
            stop_ns: time to stop at [ns], exclusive.
            image_encodings: if given, ``sensor_msgs/Image`` messages must have one of these
                encodings and a consistent size (see :func:`image_array`).

        Raises:
            BagTopicError, BagMessageTypeError, ImageEncodingError, BagError (undecodable data):
                strict only; otherwise the message is skipped and the problem recorded.
        """
        for m in self.raw_messages(topics, start_ns=start_ns, stop_ns=stop_ns):
            try:
                msg = self.decode(m.topic, m.msgtype, m.msg)
                if image_encodings is not None and m.msgtype == IMAGE_MSGTYPE:
                    if msg.encoding not in image_encodings:
                        raise ImageEncodingError(
                            str(self.path),
                            m.topic,
                            msg.encoding,
                            f"expected one of {sorted(image_encodings)}",
                        )
                    image_array(msg, topic=m.topic, path=str(self.path))
            except BagError as err:
                self._problem(err)
                continue
            yield BagMessage(m.topic, m.msgtype, m.t_ns, msg)

    def decode(self, topic: str, msgtype: str, raw: bytes | memoryview) -> Any:
        """Decode CDR bytes of ``msgtype`` (registering the type from the bag if needed).

        Raises:
            BagMessageTypeError: the type is unknown and the bag has no usable definition.
            BagError: the bytes do not decode as ``msgtype``.
        """
        self._ensure_type(topic, msgtype)
        try:
            return self._ts.deserialize_cdr(raw, msgtype)
        except Exception as err:  # rosbags raises several types for corrupt CDR
            msg = f"message on {topic!r} does not decode as {msgtype}: {err!r}"
            raise BagError(str(self.path), msg) from err

    # -- internals ----------------------------------------------------------------------------

    def _check_open(self) -> None:
        if not self._is_open:
            raise BagError(str(self.path), "reader is not open")

    def _problem(self, err: BagError) -> None:
        if self.strict:
            raise err
        self.problems.append(err)

    def _wanted(self, topics: Collection[str] | None) -> set[str]:
        available = self.topics
        if topics is None:
            return set(available)
        missing = [t for t in topics if t not in available]
        if missing:
            self._problem(BagTopicError(str(self.path), missing, list(available)))
        return {t for t in topics if t in available}

    def _ensure_type(self, topic: str, msgtype: str) -> None:
        if msgtype in self._types_checked:
            err = self._types_checked[msgtype]
            if err is not None:
                raise err
            return
        error: BagMessageTypeError | None = None
        if msgtype not in self._ts.fielddefs:
            info = self.topics.get(topic)
            text = info.msgdef if info else ""
            try:
                if not text.strip():
                    raise ValueError("the bag holds no definition")
                self._ts.register(get_types_from_msg(text, msgtype))
            except Exception as err:  # rosbags' parser raises several types
                error = BagMessageTypeError(
                    str(self.path), topic, msgtype, f"unknown type ({err})"
                )
        self._types_checked[msgtype] = error
        if error is not None:
            raise error

    def _file_stream(
        self, index: int, src: _FileSource, wanted: set[str], lo: int, hi: int
    ) -> Iterator[tuple[int, int, int, str, str, bytes]]:
        types = {t: info.msgtype for t, info in src.topics.items()}
        reader = self._readers[index]
        if reader is None:
            for t_ns, seq, topic, raw in src.recovered:
                if topic in wanted and lo <= t_ns < hi:
                    yield t_ns, index, seq, topic, types[topic], raw
            return
        conns = [c for c in reader.reader.connections if c.topic in wanted]
        conv, names = reader.converters, reader.msgtypes
        for seq, (conn, t_ns, raw) in enumerate(
            reader.reader.messages(connections=conns, start=max(lo, 0), stop=hi)
        ):
            step = conv.get(conn.msgtype)
            if step is not None:
                try:
                    raw = step(raw)
                except Exception as err:  # rosbags' ROS 1 deserializer raises several types
                    what = f"ROS 1 message on {conn.topic!r} at {t_ns} does not decode ({err!r})"
                    self._problem(BagError(str(src.path), what))
                    continue
            yield t_ns, index, seq, conn.topic, names[conn.msgtype], raw


def read_messages(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    *,
    strict: bool = True,
    start_ns: int | None = None,
    stop_ns: int | None = None,
    image_encodings: Collection[str] | None = None,
    typestore: Typestore | None = None,
) -> Iterator[BagMessage]:
    """Generator over the decoded messages of a bag, in time order (see :class:`BagReader`)."""
    with BagReader(path, strict=strict, typestore=typestore) as reader:
        yield from reader.messages(
            topics, start_ns=start_ns, stop_ns=stop_ns, image_encodings=image_encodings
        )


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair` did.

    Attributes:
        path: the repaired (or newly written) bag.
        message_count: messages in the result.
        repaired_files: storage files that were truncated and rewritten.
        backups: where the truncated originals were kept (in-place repair).
        problems: messages of the problems met while reading.
    """

    path: Path
    message_count: int
    repaired_files: tuple[Path, ...]
    backups: tuple[Path, ...]
    problems: tuple[str, ...]


def _specs(topics: Sequence[TopicInfo], ts: Typestore) -> list[TopicSpec]:
    specs = []
    for t in topics:
        msgdef, rihs01 = t.msgdef, t.rihs01
        if t.msgtype in ts.fielddefs and (not msgdef or not rihs01):
            msgdef, _ = ts.generate_msgdef(t.msgtype, ros_version=2)
            rihs01 = ts.hash_rihs01(t.msgtype)
        specs.append(TopicSpec(t.topic, t.msgtype, msgdef, rihs01 or ""))
    return specs


def copy_bag(
    reader: BagReader,
    output: str | os.PathLike[str],
    config: BagWriterConfig | None = None,
    *,
    typestore: Typestore | None = None,
    topics: Collection[str] | None = None,
    custom_data: dict[str, str] | None = None,
) -> int:
    """Copy the readable messages of an open reader, in time order, into a new MCAP bag.

    Log times are kept, and so are the messages (ROS 2 CDR; a ROS 1 bag's messages in their
    ROS 2 form), so header stamps are unchanged. Returns the number of messages written.

    Raises:
        BagError: the output exists; reader errors (strict readers).
    """
    ts = typestore if typestore is not None else default_typestore()
    wanted = reader._wanted(topics)
    specs = _specs([t for t in reader.topics.values() if t.topic in wanted], ts)
    cfg = config or BagWriterConfig.from_yaml()
    with BagWriter(output, cfg, typestore=ts, custom_data=custom_data) as w:
        for s in specs:
            w.add_topic(s.topic, s.msgtype, msgdef=s.msgdef, rihs01=s.rihs01)
        for m in reader.raw_messages(sorted(wanted)):
            w.write(m.topic, m.t_ns, m.msg)
        return w.message_count


def repair(
    path: str | os.PathLike[str],
    output: str | os.PathLike[str] | None = None,
    *,
    config: BagWriterConfig | None = None,
    typestore: Typestore | None = None,
) -> RepairReport:
    """Make a crashed or truncated bag fully readable, keeping every recoverable message.

    In place (``output`` None): each truncated ``.mcap`` is renamed ``*.mcap.truncated`` and
    rewritten complete, then ``metadata.yaml`` is regenerated from all files. With ``output``:
    every readable message is copied, in time order, into a new bag written by
    :class:`BagWriter` (splitting per ``config``, default ``config/recorder.yaml``).

    Raises:
        BagNotFoundError: no such bag.
        BagError: the output exists, or nothing at all is readable.
    """
    src_path = Path(path)
    ts = typestore if typestore is not None else default_typestore()
    with BagReader(src_path, strict=False, typestore=ts) as reader:
        if not reader.files:
            raise BagError(str(src_path), "no readable storage file")
        specs = _specs(list(reader.topics.values()), ts)
        problems = tuple(str(p) for p in reader.problems)
        truncated = tuple(reader.truncated_files)
        if output is not None:
            out = Path(output)
            count = copy_bag(reader, out, config, typestore=ts)
            return RepairReport(out, count, truncated, (), problems)
        if src_path.is_file():
            raise BagError(str(src_path), "in-place repair needs a bag directory; give output")
        backups = []
        by_name = {s.topic: s for s in specs}
        for src in reader._sources:
            if not src.truncated:
                continue
            backup = src.path.with_name(src.path.name + TRUNCATED_SUFFIX)
            shutil.move(src.path, backup)
            backups.append(backup)
            fresh = _SplitFile(src.path.parent, src.path.stem, [by_name[t] for t in src.topics])
            for t_ns, _, topic, raw in src.recovered:
                fresh.write(topic, t_ns, raw)
            fresh.close()
        infos = reader.file_infos()
        count = reader.message_count
    write_metadata(src_path, metadata_dict(specs, infos))
    return RepairReport(src_path, count, truncated, tuple(backups), problems)
