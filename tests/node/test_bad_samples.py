"""Bad samples on the bus (NaN and Inf values, a missing and a misspelled channel, duplicate
and out-of-order stamps, a gap), injected from a test publisher into the health nodes and
the central node running as real processes: each node drops and counts each one (WARN on
/diagnostics), never publishes NaN or Inf, and publishes exactly the cores' outputs for
the good samples that follow. What a gap does per node: docs/data_path.md.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState

from helpers import ROOT
from ascent_sim.scenario import load_scenario
from ascent_sim.simulator import simulate
from gimbal_hm.residual import gimbal_residuals
from gnc_hm.predictor import residual_signature_curvature
from ivhm_common import bus
from ivhm_common.bus_msgs import joint_state, qos_for, stamp_to_time, time_to_ns
from propulsion_hm.thrust_model import thrust_and_sensitivity

PAPER = ROOT / 'scenarios' / 'paper.yaml'
T = bus.SAMPLE_INTERVAL_S


@pytest.fixture(scope='module')
def flight():
    """3 s of the paper flight: real bus values for the health nodes."""
    return simulate(load_scenario(PAPER), duration_s=3.0)


def ns(k: int) -> int:
    """Stamp (ns) of sample k, as the nodes see it."""
    return time_to_ns(stamp_to_time(k * T))


def msg(k: int, channels, values) -> JointState:
    return joint_state(k * T, channels, values)


def with_value(channels, values, channel: str, value: float):
    """The sample with one channel's value replaced (NaN, Inf)."""
    values = list(values)
    values[list(channels).index(channel)] = value
    return msg_args(channels, values)


def msg_args(channels, values):
    return list(channels), list(values)


def missing(channels, values, channel: str):
    """The sample without one channel."""
    i = list(channels).index(channel)
    return list(channels[:i]) + list(channels[i + 1:]), list(values[:i]) + list(values[i + 1:])


def misspelled(channels, values, channel: str):
    """The sample with one channel name misspelled (its last letter dropped)."""
    return [c[:-1] if c == channel else c for c in channels], list(values)


def bad(k: int, named_values) -> JointState:
    names, values = named_values
    out = JointState(name=names, position=[float(v) for v in values])
    out.header.stamp = stamp_to_time(k * T)
    return out


class Harness:
    """The test node: publishers to the node under test, its outputs and its /diagnostics.

    Each bad sample goes out before the good sample of the same stamp on the same topic (a
    bad sample's stamp is not taken); a late sample is sent only once the node's outputs
    show that it has released a later stamp, so that the count does not depend on how the
    node's executor interleaves its input topics."""

    def __init__(self, ros, process, inputs, outputs):
        self.ros, self.process = ros, process
        self.node = ros.node('bad_samples_test')
        self.pubs = {t.name: self.node.create_publisher(JointState, t.name, qos_for(t))
                     for t in inputs}
        self.received = {t.name: [] for t in outputs}
        subs = [self.node.create_subscription(JointState, t.name, self.received[t.name].append,
                                              qos_for(t)) for t in outputs]
        self.statuses: dict[str, DiagnosticStatus] = {}
        self.history: list[DiagnosticStatus] = []
        subs.append(self.node.create_subscription(
            DiagnosticArray, bus.DIAGNOSTICS.name, self._on_diagnostics,
            qos_for(bus.DIAGNOSTICS)))
        self.sent = dict.fromkeys(self.pubs, 0)
        ros.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in self.pubs.values())
                       and all(s.get_publisher_count() >= 1 for s in subs),
                       'the node under test matched', watch=[process])

    def _on_diagnostics(self, array: DiagnosticArray) -> None:
        for status in array.status:
            self.statuses[status.name] = status
            self.history.append(status)

    def values(self, name: str) -> dict[str, str]:
        status = self.statuses.get(name)
        return {kv.key: kv.value for kv in status.values} if status else {}

    def send(self, topic: bus.Topic, message: JointState) -> None:
        self.pubs[topic.name].publish(message)
        self.sent[topic.name] += 1
        self.ros.executor.spin_once(timeout_sec=0)

    def wait_outputs(self, topic: bus.Topic, count: int) -> None:
        self.ros.spin_until(lambda: len(self.received[topic.name]) >= count,
                            f'{count} messages on {topic.name}', watch=[self.process])

    def wait_status(self, name: str, expected: dict[str, str]) -> dict[str, str]:
        """Spin until the node's status shows ``expected`` (all its counts caught up)."""
        self.ros.spin_until(
            lambda: all(self.values(name).get(k) == v for k, v in expected.items()),
            f'{name} status {expected}', watch=[self.process])
        return self.values(name)


def stamps(messages) -> list[int]:
    return [time_to_ns(m.header.stamp) for m in messages]


def assert_finite(harness: Harness) -> None:
    for name, messages in harness.received.items():
        assert all(all(math.isfinite(v) for v in m.position) for m in messages), name


# ----------------------------------------------------------------------------- propulsion
def test_propulsion_node_drops_and_counts_bad_samples(node_process, ros, flight):
    process = node_process('propulsion_hm.propulsion_node')
    h = Harness(ros, process, [bus.VEHICLE_STATE], [bus.PROPULSION_THRUST])
    channels = bus.STATE_CHANNELS
    state = lambda k: flight.state[k]   # noqa: E731
    topic = bus.VEHICLE_STATE
    for k in range(5):
        h.send(topic, msg(k, channels, state(k)))
    for sample in (with_value(channels, state(5), 'altitude', math.nan),
                   with_value(channels, state(5), 'velocity', math.inf),
                   missing(channels, state(5), 'pitch'),
                   misspelled(channels, state(5), 'altitude')):
        h.send(topic, bad(5, sample))
    h.send(topic, msg(5, channels, state(5)))
    h.send(topic, msg(5, channels, state(5)))          # duplicate stamp
    h.send(topic, msg(2, channels, state(2)))          # out of order
    good = list(range(6)) + list(range(11, 20))        # gap: 6 .. 10 never sent
    for k in good[6:]:
        h.send(topic, msg(k, channels, state(k)))

    name = bus.NODE_NAMES['propulsion_hm']
    counts = h.wait_status(name, {'received': '21', 'published': '15'})
    h.wait_outputs(bus.PROPULSION_THRUST, 15)
    assert h.statuses[name].level == DiagnosticStatus.WARN
    assert {k: counts[k] for k in ('dropped_bad_samples', 'duplicate_stamps',
                                   'out_of_order_stamps')} == \
        {'dropped_bad_samples': '4', 'duplicate_stamps': '1', 'out_of_order_stamps': '1'}
    out = h.received[bus.PROPULSION_THRUST.name]
    assert stamps(out) == [ns(k) for k in good]
    assert_finite(h)
    np.testing.assert_array_equal(
        [m.position for m in out],
        [thrust_and_sensitivity(flight.state[k][1], ns(k) / 1e9) for k in good])


# ----------------------------------------------------------------------------- GN&C
def test_gnc_node_drops_and_counts_bad_samples_and_incomplete_stamps(node_process, ros, flight):
    process = node_process('gnc_hm.gnc_node')
    h = Harness(ros, process,
                [bus.VEHICLE_STATE, bus.VEHICLE_ACCEL, bus.GIMBAL_SERVO, bus.PROPULSION_THRUST],
                [bus.GNC_RESIDUAL, bus.GNC_SIGNATURE])
    thrust = [thrust_and_sensitivity(flight.state[k][1], ns(k) / 1e9) for k in range(30)]
    data = {bus.VEHICLE_STATE: flight.state, bus.VEHICLE_ACCEL: flight.accel,
            bus.GIMBAL_SERVO: flight.servo, bus.PROPULSION_THRUST: thrust}
    bad_before = {  # sample k: (topic, bad version of its sample k)
        3: (bus.VEHICLE_STATE, lambda c, v: with_value(c, v, 'pitch', math.nan)),
        4: (bus.VEHICLE_ACCEL, lambda c, v: with_value(c, v, 'body_accel', -math.inf)),
        5: (bus.GIMBAL_SERVO, lambda c, v: missing(c, v, 'actuator_position')),
        6: (bus.PROPULSION_THRUST, lambda c, v: misspelled(c, v, 'thrust/thrust_loss')),
    }

    def send_stamp(k: int, skip: tuple[bus.Topic, ...] = ()) -> None:
        for topic, values in data.items():
            if topic in skip:
                continue
            if k in bad_before and bad_before[k][0] is topic:
                h.send(topic, bad(k, bad_before[k][1](topic.channels, values[k])))
            h.send(topic, msg(k, topic.channels, values[k]))
            if k == 7 and topic is bus.VEHICLE_STATE:
                h.send(topic, msg(k, topic.channels, values[k]))   # duplicate stamp

    for k in range(10):
        send_stamp(k)
    h.wait_outputs(bus.GNC_RESIDUAL, 10)               # stamps up to 9 released
    h.send(bus.VEHICLE_ACCEL, msg(2, bus.ACCEL_CHANNELS, flight.accel[2]))   # out of order
    send_stamp(10)
    for k in range(11, 16):                            # gap in /vehicle/accel only
        send_stamp(k, skip=(bus.VEHICLE_ACCEL,))
    for k in range(16, 25):
        send_stamp(k)
    good = list(range(11)) + list(range(16, 25))

    name = bus.NODE_NAMES['gnc_hm']
    counts = h.wait_status(name, {
        'received/vehicle/state': '27', 'received/vehicle/accel': '22',
        'received/gimbal/servo': '26', 'received/propulsion/thrust': '26',
        'published': str(len(good))})
    h.wait_outputs(bus.GNC_SIGNATURE, len(good))
    assert h.statuses[name].level == DiagnosticStatus.WARN
    assert {k: counts[k] for k in ('dropped_bad_samples', 'duplicate_stamps',
                                   'out_of_order_stamps', 'incomplete_stamps',
                                   'pending_stamps')} == {
        'dropped_bad_samples': '4', 'duplicate_stamps': '1', 'out_of_order_stamps': '1',
        'incomplete_stamps': '5', 'pending_stamps': '0'}
    assert_finite(h)
    expected = [residual_signature_curvature(ns(k) / 1e9, flight.state[k], flight.accel[k],
                                             flight.servo[k][0], *thrust[k]) for k in good]
    for topic, values in ((bus.GNC_RESIDUAL, [r for r, *_ in expected]),
                          (bus.GNC_SIGNATURE, [bus.encode_curved_signature(*sample[1:], 1.0)
                                               for sample in expected])):
        out = h.received[topic.name]
        assert stamps(out) == [ns(k) for k in good], topic.name
        np.testing.assert_array_equal([m.position for m in out], values, err_msg=topic.name)


# ----------------------------------------------------------------------------- gimbal
def test_gimbal_node_drops_misnamed_channels_and_restarts_after_a_gap(node_process, ros, flight):
    """NaN/Inf, repeated and late stamps and the overflow are in test_gimbal_node; here the
    missing and misspelled channels, with a 3-sample gap, on real servo samples."""
    process = node_process('gimbal_hm.gimbal_node')
    h = Harness(ros, process, [bus.GIMBAL_SERVO], [bus.GIMBAL_RESIDUAL, bus.GIMBAL_SIGNATURE])
    topic, channels, servo = bus.GIMBAL_SERVO, bus.SERVO_CHANNELS, flight.servo
    for k in range(10):
        h.send(topic, msg(k, channels, servo[k]))
    for sample in (missing(channels, servo[10], 'servo_command'),
                   misspelled(channels, servo[10], 'servo_command'),
                   with_value(channels, servo[10], 'actuator_position', math.nan)):
        h.send(topic, bad(10, sample))
    h.send(topic, msg(10, channels, servo[10]))
    h.send(topic, msg(10, channels, servo[10]))        # duplicate stamp
    h.send(topic, msg(4, channels, servo[4]))          # out of order
    for k in range(14, 23):                            # gap: 11 .. 13 never sent
        h.send(topic, msg(k, channels, servo[k]))
    # Residuals from the second sample of each stretch: 1 .. 10, then 15 .. 22.
    segments = (range(0, 11), range(14, 23))
    good = [k for segment in segments for k in list(segment)[1:]]

    name = bus.NODE_NAMES['gimbal_hm']
    counts = h.wait_status(name, {'received': '25', 'published': str(len(good))})
    h.wait_outputs(bus.GIMBAL_SIGNATURE, len(good))
    assert h.statuses[name].level == DiagnosticStatus.WARN
    assert {k: counts[k] for k in ('dropped_bad_samples', 'duplicate_stamps',
                                   'out_of_order_stamps', 'filter_restarts_after_gap')} == {
        'dropped_bad_samples': '3', 'duplicate_stamps': '1', 'out_of_order_stamps': '1',
        'filter_restarts_after_gap': '1'}
    assert_finite(h)
    expected = [gimbal_residuals(servo[list(s), 0], servo[list(s), 1]) for s in segments]
    for topic_out, values in (
            (bus.GIMBAL_RESIDUAL, np.concatenate([r for r, _ in expected])[:, None]),
            (bus.GIMBAL_SIGNATURE, np.vstack([s for _, s in expected]))):
        out = h.received[topic_out.name]
        assert stamps(out) == [ns(k) for k in good], topic_out.name
        np.testing.assert_array_equal([m.position for m in out], values)


# ----------------------------------------------------------------------------- central
F_TRUE = np.array([1.0, 4.0, 25.0, 0.5])
CENTRAL = bus.NODE_NAMES['central_ivhm']
CENTRAL_INPUTS = (bus.GNC_RESIDUAL, bus.GNC_SIGNATURE, bus.GIMBAL_RESIDUAL, bus.GIMBAL_SIGNATURE)


def central_sample(k: int) -> dict[bus.Topic, np.ndarray]:
    """Synthetic inputs of stamp k: a random signature block s, residual r = -s f_true."""
    scale = np.array([bus.RESIDUAL_SCALE[c] for c in bus.RESIDUAL_CHANNELS])
    s = np.random.default_rng(k).normal(size=(4, 4)) * scale[:, None]
    r = -s @ F_TRUE
    linear = bus.encode_curved_signature(s[:3], np.zeros((3, 4, 4)),
                                         np.zeros((3, len(bus.SENSED_OFFSETS))), 1.0)
    return {bus.GNC_RESIDUAL: r[:3], bus.GNC_SIGNATURE: np.array(linear),
            bus.GIMBAL_RESIDUAL: r[3:], bus.GIMBAL_SIGNATURE: s[3]}


def test_central_node_drops_bad_inputs_and_a_gap_widens_the_window(node_process, ros):
    """Window of 10 samples, an update every 1 s of stamps (1, 2, 3, 4 s)."""
    # Stale detection is not what this test is about (test_central_node covers it): the gap
    # 2.0 -> 2.6 s is more than the default 0.5 s stale_timeout_s of vehicle time, so only
    # the wall criterion (STALE needs both) keeps the inputs from STALE, and that must not
    # depend on how soon after 2.0 s the gap's stamps reach the node: a wall time of 60 s,
    # which no run of this test comes near.
    process = node_process('central_ivhm.central_node', window_samples=10, update_period_s=1.0,
                           residual_noise_fraction=1e-6,
                           model_error_fraction=[5e-4, 1e-2, 5e-3, 1e-5], stale_wall_s=60.0)
    h = Harness(ros, process, CENTRAL_INPUTS,
                [bus.FAULT_ESTIMATE, bus.FAULT_SIGMA, bus.FAULT_UPDATE])
    bad_before = {
        5: (bus.GNC_RESIDUAL, lambda c, v: with_value(c, v, 'velocity_rate', math.nan)),
        6: (bus.GIMBAL_SIGNATURE,
            lambda c, v: with_value(c, v, 'servo_rate/drag_increase', math.inf)),
        7: (bus.GNC_SIGNATURE, lambda c, v: missing(c, v, 'body_accel/thrust_loss')),
        8: (bus.GIMBAL_RESIDUAL, lambda c, v: misspelled(c, v, 'servo_rate')),
    }

    def send_stamp(k: int) -> None:
        for topic, values in central_sample(k).items():
            if k in bad_before and bad_before[k][0] is topic:
                h.send(topic, bad(k, bad_before[k][1](topic.channels, values)))
            h.send(topic, msg(k, topic.channels, values))
            if k == 9 and topic is bus.GNC_RESIDUAL:
                h.send(topic, msg(k, topic.channels, values))      # duplicate stamp

    for k in range(1, 21):
        send_stamp(k)
    h.wait_outputs(bus.FAULT_ESTIMATE, 2)              # the update at 2.0 s: 20 released
    # Out of order, 1.7 s older than the newest input: dropped, and it does not set its
    # input's last stamp back (that would report the input STALE in a flight): the input's
    # status, once it counts the late sample (the steady-clock tick), keeps 2.0 s.
    late = central_sample(3)[bus.GNC_SIGNATURE]
    h.send(bus.GNC_SIGNATURE, msg(3, bus.GNC_SIGNATURE.channels, late))
    signature_input = f'{CENTRAL}/input{bus.GNC_SIGNATURE.name}'
    h.wait_status(signature_input, {'received': str(h.sent[bus.GNC_SIGNATURE.name])})
    assert h.values(signature_input)['last_stamp'] == str(ns(20) / 1e9)
    for k in range(26, 41):                            # gap: 2.1 .. 2.5 s, every input
        send_stamp(k)

    sent = sum(h.sent.values())
    assert sent == 4 * 35 + 4 + 1 + 1
    counts = h.wait_status(CENTRAL, {'received': str(sent), 'updates': '4'})
    h.wait_outputs(bus.FAULT_SIGMA, 4)
    h.wait_outputs(bus.FAULT_UPDATE, 4)
    assert h.statuses[CENTRAL].level == DiagnosticStatus.WARN
    assert {k: counts[k] for k in ('dropped_bad_samples', 'duplicates', 'out_of_order',
                                   'incomplete_stamps')} == {
        'dropped_bad_samples': '4', 'duplicates': '1', 'out_of_order': '1',
        'incomplete_stamps': '0'}
    for topic in CENTRAL_INPUTS:   # every input counted its own bad sample, none is stale
        h.wait_status(f'{CENTRAL}/input{topic.name}',
                      {'received': str(h.sent[topic.name]), 'dropped_bad_samples': '1'})
        assert h.statuses[f'{CENTRAL}/input{topic.name}'].level == DiagnosticStatus.OK
    assert_finite(h)
    estimates = h.received[bus.FAULT_ESTIMATE.name]
    assert stamps(estimates) == [ns(10), ns(20), ns(30), ns(40)]
    np.testing.assert_allclose([m.position for m in estimates], [F_TRUE] * 4, atol=1e-6)
    assert not [st.name for st in h.history if st.level == DiagnosticStatus.STALE]
    # The gap: the 3.0 s window is the 10 most recent stamps, 1.6 .. 3.0 s, where it would
    # be 2.1 .. 3.0 s without the gap.
    windows = [bus.decode_fault_update(dict(zip(m.name, m.position)))['window']
               for m in h.received[bus.FAULT_UPDATE.name]]
    np.testing.assert_allclose(windows, [[0.1, 1.0], [1.1, 2.0], [1.6, 3.0], [3.1, 4.0]],
                               rtol=0, atol=1e-9)
