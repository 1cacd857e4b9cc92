"""Integration: the recorder node, a real process, records what an rclpy publisher sends."""
from __future__ import annotations

import json
from functools import partial

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

from ivhm_bag import bag
from ivhm_bag.bag import counts_path
from ivhm_common import bus, bus_msgs

SAMPLES = 300
TOPICS = (bus.VEHICLE_STATE, bus.GIMBAL_SERVO)


def sample_values(topic: bus.Topic, k: int) -> list[float]:
    """Distinct values per topic, sample and channel, so that a mix-up cannot pass."""
    offset = 1000.0 * TOPICS.index(topic)
    return [offset + k + 0.01 * c for c in range(len(topic.channels))]


def test_recorder_records_every_sample_at_its_stamp(ros, node_process, tmp_path):
    output = tmp_path / 'flight.mcap'
    recorder = node_process('ivhm_bag.recorder_node', output=str(output), status_period_s=0.2)
    node = ros.node('recorder_test')

    matched = dict.fromkeys((t.name for t in TOPICS), 0)

    def on_matched(name: str, info: QoSPublisherMatchedInfo) -> None:
        matched[name] = info.current_count

    publishers = {
        t.name: node.create_publisher(
            JointState, t.name, bus_msgs.qos_for(t),
            event_callbacks=PublisherEventCallbacks(matched=partial(on_matched, t.name)))
        for t in TOPICS}
    reported: dict[str, int] = {}

    def on_status(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == bus.NODE_NAMES['recorder']:
                reported.update({kv.key: int(kv.value) for kv in status.values})

    node.create_subscription(DiagnosticArray, bus.DIAGNOSTICS.name, on_status,
                             bus_msgs.qos_for(bus.DIAGNOSTICS))
    # Volatile topics: publish only once the DDS readers of the recorder are matched.
    ros.spin_until(lambda: all(matched.values()), 'matched recorder subscriptions',
                   watch=[recorder])

    for k in range(SAMPLES):
        for topic in TOPICS:
            publishers[topic.name].publish(
                bus_msgs.joint_state((k + 1) / 10, topic.channels, sample_values(topic, k)))
    ros.spin_until(lambda: all(reported.get(t.name) == SAMPLES for t in TOPICS),
                   f'recorder status with {SAMPLES} samples per topic', watch=[recorder])
    assert recorder.stop() == 'SIGINT'
    assert recorder.returncode == 0

    recording = bag.read_bag(output, strict=True)
    assert recording.topics == {t.name: t.type for t in bus.ALL_TOPICS}
    for topic in TOPICS:
        messages = [m for m in recording if m.topic == topic.name]
        assert [m.log_time_ns for m in messages] == [
            (k + 1) * 100_000_000 for k in range(SAMPLES)]
        decoded = [deserialize_message(m.data, JointState) for m in messages]
        assert [list(d.name) for d in decoded] == [list(topic.channels)] * SAMPLES
        assert [list(d.position) for d in decoded] == [
            sample_values(topic, k) for k in range(SAMPLES)]

    # The wire CDR of rclpy publishers is what third-party readers expect.
    with AnyReader([output]) as reader:
        connections = [c for c in reader.connections if c.topic in publishers]
        positions = {c.topic: [] for c in connections}
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            positions[connection.topic].append(msg.position.tolist())
    assert positions == {t.name: [sample_values(t, k) for k in range(SAMPLES)] for t in TOPICS}

    counts = json.loads(counts_path(output).read_text(encoding='utf-8'))
    assert set(counts) == {t.name for t in bus.ALL_TOPICS}
    for topic in TOPICS:
        assert counts[topic.name] == {'received': SAMPLES, 'recorded': SAMPLES, 'foreign': 0}
    assert counts[bus.CLOCK.name] == {'received': 0, 'recorded': 0, 'foreign': 0}
    # The recorder also records its own status; the side file agrees with the bag.
    assert {t: c['recorded'] for t, c in counts.items()} == recording.counts()
