"""Integration: the short soak. ``replay BAG --loop 2`` of a 40 s flight through the same
running nodes: every loop's estimates equal the original flight's (each loop is a new
flight to the nodes, from its first stamp again), nothing is lost, no node took the new
flight's stamps for late samples, and no node's memory grows between the end of the first loop and the end (the
hour-long soak is docs/soak.md; its figures are not a test)."""
from __future__ import annotations

import json

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message

from helpers import ivhm
from ivhm_bag import bag
from ivhm_common import bus

FLIGHT_S = 40
LOOPS = 2
#: Resident-memory growth allowed from the end of the first loop to the end (kB): the
#: allocator's noise; a leak of 0.5 kB per received message (3,200 per node after the
#: first loop) would exceed it.
RSS_GROWTH_KB = 1600
NODES = ('propulsion_hm', 'gnc_hm', 'gimbal_hm', 'central_ivhm')


@pytest.fixture(scope='module')
def soak(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('soak')
    run = ivhm('run', '--duration', str(FLIGHT_S), '--out', str(tmp / 'orig'))
    assert run.returncode == 0, run.stderr
    replay = ivhm('replay', str(tmp / 'orig' / 'flight.mcap'), '--loop', str(LOOPS),
                  '--out', str(tmp / 'soak'))
    assert replay.returncode == 0, replay.stderr
    return {'orig': json.loads((tmp / 'orig' / 'summary.json').read_text()),
            'soak': json.loads((tmp / 'soak' / 'summary.json').read_text()),
            'bag': tmp / 'soak' / 'replay.mcap', 'stdout': replay.stdout}


def test_every_loop_gives_the_original_flights_estimates_and_nothing_is_lost(soak):
    summary, original = soak['soak'], soak['orig']
    assert summary['lost'] == 0
    per_loop = 1 + (FLIGHT_S - 25) // 10 + 1   # the filling window's alarm, the schedule
    assert summary['soak']['loops'] == summary['soak']['loops_seen'] == LOOPS
    assert summary['soak']['updates_per_loop'] == [per_loop] * LOOPS
    assert summary['soak']['equal_to_first'] == [True] * LOOPS
    assert summary['updates'] == original['updates']
    published = summary['topics'][bus.VEHICLE_STATE.name]['published']
    assert published == LOOPS * FLIGHT_S * 10
    assert 'soak: 2 of 2 loops' in soak['stdout']


def test_no_node_took_the_second_loop_for_late_samples(soak):
    """The return to the first stamp is a new flight, never out of order. The central node
    states it with every update (one new flight); the health nodes' periodic status may
    have no tick within the short second loop, so theirs is at most one."""
    recording = bag.read_bag(soak['bag'], strict=True)
    # The bag holds the loops on one time line: the counts only grow, take their largest.
    most: dict[str, dict[str, int]] = {}
    for message in recording:
        if message.topic == bus.DIAGNOSTICS.name:
            for status in deserialize_message(message.data, DiagnosticArray).status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name in NODES and 'new_flights' in values:
                    seen = most.setdefault(status.name, {'new_flights': 0, 'out_of_order': 0})
                    late = values.get('out_of_order_stamps', values.get('out_of_order'))
                    seen['new_flights'] = max(seen['new_flights'], int(values['new_flights']))
                    seen['out_of_order'] = max(seen['out_of_order'], int(late))
    assert set(most) == set(NODES)
    assert most['central_ivhm'] == {'new_flights': LOOPS - 1, 'out_of_order': 0}
    assert all(seen['new_flights'] <= LOOPS - 1 and seen['out_of_order'] == 0
               for seen in most.values()), most


def test_no_node_grows_after_the_first_loop(soak):
    nodes = soak['soak']['soak']['nodes']
    assert set(NODES) <= set(nodes)
    for name in NODES:
        assert nodes[name]['rss_growth_kb'] <= RSS_GROWTH_KB, (name, nodes[name])
        assert nodes[name]['samples'] >= 2
