"""rosbag2-style MCAP recordings: writer and reader of raw CDR messages. ROS-free.

The file format, the chunk policy (what a killed writer loses) and the bounded memory of
long recordings: docs/recording.md; damaged and truncated bags: docs/recording_failures.md.
"""
from __future__ import annotations

import io
import os
import re
import struct
import sys
import tempfile
import time
import warnings
import zlib
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, NamedTuple

import yaml
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, Message, MessageIndex, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)
from mcap.stream_reader import breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
LIBRARY = f'ivhm_bag.bag ({LIBRARY_IDENTIFIER})'
#: rosbag2 metadata version of Jazzy (QoS policies as strings).
ROSBAG2_VERSION = 9
ROS_DISTRO = 'jazzy'
#: Uncompressed chunk size (bytes): about a second of the whole bus (its rate:
#: docs/recording.md); zstd still packs the repeated channel names well.
CHUNK_SIZE_BYTES = 20 * 1024
#: Longest log-time span of one topic in one chunk (s): the bytes alone would let a chunk
#: hold several seconds of the vehicle bus without the derived topics, lost with a killed
#: writer.
CHUNK_SPAN_S = 0.5
#: Longest wall time a chunk stays open (s), for close_old_chunk: a slow or paused bus.
CHUNK_AGE_S = 0.5

#: Headroom (bytes) the recorder keeps free next to its bag (see :class:`BagWriter`).
RESERVE_BYTES = 256 * 1024
_CHUNK_OPCODE = b'\x06'

#: rmw's "infinite" duration, as rosbag2 writes it for unset deadline/lifespan/lease.
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_NS_PER_S = 1_000_000_000


class BagError(Exception):
    """A bag that cannot be written or read (missing, not MCAP, damaged, bad input)."""


class BagWarning(UserWarning):
    """A bag that was read only in part: truncated (writer killed) or with bad chunks."""


# ----------------------------------------------------------------------------- schemas
#: rosbag2's dependency scan of a .msg text: the type of every field line.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))
_SCHEMA_SEPARATOR = '=' * 80


def _msg_file(type_name: str) -> Path:
    """The .msg file of 'pkg/msg/Type' or 'pkg/Type' in an ament prefix (the venv's first)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts.insert(1, 'msg')
    if len(parts) != 3:
        raise BagError(f'message type {type_name!r} is not pkg/msg/Type')
    package, namespace, name = parts
    ament_prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    prefixes = [sys.prefix, *filter(None, ament_prefixes)]
    for prefix in prefixes:
        candidate = Path(prefix, 'share', package, namespace, f'{name}.msg')
        if candidate.is_file():
            return candidate
    raise BagError(f'no definition {package}/{namespace}/{name}.msg '
                   f'under {os.pathsep.join(prefixes)}')


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, as 'pkg/Type', sorted (rosbag2's std::set)."""
    found = set()
    for type_name in _MSG_FIELD_TYPE.findall(text):
        if type_name in _PRIMITIVE_TYPES:
            continue
        found.add(type_name if '/' in type_name else f'{package}/{type_name}')
    return sorted(found)


def message_definition(type_name: str) -> str:
    """Full ros2msg text of a type the rosbag2 way: its .msg text, then for each dependency
    (depth first, each once) a line of 80 '=', a line ``MSG: pkg/Type`` and its text."""
    seen: set[str] = set()

    def full_text(name: str) -> str:
        text = _msg_file(name).read_text(encoding='utf-8')
        for dependency in _msg_dependencies(text, name.split('/')[0]):
            if dependency not in seen:
                seen.add(dependency)
                text += f'\n{_SCHEMA_SEPARATOR}\nMSG: {dependency}\n{full_text(dependency)}'
        return text

    return full_text(type_name)


# ----------------------------------------------------------------------------- QoS
@dataclass(frozen=True)
class QosOffer:
    """A publisher QoS as recorded in ``offered_qos_profiles`` (rmw policy names)."""

    reliability: str = 'reliable'   # 'reliable' | 'best_effort'
    durability: str = 'volatile'    # 'volatile' | 'transient_local'
    history: str = 'keep_last'      # 'keep_last' | 'keep_all'
    depth: int = 10

    def as_rosbag2(self) -> dict:
        """The profile as rosbag2 (metadata version 9) serializes it."""
        return {
            'history': self.history, 'depth': self.depth,
            'reliability': self.reliability, 'durability': self.durability,
            'deadline': dict(_INFINITE), 'lifespan': dict(_INFINITE),
            'liveliness': 'automatic', 'liveliness_lease_duration': dict(_INFINITE),
            'avoid_ros_namespace_conventions': False,
        }


def _yaml(data: object) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False).rstrip('\n')


def offered_qos_yaml(offers: Sequence[QosOffer]) -> str:
    """The ``offered_qos_profiles`` channel metadata: a YAML sequence, as rosbag2 writes it."""
    return _yaml([offer.as_rosbag2() for offer in offers])


# ----------------------------------------------------------------------------- stamps
_TIME_LE = struct.Struct('<iI')
_TIME_BE = struct.Struct('>iI')


def cdr_stamp_ns(cdr: bytes) -> int:
    """Stamp (ns) of a CDR message whose first field is a builtin_interfaces/Time: the
    header.stamp of JointState and DiagnosticArray, the clock of rosgraph_msgs/Clock.

    Reads the 8 bytes after the 4-byte encapsulation header (int32 sec, uint32 nanosec)
    instead of deserializing, so that recording stays cheap per message."""
    if len(cdr) < 12 or cdr[0] != 0 or cdr[1] > 1:
        raise BagError(f'not a plain CDR message with a leading stamp ({len(cdr)} bytes)')
    sec, nanosec = (_TIME_LE if cdr[1] else _TIME_BE).unpack_from(cdr, 4)
    return sec * _NS_PER_S + nanosec


# ----------------------------------------------------------------------------- writer
def _write_all(file: IO[bytes], data: bytes) -> None:
    """Write all of ``data`` to an unbuffered file, whose write may be short (the rest
    then raises: ENOSPC, EIO, ...)."""
    view = memoryview(data)
    while view:
        view = view[file.write(view):]


class _FlushingStream:
    """A file the mcap Writer writes whole chunks to; each write goes to the OS at once
    (unbuffered), so that a killed process leaves every finished chunk in the file.
    ``writes`` counts the writes (between chunks the Writer writes nothing: messages go to
    the chunk in progress) and ``chunks`` the chunk records; ``good_bytes`` is where the
    last complete write ended, the length to cut the file back to after a failed one."""

    def __init__(self, file: IO[bytes]):
        self._file = file
        self.writes = 0
        self.chunks = 0
        self.good_bytes = 0

    def write(self, data: bytes) -> int:
        _write_all(self._file, data)
        self.writes += 1
        if data[:1] == _CHUNK_OPCODE:
            self.chunks += 1
        self.good_bytes += len(data)
        return len(data)

    def tell(self) -> int:
        return self.good_bytes

    def flush(self) -> None:
        pass   # nothing is buffered


class _ChunkIndexSpool:
    """The chunk indexes of a bag being written, in an unnamed file in the bag's directory
    (on the bag's disk; gone with the process, however it ends) instead of memory.

    The mcap Writer keeps a ChunkIndex object per chunk for the summary section it writes
    on close, which grows by the recording's length, not its content. This takes its
    place: the Writer only appends to it, and iterates over it once, in ``finish``.
    A failed write raises the OSError, which fails the bag like any other."""

    def __init__(self, directory: Path):
        # Unbuffered, so that a full disk fails the write of the chunk that needs it.
        self._file = tempfile.TemporaryFile(dir=directory, buffering=0)
        self._builder = RecordBuilder()
        self.count = 0

    def append(self, index: ChunkIndex) -> None:
        index.write(self._builder)
        _write_all(self._file, self._builder.end())
        self.count += 1

    def __iter__(self) -> Iterator[ChunkIndex]:
        self._file.seek(0)
        stream = ReadDataStream(io.BufferedReader(self._file))
        for _ in range(self.count):
            stream.read1()   # opcode
            stream.read8()   # record length
            yield ChunkIndex.read(stream)

    def close(self) -> None:
        self._file.close()


@dataclass(frozen=True)
class WriteFailure:
    """Why and where a bag stopped being written: what the file keeps after the cut."""

    reason: str                 # the OS error, e.g. 'No space left on device'
    errno: int | None
    bytes_kept: int             # file length after the cut back to the last complete chunk
    until_ns: int | None        # last stamp in the file (None: no message was kept)
    counts: dict[str, int]      # messages per topic in the file
    last_ns: dict[str, int]     # last stamp of each topic in the file


@dataclass
class _TopicEntry:
    channel_id: int
    type_name: str
    qos: tuple[QosOffer, ...]


class BagWriter:
    """Writes raw CDR messages to a rosbag2-style MCAP file; close() completes it.

    Topics are declared first with :meth:`add_topic`; :meth:`write` takes the serialized
    bytes as received and the sample stamp (ns) as log and publish time.

    A write that fails (disk full, I/O error, file size limit) does not raise: the writer
    cuts the file back to the end of its last complete write, closes it, and from then on
    ignores every message; :attr:`failure` says why and what the file keeps (it then reads
    as truncated, up to its last complete chunk). With ``reserve_bytes`` it holds that much
    disk space in ``<path>.reserve`` while recording and frees it when the bag fails or is
    closed, so that the run's other, small files (counts, logs, summary) still fit once the
    bag has filled the disk."""

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = CHUNK_SIZE_BYTES,
                 reserve_bytes: int = 0):
        self.path = Path(path)
        try:
            self._file = self.path.open('wb', buffering=0)
            self._chunk_indexes = _ChunkIndexSpool(self.path.parent)
        except OSError as err:
            raise BagError(f'cannot create bag {self.path}: {err.strerror}') from None
        self.reserve_path = reserve_path(self.path)
        #: Why the reserve could not be set aside (None: it was, or none was asked for).
        self.reserve_error = _reserve(self.reserve_path, reserve_bytes) if reserve_bytes else None
        self._stream = _FlushingStream(self._file)
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        # The Writer's own list of chunk indexes (name-mangled; mcap is pinned), replaced.
        self._writer._Writer__chunk_indices = self._chunk_indexes
        #: The chunk in progress: first log time (ns) of each topic in it, and the monotonic
        #: time of its first message; empty when no chunk is in progress.
        self._chunk_first_ns: dict[str, int] = {}
        self._chunk_opened_s = 0.0
        self._topics: dict[str, _TopicEntry] = {}
        self._schemas: dict[str, int] = {}
        self.counts: Counter[str] = Counter()
        self._start_ns: int | None = None
        self._end_ns = 0
        self._last_ns: dict[str, int] = {}
        #: counts, last stamp and each topic's last stamp as of the last chunk written out
        self._kept: tuple[Counter[str], int | None, dict[str, int]] = (Counter(), None, {})
        self._closed = False
        self.failure: WriteFailure | None = None
        self._guarded(self._writer.start, profile=PROFILE, library=LIBRARY)

    def add_topic(self, name: str, type_name: str, qos: Sequence[QosOffer]) -> None:
        """Declare a topic ('pkg/msg/Type') and the QoS its publishers offer."""
        if name in self._topics:
            raise BagError(f'topic {name} declared twice')
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING,
                data=message_definition(type_name).encode())
        channel_id = self._writer.register_channel(
            topic=name, message_encoding=MESSAGE_ENCODING,
            schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': offered_qos_yaml(qos), 'topic_type_hash': ''})
        self._topics[name] = _TopicEntry(channel_id, type_name, tuple(qos))

    def write(self, topic: str, log_time_ns: int, cdr: bytes) -> None:
        """Append one message (CDR bytes as received) stamped ``log_time_ns``; nothing once
        the bag has failed."""
        if log_time_ns < 0:
            raise BagError(f'negative stamp {log_time_ns} ns on {topic}')
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'topic {topic} was not declared')
        if self._closed:
            return
        writes = self._stream.writes
        self.counts[topic] += 1
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        self._end_ns = max(self._end_ns, log_time_ns)
        if log_time_ns > self._last_ns.get(topic, -1):
            self._last_ns[topic] = log_time_ns
        if not self._guarded(self._writer.add_message, channel_id=entry.channel_id,
                             log_time=log_time_ns, data=cdr, publish_time=log_time_ns):
            return
        if self._stream.writes != writes:       # the Writer closed the chunk (by size)
            self._chunk_first_ns.clear()
            return
        if not self._chunk_first_ns:
            self._chunk_opened_s = time.monotonic()
        first = self._chunk_first_ns.setdefault(topic, log_time_ns)
        if log_time_ns - first > CHUNK_SPAN_S * _NS_PER_S:
            self._close_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (name, string key-value pairs), written at once (nothing once
        the bag has failed)."""
        if not self._closed:
            self._guarded(self._writer.add_metadata, name=name, data=data)

    def add_attachment(self, name: str, media_type: str, data: bytes,
                       log_time_ns: int = 0) -> None:
        """An attachment record (a file in the bag), written at once; created now (nothing
        once the bag has failed)."""
        if not self._closed:
            self._guarded(self._writer.add_attachment, create_time=time.time_ns(),
                          log_time=log_time_ns, name=name, media_type=media_type, data=data)

    def _close_chunk(self) -> None:
        # finishes the chunk in progress and writes it out
        if self._guarded(self._writer.flush):
            self._chunk_first_ns.clear()

    def close_old_chunk(self, max_age_s: float = CHUNK_AGE_S) -> bool:
        """Close the chunk in progress if its first message came more than ``max_age_s``
        ago (monotonic); returns whether it did. For a steady timer of the recording node."""
        if self._closed or not self._chunk_first_ns \
                or time.monotonic() - self._chunk_opened_s <= max_age_s:
            return False
        self._close_chunk()
        return True

    def _guarded(self, write: Callable[..., object], **kwargs: object) -> bool:
        """Call one of the Writer's writing methods; on an OS error, fail the bag (see the
        class docstring) and return False."""
        chunks = self._stream.chunks
        try:
            write(**kwargs)
        except OSError as err:
            self._fail(err, chunk_written=self._stream.chunks != chunks)
            return False
        if self._stream.chunks != chunks:
            self._kept = (self.counts.copy(), self._end_ns, dict(self._last_ns))
        return True

    def _fail(self, err: OSError, chunk_written: bool) -> None:
        self._closed = True
        self.reserve_path.unlink(missing_ok=True)
        self._chunk_indexes.close()
        if chunk_written:    # the chunk went out, a later record of the same flush failed
            self._kept = (self.counts.copy(), self._end_ns, dict(self._last_ns))
        try:
            self._file.truncate(self._stream.good_bytes)
        except OSError:
            pass   # the partial record stays: the reader stops before it all the same
        finally:
            self._file.close()
        self.counts, until_ns, last_ns = self._kept
        self.failure = WriteFailure(
            reason=err.strerror or str(err), errno=err.errno,
            bytes_kept=self._stream.good_bytes, until_ns=until_ns,
            counts=dict(self.counts), last_ns=last_ns)

    def _bag_info(self) -> dict:
        """rosbag2's BagMetadata (version 9), as its MCAP plugin stores it on close."""
        start = self._start_ns or 0
        duration = {'nanoseconds': self._end_ns - start}
        starting_time = {'nanoseconds_since_epoch': start}
        total = sum(self.counts.values())
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': duration,
            'starting_time': starting_time,
            'message_count': total,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': name, 'type': entry.type_name,
                    'serialization_format': MESSAGE_ENCODING,
                    'offered_qos_profiles': [offer.as_rosbag2() for offer in entry.qos],
                    'type_description_hash': ''},
                 'message_count': self.counts[name]}
                for name, entry in self._topics.items()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name, 'starting_time': starting_time,
                       'duration': duration, 'message_count': total}],
            'custom_data': {},
            'ros_distro': ROS_DISTRO,
        }

    def close(self) -> None:
        """Write the last chunk, the rosbag2 metadata, summary and statistics (the reserve
        freed first: they need room); idempotent, and nothing for a failed bag."""
        if self._closed:
            return
        self.reserve_path.unlink(missing_ok=True)
        if self._guarded(self._writer.add_metadata, name='rosbag2',
                         data={'serialized_metadata': _yaml(self._bag_info())}) \
                and self._guarded(self._writer.finish):
            self._closed = True
            self._chunk_indexes.close()
            self._file.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _reserve(path: Path, size: int) -> str | None:
    """Set ``size`` bytes of disk aside in ``path``; returns why not, or None."""
    try:
        with path.open('wb') as file:
            os.posix_fallocate(file.fileno(), 0, size)
    except OSError as err:
        path.unlink(missing_ok=True)
        return f'{path}: {err.strerror}'
    return None


# ----------------------------------------------------------------------------- reader
class BagMessage(NamedTuple):
    """One recorded message: topic, type ('pkg/msg/Type'), log time (ns), CDR bytes."""

    topic: str
    type: str
    log_time_ns: int
    data: bytes


@dataclass
class Bag:
    """What :func:`read_bag` could read, and what it could not."""

    path: Path
    messages: list[BagMessage]            # in log-time order (file order among equal times)
    topics: dict[str, str]                # topic -> type, every channel, with or without data
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)   # name -> key-values
    attachments: dict[str, bytes] = field(default_factory=dict)         # name -> data
    files: list[Path] = field(default_factory=list)   # the parts read (a split bag: several)
    chunks: int = 0
    bad_chunks: int = 0                   # CRC mismatch or undecodable: skipped, reported
    truncated: bool = False               # the file ends before its footer (writer killed)
    unreadable_bytes: int = 0             # bytes after a damaged record that were not parsed
    problems: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """True when every byte of the file was read and checked."""
        return not self.problems

    def counts(self) -> dict[str, int]:
        """Messages per topic (0 for a topic without data)."""
        counts = dict.fromkeys(self.topics, 0)
        counts.update(Counter(m.topic for m in self.messages))
        return counts

    def __iter__(self) -> Iterator[BagMessage]:
        return iter(self.messages)


#: What decoding a damaged chunk can raise: CRC mismatch (a ValueError), zstd/lz4 errors,
#: broken records inside the chunk.
_CHUNK_ERRORS = (ValueError, struct.error, McapError, RuntimeError, zstandard.ZstdError)


def reserve_path(bag_path: str | os.PathLike) -> Path:
    """The file a recorder holds disk space in beside its bag (:class:`BagWriter`); a
    killed recorder leaves it behind."""
    return Path(f'{os.fspath(bag_path)}.reserve')


def counts_path(bag_path: str | os.PathLike) -> Path:
    """The side file the recorder keeps the per-topic counts of a recording in."""
    return Path(f'{os.fspath(bag_path)}.counts.json')


def split_name(path: str | os.PathLike, part: int) -> Path:
    """The file of part ``part`` (1, 2, ...) of a bag split beside ``path`` as rosbag2
    splits bags: ``flight.mcap``, ``flight_1.mcap``, ``flight_2.mcap`` (a restarted
    recorder goes on in the next part)."""
    path = Path(path)
    return path.with_name(f'{path.stem}_{part}{path.suffix}')


def bag_files(path: str | os.PathLike) -> list[Path]:
    """The files of a bag: a file and the parts split beside it (:func:`split_name`); a
    rosbag2 bag directory's ``relative_file_paths`` (its metadata.yaml), or, without one,
    its .mcap files in name order."""
    path = Path(path)
    if not path.is_dir():
        parts = [path]
        while split_name(path, len(parts)).is_file():
            parts.append(split_name(path, len(parts)))
        return parts
    metadata = path / 'metadata.yaml'
    if metadata.is_file():
        try:
            info = yaml.safe_load(metadata.read_text(encoding='utf-8'))
            names = info['rosbag2_bagfile_information']['relative_file_paths']
        except (OSError, yaml.YAMLError, KeyError, TypeError) as bad:
            raise BagError(f'{metadata}: not a rosbag2 metadata file '
                           f'({type(bad).__name__})') from None
        return [path / name for name in names]
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise BagError(f'{path}: a directory without metadata.yaml or .mcap files')
    return files


def read_bag(path: str | os.PathLike, *, strict: bool = False) -> Bag:
    """Read every message of an MCAP bag that can be trusted, in log-time order: a file
    with the parts split beside it, or a rosbag2 bag directory (:func:`bag_files`), read
    as one (:func:`read_bag_file` each)."""
    files = bag_files(path)
    if len(files) == 1:
        return read_bag_file(files[0], strict=strict)
    parts = [read_bag_file(f, strict=strict) for f in files]
    merged = Bag(path=Path(path), messages=sorted(
        (m for part in parts for m in part.messages), key=lambda m: m.log_time_ns),
        topics={t: ty for part in parts for t, ty in part.topics.items()},
        metadata={k: v for part in parts for k, v in part.metadata.items()},
        attachments={k: v for part in parts for k, v in part.attachments.items()},
        chunks=sum(p.chunks for p in parts), bad_chunks=sum(p.bad_chunks for p in parts),
        truncated=any(p.truncated for p in parts),
        unreadable_bytes=sum(p.unreadable_bytes for p in parts),
        problems=[f'{part.path.name}: {problem}' for part in parts for problem in part.problems],
        files=files)
    return merged


def read_bag_file(path: str | os.PathLike, *, strict: bool = False) -> Bag:
    """Read every message of one MCAP file that can be trusted, in log-time order.

    The records are read in file order; where one is damaged (a broken record header, a
    record cut short, bytes that are no record), the reading goes on at the next valid
    record: the next chunk that the summary's chunk index lists when the summary is intact
    (its CRC matches), else the next offset where a valid chunk (or metadata, attachment,
    schema, channel record) begins. Every byte range skipped is reported. A chunk whose CRC
    does not match (or that does not decompress) is skipped whole and counted: nothing of
    it is used. A file that ends before its footer is read up to its last complete chunk.
    Each problem is reported in the result and as a :class:`BagWarning`, or, with
    ``strict``, raised as :class:`BagError`. A missing, unreadable or non-MCAP file raises
    :class:`BagError`. How and why: docs/recording_failures.md."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise BagError(f'{path}: is a directory, not an MCAP bag') from None
    except OSError as err:
        raise BagError(f'cannot read bag {path}: {err.strerror}') from None
    bag = _BagScan(data, path).read()
    bag.files = [path]
    if bag.problems:
        summary = f'{path}: ' + '; '.join(bag.problems)
        if strict:
            raise BagError(summary)
        warnings.warn(summary, BagWarning, stacklevel=2)
    return bag


_MAGIC = b'\x89MCAP0\r\n'
_RECORD_HEAD = struct.Struct('<BQ')   # opcode, length of the content
_FOOTER = struct.Struct('<QQI')       # summary start, summary offset start, summary CRC
_FOOTER_RECORD_SIZE = _RECORD_HEAD.size + _FOOTER.size
_READERS: dict[int, Callable] = {
    Opcode.HEADER: Header.read, Opcode.FOOTER: Footer.read, Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.STATISTICS: Statistics.read, Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read, Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    Opcode.DATA_END: DataEnd.read}
#: Records the scan may resume at after damage: those that carry data (a chunk, or what a
#: bag keeps outside its chunks). The index records of the summary are left out: found by
#: chance in damaged bytes they would be taken at face value.
_RESUME_AT = frozenset((Opcode.CHUNK, Opcode.METADATA, Opcode.ATTACHMENT, Opcode.SCHEMA,
                        Opcode.CHANNEL, Opcode.DATA_END))
_RESUME_OPCODES = re.compile(b'[' + re.escape(bytes(sorted(_RESUME_AT))) + b']')
#: What parsing bytes that are no valid record can raise.
_RECORD_ERRORS = (ValueError, struct.error, McapError, UnicodeDecodeError, IndexError,
                  EOFError, OverflowError)


class _BagScan:
    """One reading of a bag's bytes (:func:`read_bag`)."""

    def __init__(self, data: bytes, path: Path):
        self.data = data
        self.path = path
        self.bag = Bag(path=path, messages=[], topics={})
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, int]] = {}
        self.found: list[Message] = []
        self.chunks_read: set[int] = set()   # offsets of the chunk records taken or judged

    def read(self) -> Bag:
        data, bag = self.data, self.bag
        if not data.startswith(_MAGIC):
            raise BagError(f'{self.path}: not an MCAP file')
        header = self.record_at(len(_MAGIC))
        if header is None or not isinstance(header[0], Header):
            raise BagError(f'{self.path}: not an MCAP file (no header record)')
        if header[0].profile != PROFILE:
            raise BagError(f'{self.path}: MCAP profile {header[0].profile!r}, expected {PROFILE!r}')
        indexed = self.indexed_chunks()
        position, footer_seen = header[1], False
        end_of_records = len(data) - len(_MAGIC) if data.endswith(_MAGIC) else len(data)
        while position < end_of_records:
            parsed = self.record_at(position)
            if parsed is None:
                resume = self.resume_after(position, indexed, end_of_records)
                self.skipped(position, resume, end_of_records, footer_seen)
                position = resume
                continue
            record, end = parsed
            if isinstance(record, Chunk):
                self.take_chunk(record, position, end)
            elif isinstance(record, Footer):
                footer_seen = True
            else:
                self.take(record)
            position = end
        for offset in indexed:   # an indexed chunk the scan stepped over (never, if sound)
            parsed = self.record_at(offset)
            if offset not in self.chunks_read and parsed and isinstance(parsed[0], Chunk):
                self.take_chunk(parsed[0], offset, parsed[1])
        if not footer_seen and not bag.truncated:
            bag.truncated = True
            bag.problems.append(f'truncated at byte {len(data)}: the writer did not close the bag')
        self.assemble()
        return bag

    def record_at(self, offset: int) -> tuple[object, int] | None:
        """The record at ``offset`` and where it ends, or None if no valid one is there:
        a known opcode, a length within the file, content that parses to exactly that
        length (framing that does not add up is damage, not a record)."""
        data = self.data
        if offset + _RECORD_HEAD.size > len(data):
            return None
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        start = offset + _RECORD_HEAD.size
        end = start + length
        reader = _READERS.get(opcode)
        if reader is None or end > len(data):
            return None
        stream = ReadDataStream(io.BytesIO(data[start:end]))
        try:
            record = reader(stream)
        except _RECORD_ERRORS:
            return None
        return (record, end) if stream.count == length else None

    def indexed_chunks(self) -> list[int]:
        """The chunk offsets of the summary's chunk index, when the summary is intact (its
        CRC matches); its schemas and channels are taken too. [] otherwise."""
        data = self.data
        at = len(data) - len(_MAGIC) - _FOOTER_RECORD_SIZE
        if at < 0 or not data.endswith(_MAGIC) or data[at] != Opcode.FOOTER:
            return []
        summary_start, _, summary_crc = _FOOTER.unpack_from(data, at + _RECORD_HEAD.size)
        crc_end = at + _FOOTER_RECORD_SIZE - 4
        if not 0 < summary_start <= at or (
                summary_crc and zlib.crc32(data[summary_start:crc_end]) != summary_crc):
            return []
        offsets, position = [], summary_start
        while position < at:
            parsed = self.record_at(position)
            if parsed is None:
                return []
            record, position = parsed
            if isinstance(record, ChunkIndex):
                offsets.append(record.chunk_start_offset)
            elif isinstance(record, (Schema, Channel)):
                self.take(record)
        return sorted(offsets)

    def resume_after(self, offset: int, indexed: list[int], end: int) -> int:
        """Where the scan goes on after a damaged record at ``offset``: the next indexed
        chunk, else the next offset holding a valid record to resume at; ``end`` if none."""
        later = [o for o in indexed if o > offset]
        if indexed:
            return later[0] if later else end
        for match in _RESUME_OPCODES.finditer(self.data, offset + 1, end):
            candidate = match.start()
            parsed = self.record_at(candidate)
            if parsed is not None and not isinstance(parsed[0], (Header, Footer)):
                return candidate
        return end

    def skipped(self, start: int, resume: int, end: int, footer_seen: bool) -> None:
        bag = self.bag
        bag.unreadable_bytes += resume - start
        if resume >= end and not footer_seen and end == len(self.data):
            bag.truncated = True
            bag.problems.append(f'truncated at byte {len(self.data)}: the writer did not close '
                                f'the bag; bytes {start}..{resume} hold no complete record')
        else:
            bag.problems.append(f'bytes {start}..{resume} skipped: no valid record there')

    def take_chunk(self, chunk: Chunk, offset: int, end: int) -> None:
        bag = self.bag
        self.chunks_read.add(offset)
        bag.chunks += 1
        try:
            inner = breakup_chunk(chunk, validate_crc=True)
        except _CHUNK_ERRORS as err:
            bag.bad_chunks += 1
            why = ('CRC mismatch' if isinstance(err, ValueError) and 'crc' in str(err).lower()
                   else 'its records do not decompress or parse')
            bag.problems.append(
                f'chunk {bag.chunks} at byte {offset} (bytes {offset}..{end}, log time '
                f'{chunk.message_start_time}..{chunk.message_end_time} ns) skipped: {why}')
            return
        for record in inner:
            self.take(record)

    def take(self, record: object) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record.name
        elif isinstance(record, Channel):
            self.channels[record.id] = (record.topic, record.schema_id)
        elif isinstance(record, Message):
            self.found.append(record)
        elif isinstance(record, Metadata):
            self.bag.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            self.bag.attachments[record.name] = record.data

    def assemble(self) -> None:
        bag, schemas, channels = self.bag, self.schemas, self.channels
        bag.topics = {topic: schemas.get(schema_id, '') for topic, schema_id in channels.values()}
        orphans = 0
        for message in sorted(self.found, key=lambda m: m.log_time):
            channel = channels.get(message.channel_id)
            if channel is None:
                orphans += 1
                continue
            topic, schema_id = channel
            bag.messages.append(BagMessage(topic, schemas.get(schema_id, ''), message.log_time,
                                           message.data))
        if orphans:
            bag.problems.append(f'{orphans} messages on channels whose definition was lost')
