"""The recorder killed with SIGKILL mid-flight: the bag it leaves is readable, by
``ivhm_bag.bag.read_bag`` and by the third-party ``mcap`` reader, up to at most the chunk
policy's loss (LOSS_BOUND_S) of publication time before the kill; a chunk damaged
afterwards is reported, never consumed. The bus is published from the test at real time.
"""
from __future__ import annotations

import os
import signal
import struct
import time
import warnings
from collections import Counter
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ivhm_bag import bag
from ivhm_bag.recorder_node import CHUNK_CHECK_PERIOD_S
from ivhm_common import bus, bus_msgs
from helpers import RosSession, remove_zombie_shm, shm_files_of
from ivhm_cli.flight import processes

TOPICS = (bus.CLOCK, bus.VEHICLE_STATE, bus.VEHICLE_ACCEL, bus.GIMBAL_SERVO)
JOINT_TOPICS = TOPICS[1:]
#: Samples published before the kill (4 s of wall time at 10 Hz), and after it.
KILL_AFTER = 40
AFTER_KILL = 5
T = bus.SAMPLE_INTERVAL_S
NS = 1_000_000_000
#: What the chunk policy may lose, in publication time (s): the chunk in progress holds at
#: most CHUNK_SPAN_S + one interval of stamps (the sample past the span closes it) or
#: CHUNK_AGE_S + CHUNK_CHECK_PERIOD_S of wall time (= of stamps at real time), whichever
#: comes first; plus 0.3 s for samples still on their way to the recorder on a busy machine.
POLICY_S = min(bag.CHUNK_SPAN_S + T, bag.CHUNK_AGE_S + CHUNK_CHECK_PERIOD_S)
LOSS_BOUND_S = POLICY_S + 0.3


def values(topic: bus.Topic, k: int) -> list[float]:
    """Distinct values per topic, sample and channel."""
    return [1000.0 * JOINT_TOPICS.index(topic) + k + 0.01 * c for c in range(len(topic.channels))]


def stamp_ns(k: int) -> int:
    return bus_msgs.time_to_ns(bus_msgs.stamp_to_time(k * T))


# ----------------------------------------------------------------------------- bag walk
def chunk_offsets(path: Path) -> list[int]:
    """File offsets of the complete chunk records of an MCAP file, by walking its records
    (a killed writer's file has no summary to take them from)."""
    data = path.read_bytes()
    offsets, at = [], 8   # after the magic
    while at + 9 <= len(data):
        opcode, length = data[at], struct.unpack_from('<Q', data, at + 1)[0]
        if at + 9 + length > len(data):
            break
        if opcode == 0x06:
            offsets.append(at)
        at += 9 + length
    return offsets


def chunk_message_keys(path: Path, offset: int) -> Counter:
    """Log times (ns) of the messages of the chunk at ``offset``, counted."""
    with path.open('rb') as file:
        file.seek(offset + 9)
        chunk = Chunk.read(ReadDataStream(file))
    return Counter(r.log_time for r in breakup_chunk(chunk, validate_crc=True)
                   if isinstance(r, Message))


def mcap_reader_messages(path: Path) -> tuple[list[tuple[str, int, bytes]], Exception | None]:
    """What the ``mcap`` library's streaming reader yields (with CRC checks) before it stops,
    and the error it stops with (None if it read to the end). mcap's Python reader has no
    recovery mode: reading on after its error is what a user can do."""
    read, error = [], None
    with path.open('rb') as file:
        try:
            for _, channel, message in NonSeekingReader(file, validate_crcs=True).iter_messages(
                    log_time_order=False):
                read.append((channel.topic, message.log_time, bytes(message.data)))
        except (McapError, ValueError) as err:
            error = err
    return read, error


# ----------------------------------------------------------------------------- the flight
@pytest.fixture
def killed_bag(ros_domain, tmp_path):
    """Record the bus at 10 Hz, SIGKILL the recorder after KILL_AFTER samples; returns the
    bag, the stamps published before the kill, the recorder's /dev/shm files and those of
    them left after the cleanup.

    The test's own rclpy context is its own here (not the ``ros`` fixture), so that it can
    be shut down before the cleanup: a live participant that talked to the recorder still
    holds the recorder's segment open. A SIGKILLed Fast DDS process leaves its segment,
    port files and their ``_el`` locks in /dev/shm: the files the recorder had open are read
    from /proc/PID/maps and /proc/PID/fd before the kill, and those whose lock nobody holds
    are removed after it (``fastdds shm clean``, but only the killed process's files, so
    that nothing of a concurrent test is touched)."""
    output = tmp_path / 'flight.mcap'
    recorder = processes.start_node('ivhm_bag.recorder_node', domain_id=ros_domain,
                                    log_dir=tmp_path / 'logs',
                                    params={'output': str(output), 'use_sim_time': True})
    session = RosSession(ros_domain)
    shm: set[Path] = set()
    try:
        node = session.node('recorder_kill_test')
        clock = node.create_publisher(Clock, bus.CLOCK.name, bus_msgs.qos_for(bus.CLOCK))
        publishers = {t.name: node.create_publisher(JointState, t.name, bus_msgs.qos_for(t))
                      for t in JOINT_TOPICS}
        every = [clock, *publishers.values()]
        session.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in every),
                           'the recorder subscriptions', watch=[recorder])

        def publish(k: int) -> None:
            clock.publish(Clock(clock=bus_msgs.stamp_to_time(k * T)))
            for topic in JOINT_TOPICS:
                publishers[topic.name].publish(
                    bus_msgs.joint_state(k * T, topic.channels, values(topic, k)))

        def spin_to(t_s: float) -> None:
            while time.monotonic() < t_s:
                session.executor.spin_once(timeout_sec=max(0.0, t_s - time.monotonic()))

        start = time.monotonic()
        for k in range(1, KILL_AFTER + AFTER_KILL + 1):
            spin_to(start + k * T)
            publish(k)
            if k == KILL_AFTER:
                spin_to(start + (k + 0.5) * T)   # mid-stream: between two samples
                assert recorder.returncode is None, recorder.log_tail()
                shm = shm_files_of(recorder.popen.pid)
                os.killpg(recorder.popen.pid, signal.SIGKILL)
                recorder.popen.wait()
    finally:
        session.shutdown()
        if recorder.returncode is None:
            recorder.stop()
    left = remove_zombie_shm(shm)
    return output, [stamp_ns(k) for k in range(1, KILL_AFTER + 1)], shm, left


def test_killed_recorder_leaves_a_readable_prefix(killed_bag, record_property):
    output, published, shm, left = killed_bag
    with pytest.warns(bag.BagWarning, match='truncated'):
        recording = bag.read_bag(output)
    assert recording.truncated and recording.bad_chunks == 0
    with pytest.raises(bag.BagError, match='truncated'):
        bag.read_bag(output, strict=True)

    # Per topic: exactly the first n samples, in order, with their values.
    last_readable = {}
    for topic in TOPICS:
        messages = [m for m in recording if m.topic == topic.name]
        stamps = [m.log_time_ns for m in messages]
        assert stamps == published[:len(stamps)], topic.name
        assert messages, f'nothing of {topic.name} survived the kill'
        if topic is not bus.CLOCK:
            decoded = [deserialize_message(m.data, JointState) for m in messages]
            assert [list(d.position) for d in decoded] == [
                values(topic, k) for k in range(1, len(decoded) + 1)]
        last_readable[topic.name] = stamps[-1]
    # The topics are cut within one sample of each other (a prefix of the publication).
    assert max(last_readable.values()) - min(last_readable.values()) <= stamp_ns(1)

    lost_s = (published[-1] - min(last_readable.values())) / NS
    record_property('lost_publication_s', lost_s)
    record_property('readable_samples', f'{len(recording.messages)} messages')
    print(f'\nkilled after {KILL_AFTER} samples ({published[-1] / NS:.1f} s): readable up to '
          f'{min(last_readable.values()) / NS:.1f} s, {lost_s:.1f} s of publication lost, '
          f'{recording.chunks} complete chunks; policy bound {POLICY_S:.1f} s')
    assert lost_s <= LOSS_BOUND_S

    # The mcap library's own reader (CRC checks on) gets the same messages, then stops at
    # the truncation.
    read, error = mcap_reader_messages(output)
    assert error is not None
    assert sorted(read) == sorted((m.topic, m.log_time_ns, m.data) for m in recording)

    # The killed recorder's shared memory: its own segment (and lock) removed; port files
    # are left only while another live participant on the machine holds their lock.
    assert any(f.name.endswith('_el') for f in shm), shm
    assert not [f for f in left if 'port' not in f.name], left


def test_corrupted_chunk_of_a_killed_bag_is_reported_not_consumed(killed_bag, tmp_path):
    output, _, _, _ = killed_bag
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bag.BagWarning)
        intact = bag.read_bag(output)
    offsets = chunk_offsets(output)
    assert len(offsets) == intact.chunks >= 3
    # Flip one byte in the middle of the second chunk's compressed records.
    damaged_at = offsets[1]
    lost = chunk_message_keys(output, damaged_at)
    data = bytearray(output.read_bytes())
    with output.open('rb') as file:
        file.seek(damaged_at + 9)
        chunk = Chunk.read(ReadDataStream(file))
    records_at = damaged_at + 9 + 24 + 4 + 4 + len(chunk.compression) + 8
    data[records_at + len(chunk.data) // 2] ^= 0x5A
    damaged = tmp_path / 'damaged.mcap'
    damaged.write_bytes(bytes(data))

    with pytest.warns(bag.BagWarning, match=f'chunk 2 at byte {damaged_at} .* skipped'):
        recording = bag.read_bag(damaged)
    assert recording.bad_chunks == 1 and recording.truncated
    assert any(f'at byte {damaged_at}' in p for p in recording.problems)
    # None of the damaged chunk's messages, every other one.
    assert Counter(m.log_time_ns for m in recording) == \
        Counter(m.log_time_ns for m in intact) - lost
    assert len(recording.messages) == len(intact.messages) - lost.total()
    with pytest.raises(bag.BagError, match=f'chunk 2 at byte {damaged_at}'):
        bag.read_bag(damaged, strict=True)

    # The mcap library's reader, CRC checks on, stops at the damaged chunk too.
    read, error = mcap_reader_messages(damaged)
    assert error is not None
    first_chunk = chunk_message_keys(output, offsets[0])
    assert Counter(t for _, t, _ in read) == first_chunk
