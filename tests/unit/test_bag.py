"""The MCAP bag writer and reader, checked against mcap's own reader, rosbags and
mcap-ros2-support, and against damaged files.
"""
from __future__ import annotations

import errno
import os
import sys
import tracemalloc
from collections import Counter
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ivhm_bag import bag
from ivhm_bag.recorder_node import message_class
from ivhm_common import bus
from helpers import small_tmpfs

SAMPLES = 600   # 60 s of a 10 Hz bus: several chunks
TOPICS = (bus.CLOCK, bus.VEHICLE_STATE, bus.DIAGNOSTICS)

#: What rosbag2 (Jazzy) writes as offered_qos_profiles of a RELIABLE, VOLATILE,
#: KEEP_LAST(10000) publisher with default deadline, lifespan and liveliness.
BUS_QOS_YAML = """\
- history: keep_last
  depth: 10000
  reliability: reliable
  durability: volatile
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false"""


class Written(NamedTuple):
    topic: str
    type: str
    stamp_ns: int
    data: bytes
    fields: tuple


def stamp_ns(k: int) -> int:
    """Sample k: 100 ms steps with an odd nanosecond part, to catch any rounding."""
    return k * 100_000_000 + 7


TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = TYPESTORE.types


def synthetic_cdr(topic: bus.Topic, k: int) -> tuple[bytes, object]:
    """CDR of sample k on a topic, and the rosbags message it encodes.

    From rosbags' serializer, checked against rclpy's deserializer: rclpy's
    serialize_message (rmw_fastrtps, Jazzy) returns the *estimated* size, with uninitialized
    trailing bytes that rosbags rejects, whereas the wire, and so the recorder, carries the
    exact CDR (see test_recorder for rclpy-published messages)."""
    stamp = TYPES['builtin_interfaces/msg/Time'](
        sec=stamp_ns(k) // 1_000_000_000, nanosec=stamp_ns(k) % 1_000_000_000)
    header = TYPES['std_msgs/msg/Header'](stamp=stamp, frame_id='')
    if topic is bus.CLOCK:
        msg = TYPES[topic.type](clock=stamp)
    elif topic is bus.DIAGNOSTICS:
        status = TYPES['diagnostic_msgs/msg/DiagnosticStatus'](
            level=1 if k % 7 == 0 else 0, name='gnc_hm', message=f'sample {k}',
            hardware_id='gnc',
            values=[TYPES['diagnostic_msgs/msg/KeyValue'](key='residual', value=str(k / 4))])
        msg = TYPES[topic.type](header=header, status=[status])
    else:
        msg = TYPES[topic.type](
            header=header, name=list(topic.channels),
            position=np.array([k + 0.001 * c for c in range(len(topic.channels))]),
            velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))
    return bytes(TYPESTORE.serialize_cdr(msg, topic.type)), msg


def fields(topic: str, msg) -> tuple:
    """The values of a decoded message, from any of the three libraries."""
    if topic == bus.CLOCK.name:
        return (msg.clock.sec, msg.clock.nanosec)
    stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
    if topic == bus.DIAGNOSTICS.name:
        status = msg.status[0]
        # 'byte' is bytes of length 1 in rclpy, an int in rosbags and mcap-ros2-support.
        level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
        return stamp + (level, status.name, status.message,
                        [(kv.key, kv.value) for kv in status.values])
    return stamp + (list(msg.name), [float(v) for v in msg.position])


def write_flight(path: Path) -> list[Written]:
    """Write SAMPLES samples of TOPICS; /diagnostics goes in late bursts, as a slow
    publisher's would, so that file order is not log-time order. Returns what was written,
    in file order."""
    written: list[Written] = []
    late: list[Written] = []
    with bag.BagWriter(path) as writer:
        for topic in TOPICS:
            writer.add_topic(topic.name, topic.type, [bag.QosOffer(depth=bus.BUS_QOS_DEPTH)])
        for k in range(SAMPLES):
            for topic in TOPICS:
                data, msg = synthetic_cdr(topic, k)
                entry = Written(topic.name, topic.type, stamp_ns(k), data, fields(topic.name, msg))
                (late if topic is bus.DIAGNOSTICS else written).append(entry)
            if k % 10 == 9:
                written += late
                late.clear()
        written += late
        for entry in written:
            writer.write(entry.topic, entry.stamp_ns, entry.data)
    return written


def in_log_time_order(written: list[Written]) -> list[Written]:
    return sorted(written, key=lambda w: w.stamp_ns)


@pytest.fixture(scope='module')
def flight(tmp_path_factory) -> tuple[Path, list[Written]]:
    path = tmp_path_factory.mktemp('bag') / 'flight.mcap'
    return path, write_flight(path)


def chunk_messages(path: Path) -> list[list[tuple[int, int]]]:
    """(channel id, log time) of the messages of each chunk, decoded by mcap itself."""
    with path.open('rb') as file:
        return [[(r.channel_id, r.log_time) for r in breakup_chunk(record)
                 if isinstance(r, Message)]
                for record in StreamReader(file, emit_chunks=True).records
                if isinstance(record, Chunk)]


def test_cdr_stamp_is_header_stamp_or_clock():
    stamp = Time(sec=12, nanosec=345)
    state = JointState(name=['a'], position=[1.0])
    state.header.stamp = stamp
    diagnostics = DiagnosticArray()
    diagnostics.header.stamp = stamp
    for msg in (state, diagnostics, Clock(clock=stamp)):
        assert bag.cdr_stamp_ns(serialize_message(msg)) == 12_000_000_345
    with pytest.raises(bag.BagError):
        bag.cdr_stamp_ns(b'\x00\x01\x00\x00\x01')


def test_synthetic_cdr_is_what_rclpy_reads(flight):
    _, written = flight
    for entry in written:
        decoded = deserialize_message(entry.data, message_class(entry.type))
        assert fields(entry.topic, decoded) == entry.fields


def test_message_definition_is_rosbag2_concatenation():
    def msg_text(package: str, name: str) -> str:
        return Path(sys.prefix, 'share', package, 'msg', f'{name}.msg').read_text()

    separator = '=' * 80
    assert bag.message_definition('sensor_msgs/msg/JointState') == (
        msg_text('sensor_msgs', 'JointState')
        + f'\n{separator}\nMSG: std_msgs/Header\n' + msg_text('std_msgs', 'Header')
        + f'\n{separator}\nMSG: builtin_interfaces/Time\n'
        + msg_text('builtin_interfaces', 'Time'))


def test_file_is_rosbag2_mcap(flight):
    path, written = flight
    with path.open('rb') as file:
        reader = make_reader(file)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == 'ros2'
    assert header.library.startswith('ivhm_bag.bag')
    assert {s.name: s.encoding for s in summary.schemas.values()} == {
        t.type: 'ros2msg' for t in TOPICS}
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {t.name for t in TOPICS}
    for topic in TOPICS:
        channel = channels[topic.name]
        assert summary.schemas[channel.schema_id].name == topic.type
        assert channel.message_encoding == 'cdr'
        assert channel.metadata == {'offered_qos_profiles': BUS_QOS_YAML, 'topic_type_hash': ''}
        assert summary.statistics.channel_message_counts[channel.id] == SAMPLES
    assert summary.statistics.message_count == len(TOPICS) * SAMPLES
    assert summary.statistics.message_start_time == stamp_ns(0)
    assert summary.statistics.message_end_time == stamp_ns(SAMPLES - 1)
    # Small chunks: each closes as soon as it passes CHUNK_SIZE_BYTES.
    largest_record = max(len(w.data) for w in written) + 31
    assert len(summary.chunk_indexes) > 3
    assert all(c.uncompressed_size <= bag.CHUNK_SIZE_BYTES + largest_record
               for c in summary.chunk_indexes)

    info = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['message_count'] == len(TOPICS) * SAMPLES
    assert info['starting_time'] == {'nanoseconds_since_epoch': stamp_ns(0)}
    assert info['duration'] == {'nanoseconds': stamp_ns(SAMPLES - 1) - stamp_ns(0)}
    assert info['relative_file_paths'] == ['flight.mcap']
    assert {t['topic_metadata']['name']: (t['topic_metadata']['type'], t['message_count'])
            for t in info['topics_with_message_count']} == {
        t.name: (t.type, SAMPLES) for t in TOPICS}
    assert info['topics_with_message_count'][1]['topic_metadata']['offered_qos_profiles'] == \
        yaml.safe_load(BUS_QOS_YAML)


def test_own_reader_returns_raw_cdr_in_log_time_order(flight):
    path, written = flight
    recording = bag.read_bag(path, strict=True)
    assert recording.complete and not recording.truncated and recording.bad_chunks == 0
    assert recording.topics == {t.name: t.type for t in TOPICS}
    assert recording.counts() == {t.name: SAMPLES for t in TOPICS}
    assert list(recording) == [(w.topic, w.type, w.stamp_ns, w.data)
                               for w in in_log_time_order(written)]


def test_rosbags_reads_the_bag(flight):
    path, written = flight
    with AnyReader([path]) as reader:   # a bare .mcap file: no metadata.yaml needed
        assert {c.topic: (c.msgtype, c.msgcount) for c in reader.connections} == {
            t.name: (t.type, SAMPLES) for t in TOPICS}
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        assert [q.depth for q in qos[bus.VEHICLE_STATE.name]] == [bus.BUS_QOS_DEPTH]
        read = [(c.topic, t, bytes(raw), fields(c.topic, reader.deserialize(raw, c.msgtype)))
                for c, t, raw in reader.messages()]
    expected = [(w.topic, w.stamp_ns, w.data, w.fields) for w in written]
    assert sorted(read) == sorted(expected)
    assert [t for _, t, _, _ in read] == sorted(w.stamp_ns for w in written)


def test_mcap_ros2_reads_the_bag(flight):
    path, written = flight
    read = [(m.channel.topic, m.schema.name, m.log_time_ns, m.publish_time_ns,
             fields(m.channel.topic, m.ros_msg))
            for m in read_ros2_messages(path)]
    expected = [(w.topic, w.type, w.stamp_ns, w.stamp_ns, w.fields) for w in written]
    assert sorted(read) == sorted(expected)
    assert [r[2] for r in read] == sorted(w.stamp_ns for w in written)


def test_writer_memory_does_not_grow_with_the_recording_and_its_index_is_whole(tmp_path):
    """The chunk index waits on disk, not in the Writer's list (about 1 kB per chunk: 2 MB
    over these 2,000 chunks); the summary still indexes every chunk where it is, so an
    indexed reader finds every message."""
    path = tmp_path / 'long.mcap'
    data, _ = synthetic_cdr(bus.VEHICLE_STATE, 0)
    chunks, per_chunk = 2200, 3

    def write_chunks(writer: bag.BagWriter, first: int, last: int) -> None:
        for c in range(first, last):
            for k in range(per_chunk):
                writer.write(bus.VEHICLE_STATE.name, stamp_ns(c * per_chunk + k), data)
            assert writer.close_old_chunk(max_age_s=-1.0)

    tracemalloc.start()
    try:
        with bag.BagWriter(path) as writer:
            writer.add_topic(bus.VEHICLE_STATE.name, bus.VEHICLE_STATE.type, [bag.QosOffer()])
            write_chunks(writer, 0, 200)
            before = tracemalloc.get_traced_memory()[0]
            write_chunks(writer, 200, chunks)
            grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 20_000, grown
    assert os.listdir(tmp_path) == ['long.mcap']   # the spool had no name
    with path.open('rb') as file:
        starts = []
        for record in StreamReader(file, emit_chunks=True).records:
            if isinstance(record, Chunk):
                starts.append(record.message_start_time)
        file.seek(0)
        reader = make_reader(file)
        indexes = reader.get_summary().chunk_indexes
        times = [m.log_time for _, _, m in reader.iter_messages()]
    assert len(indexes) == chunks
    assert [i.message_start_time for i in indexes] == starts == [
        stamp_ns(c * per_chunk) for c in range(chunks)]
    assert times == [stamp_ns(k) for k in range(chunks * per_chunk)]


@pytest.mark.parametrize('cut', ['inside a chunk', 'between chunks'])
def test_truncated_bag_gives_its_complete_chunks(flight, tmp_path, cut):
    path, written = flight
    with path.open('rb') as file:
        chunks = sorted(make_reader(file).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    fourth = chunks[3]
    size = (fourth.chunk_start_offset + fourth.chunk_length // 2 if cut == 'inside a chunk'
            else fourth.chunk_start_offset)
    damaged = tmp_path / 'killed.mcap'
    damaged.write_bytes(path.read_bytes()[:size])

    with pytest.warns(bag.BagWarning, match='truncated'):
        recording = bag.read_bag(damaged)
    assert recording.truncated and recording.bad_chunks == 0 and recording.chunks == 3
    expected = Counter(log_time for chunk in chunk_messages(path)[:3] for _, log_time in chunk)
    assert Counter(m.log_time_ns for m in recording) == expected
    assert 0 < len(recording.messages) < len(written)
    by_key = {(w.topic, w.stamp_ns): w.data for w in written}
    assert all(by_key[m.topic, m.log_time_ns] == m.data for m in recording)
    with pytest.raises(bag.BagError, match='truncated'):
        bag.read_bag(damaged, strict=True)


def damaged_copy(path: Path, target: Path, chunk_number: int, where: str) -> None:
    """Copy of the bag with one byte of a chunk flipped: in its stored CRC or in the middle
    of its compressed records."""
    with path.open('rb') as file:
        chunk = sorted(make_reader(file).get_summary().chunk_indexes,
                       key=lambda c: c.chunk_start_offset)[chunk_number]
    # Chunk record: opcode, length (9 bytes); start, end, size (8 each), crc (4),
    # compression (4 + n), records length (8), records.
    crc_at = chunk.chunk_start_offset + 9 + 24
    records_at = crc_at + 4 + 4 + len(chunk.compression) + 8
    data = bytearray(path.read_bytes())
    data[crc_at if where == 'crc' else records_at + chunk.compressed_size // 2] ^= 0x5A
    target.write_bytes(bytes(data))


@pytest.mark.parametrize('where', ['crc', 'records'])
def test_corrupted_chunk_is_reported_and_skipped(flight, tmp_path, where):
    path, written = flight
    damaged = tmp_path / 'damaged.mcap'
    damaged_copy(path, damaged, 2, where)

    with pytest.warns(bag.BagWarning, match='chunk 3 .* skipped'):
        recording = bag.read_bag(damaged)
    assert recording.bad_chunks == 1 and not recording.truncated
    if where == 'crc':
        assert 'CRC mismatch' in recording.problems[0]
    lost = Counter(log_time for _, log_time in chunk_messages(path)[2])
    expected = Counter(w.stamp_ns for w in written) - lost
    assert Counter(m.log_time_ns for m in recording) == expected
    assert len(recording.messages) == len(written) - lost.total()
    with pytest.raises(bag.BagError, match='chunk 3'):
        bag.read_bag(damaged, strict=True)


def test_a_clock_without_its_state_is_not_replayed(tmp_path):
    from ivhm_bag.playback import bus_messages
    path = tmp_path / 'holes.mcap'
    missing_state = {4, 7}   # the stamps whose /vehicle/state a lost chunk took
    with bag.BagWriter(path) as writer:
        for topic in (bus.CLOCK, bus.VEHICLE_STATE):
            writer.add_topic(topic.name, topic.type, [bag.QosOffer(depth=bus.BUS_QOS_DEPTH)])
        for k in range(10):
            writer.write(bus.CLOCK.name, stamp_ns(k), synthetic_cdr(bus.CLOCK, k)[0])
            if k not in missing_state:
                writer.write(bus.VEHICLE_STATE.name, stamp_ns(k),
                             synthetic_cdr(bus.VEHICLE_STATE, k)[0])
    played = [(m.topic, m.log_time_ns) for m in bus_messages(bag.read_bag(path))]
    kept = [k for k in range(10) if k not in missing_state]
    assert played == [(t.name, stamp_ns(k)) for k in kept
                      for t in (bus.CLOCK, bus.VEHICLE_STATE)]


@pytest.mark.parametrize('content', [None, b'', b'not a bag\n', 'directory'])
def test_unreadable_file_is_a_one_line_bag_error(tmp_path, content):
    path = tmp_path / 'flight.mcap'
    if content == 'directory':
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(bag.BagError) as error:
        bag.read_bag(path)
    assert str(path) in str(error.value)
    assert '\n' not in str(error.value)


def test_writer_refuses_undeclared_topic_and_negative_stamp(tmp_path):
    with bag.BagWriter(tmp_path / 'b.mcap') as writer:
        writer.add_topic(bus.CLOCK.name, bus.CLOCK.type, [bag.QosOffer()])
        data = serialize_message(Clock())
        with pytest.raises(bag.BagError, match='not declared'):
            writer.write(bus.VEHICLE_STATE.name, 0, data)
        with pytest.raises(bag.BagError, match='negative'):
            writer.write(bus.CLOCK.name, -1, data)
        writer.write(bus.CLOCK.name, 5, data)
    assert [tuple(m) for m in bag.read_bag(tmp_path / 'b.mcap', strict=True)] == [
        (bus.CLOCK.name, bus.CLOCK.type, 5, data)]


def test_metadata_and_attachments_are_mcap_records_that_survive_truncation(tmp_path):
    path = tmp_path / 'described.mcap'
    run = {'command': 'run', 'command_line': '["ivhm.py", "run"]'}
    scenario = 'name: paper\nfaults:\n  thrust_loss: 1.0\nnoise: {seed: 7, scale: 2.0}\n'
    with bag.BagWriter(path) as writer:
        writer.add_topic(bus.CLOCK.name, bus.CLOCK.type, [bag.QosOffer()])
        writer.add_metadata('ivhm.run', run)
        writer.add_attachment('scenario.yaml', 'application/yaml', scenario.encode())
        for k in range(SAMPLES):
            writer.write(bus.CLOCK.name, stamp_ns(k), synthetic_cdr(bus.CLOCK, k)[0])
    with path.open('rb') as file:
        reader = make_reader(file)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
    assert metadata['ivhm.run'] == run and 'rosbag2' in metadata
    assert attachments == {'scenario.yaml': ('application/yaml', scenario.encode())}
    recording = bag.read_bag(path)
    assert recording.metadata['ivhm.run'] == run
    assert recording.attachments == {'scenario.yaml': scenario.encode()}
    # Written before the first chunk: a bag cut after its first chunk still has them.
    with path.open('rb') as file:
        first = min(c.chunk_start_offset + c.chunk_length
                    for c in make_reader(file).get_summary().chunk_indexes)
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[:first + 10])
    with pytest.warns(bag.BagWarning, match='truncated'):
        truncated = bag.read_bag(cut)
    assert truncated.metadata == {'ivhm.run': run}
    assert truncated.attachments == {'scenario.yaml': scenario.encode()}


# ----------------------------------------------------------------------------- disk full
def fill(writer: bag.BagWriter, samples: int) -> list[Written]:
    """Write ``samples`` samples of TOPICS in stamp order; returns what was written."""
    written = []
    for k in range(samples):
        for topic in TOPICS:
            data, msg = synthetic_cdr(topic, k)
            written.append(Written(topic.name, topic.type, stamp_ns(k), data,
                                   fields(topic.name, msg)))
            writer.write(topic.name, stamp_ns(k), data)
    return written


@pytest.mark.parametrize('reserve_kb', [0, 16])
def test_disk_full_cuts_the_bag_back_to_its_last_complete_chunk(tmp_path, reserve_kb):
    """A 64 kB tmpfs fills up: the writer stops, no exception; the file is exactly what it
    reports (bytes, messages, last stamp), readable as truncated up to that stamp, and the
    reserve is free again."""
    with small_tmpfs(tmp_path / 'disk', '64k') as disk:
        writer = bag.BagWriter(disk / 'flight.mcap', reserve_bytes=reserve_kb * 1024)
        assert writer.reserve_error is None
        assert writer.reserve_path.exists() == bool(reserve_kb)
        for topic in TOPICS:
            writer.add_topic(topic.name, topic.type, [bag.QosOffer()])
        written = fill(writer, 2000)   # ~3 MB of CDR: far more than the disk
        writer.close()                 # a failed bag: nothing more, no exception
        failure = writer.failure
        assert failure is not None and failure.errno == errno.ENOSPC
        assert not writer.reserve_path.exists()
        free = os.statvfs(disk)
        assert free.f_bavail * free.f_frsize >= reserve_kb * 1024
        assert (disk / 'flight.mcap').stat().st_size == failure.bytes_kept
        with pytest.warns(bag.BagWarning, match='truncated'):
            recording = bag.read_bag(disk / 'flight.mcap')
        kept = written[:len(recording.messages)]
        assert recording.messages and recording.bad_chunks == 0
        assert sorted((m.topic, m.log_time_ns, m.data) for m in recording) == \
            sorted((w.topic, w.stamp_ns, w.data) for w in kept)
        assert max(m.log_time_ns for m in recording) == failure.until_ns
        assert failure.last_ns == {t.name: max(m.log_time_ns for m in recording if m.topic == t.name)
                                   for t in TOPICS}
        assert recording.counts() == {**dict.fromkeys(recording.topics, 0), **failure.counts}
        assert dict(writer.counts) == failure.counts


def test_a_full_disk_at_the_start_keeps_nothing_and_raises_nothing():
    writer = bag.BagWriter('/dev/full')
    writer.add_topic(bus.CLOCK.name, bus.CLOCK.type, [bag.QosOffer()])
    writer.write(bus.CLOCK.name, 0, synthetic_cdr(bus.CLOCK, 0)[0])
    writer.close()
    assert writer.failure is not None and writer.failure.errno == errno.ENOSPC
    assert (writer.failure.bytes_kept, writer.failure.until_ns, writer.failure.counts,
            writer.failure.last_ns) == (0, None, {}, {})
