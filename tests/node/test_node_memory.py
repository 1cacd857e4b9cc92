"""Nothing kept per message: the three health nodes, the central node and the recorder's
Recording, in this process, fed a 40 s paper flight four times over (as a looped replay)
by direct calls of their callbacks, no DDS: with the Python heap traced, what it holds
after the fourth flight is what it held after the second, to a few bytes per message.
The RSS of the real processes over a long soak: docs/soak.md.
"""
from __future__ import annotations

import gc
import tracemalloc
from collections import defaultdict
from functools import partial
from pathlib import Path

import pytest
import rclpy
from rclpy.publisher import Publisher

from ascent_sim.scenario import load_scenario
from ascent_sim.simulator import simulate
from central_ivhm.central_node import CentralIvhmNode
from gimbal_hm.gimbal_node import GimbalHealthNode
from gnc_hm.gnc_node import GncHealthNode
from ivhm_cli.flight import processes
from ivhm_bag import bag
from ivhm_bag.recorder_node import Recording
from ivhm_common import bus
from ivhm_common.bus_msgs import JointStateCdr, seconds_to_ns
from propulsion_hm.propulsion_node import PropulsionHealthNode

ROOT = Path(__file__).resolve().parents[2]
FLIGHT_S = 40.0
FLIGHTS = 4
#: Heap growth allowed from the end of the second flight to the end of the fourth, per
#: message delivered (bytes): a list keeping one reference per message (8 bytes) exceeds it.
HEAP_GROWTH_BYTES_PER_MESSAGE = 4.0


@pytest.fixture(scope='module')
def heap(tmp_path_factory):
    """The traced heap (bytes) after each flight, and the messages delivered per flight."""
    flight = simulate(load_scenario(ROOT / 'scenarios' / 'paper.yaml'), FLIGHT_S)
    codecs = {t: JointStateCdr(t.channels)
              for t in (bus.VEHICLE_STATE, bus.VEHICLE_ACCEL, bus.GIMBAL_SERVO)}
    bus_cdr = [[(t.name, codecs[t].encode(seconds_to_ns(t_s), values))
                for t, values in ((bus.VEHICLE_STATE, state), (bus.VEHICLE_ACCEL, accel),
                                  (bus.GIMBAL_SERVO, servo))]
               for t_s, state, accel, servo in zip(flight.t, flight.state, flight.accel,
                                                   flight.servo)]
    with processes.allocate_domain() as lease, pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(lease.domain_id))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        mp.setenv('RMW_IMPLEMENTATION', processes.RMW_IMPLEMENTATION)
        rclpy.init(args=[])
        try:
            yield _fly(bus_cdr, tmp_path_factory.mktemp('memory') / 'flight.mcap', mp)
        finally:
            rclpy.try_shutdown()


def _fly(bus_cdr, bag_path, mp):
    """One flight through the nodes: every output handed straight to its consumers and the
    recorder (rclpy's Publisher.publish replaced), so only the nodes' own code and their
    rclpy entities run, the same way every flight."""
    writer = bag.BagWriter(bag_path)
    for topic in bus.ALL_TOPICS:
        writer.add_topic(topic.name, topic.type, [bag.QosOffer()])
    recording = Recording(writer, tuple(t.name for t in bus.ALL_TOPICS))
    propulsion, gnc, gimbal, central = nodes = (
        PropulsionHealthNode(), GncHealthNode(), GimbalHealthNode(), CentralIvhmNode())
    consumers = defaultdict(list)
    consumers[bus.VEHICLE_STATE.name] += [propulsion._on_state,
                                          partial(gnc._on_input, bus.VEHICLE_STATE)]
    consumers[bus.VEHICLE_ACCEL.name] += [partial(gnc._on_input, bus.VEHICLE_ACCEL)]
    consumers[bus.GIMBAL_SERVO.name] += [partial(gnc._on_input, bus.GIMBAL_SERVO),
                                         gimbal._on_servo]
    consumers[bus.PROPULSION_THRUST.name] += [partial(gnc._on_input, bus.PROPULSION_THRUST)]
    for topic in (bus.GNC_RESIDUAL, bus.GNC_SIGNATURE, bus.GIMBAL_RESIDUAL,
                  bus.GIMBAL_SIGNATURE):
        consumers[topic.name].append(partial(central._on_sample, topic))
    delivered = [0]

    def deliver(topic: str, msg: object) -> None:
        if isinstance(msg, bytes):   # the estimates and /diagnostics are messages
            recording.add(topic, msg)
        for consume in consumers[topic]:
            delivered[0] += 1
            consume(msg)

    mp.setattr(Publisher, 'publish', lambda publisher, msg: deliver(publisher.topic_name, msg))
    heap, messages = [], []
    tracemalloc.start()
    try:
        for _ in range(FLIGHTS):
            delivered[0] = 0
            for sample in bus_cdr:
                for topic, cdr in sample:
                    deliver(topic, cdr)
            gc.collect()
            heap.append(tracemalloc.get_traced_memory()[0])
            messages.append(delivered[0])
    finally:
        tracemalloc.stop()
        recording.close()
        for node in nodes:
            node.destroy_node()
    return {'heap': heap, 'messages': messages, 'central': central, 'bag': bag_path}


def test_every_flight_is_delivered_and_estimated_alike(heap):
    """The same number of messages in every flight, and one new flight per return to the
    first stamp: the feed is what a looped replay gives the nodes."""
    samples = round(FLIGHT_S / bus.SAMPLE_INTERVAL_S)
    assert len(set(heap['messages'])) == 1 and heap['messages'][0] > 8 * samples
    assert heap['central']._joiner.counts.new_flights == FLIGHTS - 1
    recorded = bag.read_bag(heap['bag'], strict=True).counts()
    assert recorded[bus.VEHICLE_STATE.name] == FLIGHTS * samples
    assert recorded[bus.GNC_SIGNATURE.name] == recorded[bus.GNC_RESIDUAL.name] > 0


def test_the_heap_does_not_grow_after_the_second_flight(heap):
    """The first flight leaves what a first flight creates once, the second what the first
    new flight does (the estimator replaced); a node that kept anything per sample (a list
    entry, a dict entry per stamp, an array per update) would exceed the bound."""
    grown = heap['heap'][-1] - heap['heap'][1]
    messages = sum(heap['messages'][2:])
    assert grown <= HEAP_GROWTH_BYTES_PER_MESSAGE * messages, (heap['heap'], messages)
