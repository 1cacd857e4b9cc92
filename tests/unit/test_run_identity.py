"""Run identity on the bus (bus.RUN_ID_FIELD): samples carry their run's id in
header.frame_id, a codec tells its own run's samples from another's, and the recorder's
Recording records only its own run's (its /clock matched to its own /vehicle/state)."""
from __future__ import annotations

from collections import Counter

from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ivhm_bag import bag
from ivhm_bag.recorder_node import Recording
from ivhm_common import bus
from ivhm_common.bus_msgs import JointStateCdr, clock_cdr, joint_state, run_id_of

OWN, OTHER = 'run-own', 'run-other-longer-id'
STATE = bus.VEHICLE_STATE.channels


def test_encoded_samples_carry_the_run_id_in_frame_id():
    cdr = JointStateCdr(STATE, OWN).encode(1_500_000_000, range(len(STATE)))
    msg = deserialize_message(cdr, JointState)
    assert msg.header.frame_id == OWN and list(msg.position) == list(range(len(STATE)))
    assert run_id_of(cdr) == OWN
    assert bus.new_run_id() != bus.new_run_id()


def test_a_codec_tells_its_runs_samples_from_anothers():
    own, other = JointStateCdr(STATE, OWN), JointStateCdr(STATE, OTHER)
    values = [0.5] * len(STATE)
    assert own.is_own(own.encode(0, values)) and not own.is_own(other.encode(0, values))
    # A sample of another layout (serialized by rclpy) is judged by its frame_id as well.
    assert own.is_own(serialize_message(joint_state(0.1, STATE, values, OWN)))
    assert not own.is_own(serialize_message(joint_state(0.1, STATE, values, '')))
    assert not JointStateCdr(STATE).is_own(own.encode(0, values))


def test_the_recorder_records_only_its_own_run(tmp_path):
    writer = bag.BagWriter(tmp_path / 'flight.mcap')
    for topic in bus.ALL_TOPICS:
        writer.add_topic(topic.name, topic.type, [bag.QosOffer()])
    recording = Recording(writer, tuple(t.name for t in bus.ALL_TOPICS), OWN)
    own, other = JointStateCdr(STATE, OWN), JointStateCdr(STATE, OTHER)
    values = [1.0] * len(STATE)
    for k in range(10):   # own stamps 0..0.9 s; the other run's 0..1.4 s
        t_ns = k * 100_000_000
        if k % 2:    # /clock before its state, or after it
            recording.add(bus.CLOCK.name, clock_cdr(t_ns))
            recording.add(bus.VEHICLE_STATE.name, own.encode(t_ns, values))
        else:
            recording.add(bus.VEHICLE_STATE.name, own.encode(t_ns, values))
            recording.add(bus.CLOCK.name, clock_cdr(t_ns))
    for k in range(15):
        t_ns = k * 100_000_000
        recording.add(bus.CLOCK.name, clock_cdr(t_ns))
        recording.add(bus.VEHICLE_STATE.name, other.encode(t_ns, values))
    recording.close()
    counts = recording.counts()
    assert counts[bus.VEHICLE_STATE.name] == {'received': 10, 'recorded': 10, 'foreign': 15}
    assert counts[bus.CLOCK.name] == {'received': 10, 'recorded': 10, 'foreign': 15}
    recorded = bag.read_bag(tmp_path / 'flight.mcap')
    assert Counter(m.topic for m in recorded) == {bus.VEHICLE_STATE.name: 10, bus.CLOCK.name: 10}
    assert {m.log_time_ns for m in recorded if m.topic == bus.CLOCK.name} == {
        k * 100_000_000 for k in range(10)}
    assert {run_id_of(m.data) for m in recorded if m.topic == bus.VEHICLE_STATE.name} == {OWN}


def test_an_update_not_whole_in_a_damaged_bag_is_left_out():
    """A bag cut between an update's messages: the update whose /ivhm/fault_update was
    lost is not made up (the report once failed on its missing fields)."""
    from pathlib import Path
    from ascent_sim.scenario import Scenario
    from ivhm_cli.results.summary import updates_from_bag
    levels = dict.fromkeys(bus.FAULTS, 'OK')
    facts = bus.encode_fault_update((0.0, 25.0), 250, 10.0, 20.0, 1.0,
                                    dict.fromkeys(bus.FAULTS, True), {}, levels,
                                    dict.fromkeys(bus.FAULTS, 0.1))
    messages = []
    for t_s, topics in ((25.0, (bus.FAULT_ESTIMATE, bus.FAULT_SIGMA, bus.FAULT_UPDATE)),
                        (35.0, (bus.FAULT_ESTIMATE, bus.FAULT_SIGMA))):
        for topic in topics:
            values = facts if topic is bus.FAULT_UPDATE else [1.0] * len(bus.FAULTS)
            msg = joint_state(t_s, topic.channels, values, OWN)
            messages.append(bag.BagMessage(topic.name, topic.type, int(t_s * 1e9),
                                           serialize_message(msg)))
    recording = bag.Bag(path=Path('cut.mcap'), messages=messages, topics={})
    updates = updates_from_bag(recording, Scenario(name='cut'))
    assert [u['t'] for u in updates] == [25.0]
    assert updates[0]['observable'] == dict.fromkeys(bus.FAULTS, True)
