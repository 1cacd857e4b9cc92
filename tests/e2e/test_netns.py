"""Nodes on separate hosts, each a network namespace on one bridge: ``run --netns`` over
the first stage, the same with a partition of the GN&C node's host, ``ivhm.py node`` on
every host with multicast off and static peers, and the clean-up after a killed launcher.
Root only: skipped where network namespaces cannot be made."""
from __future__ import annotations

import ipaddress
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import (CLI_LIMIT_S, IVHM, SCENARIOS, WAIT_LIMIT_S, CliProcess,
                     assert_estimates_equal_offline, ivhm, wait_for_stdout)
from ivhm_cli.flight import netns, processes
from ivhm_cli.results import traffic
from ivhm_cli.flight.nodes import NODES
from ivhm_common import bus

UNAVAILABLE = netns.unavailable()
pytestmark = pytest.mark.skipif(UNAVAILABLE is not None, reason=str(UNAVAILABLE))

SCENARIO = SCENARIOS / 'paper.yaml'
DURATION_S = 160.0
PARTITION = netns.Partition('gnc_hm', 60.0, 3.0)
#: Real-time factor of the partition flight.
PARTITION_RATE = 5.0
GNC_OUTPUTS = {bus.GNC_RESIDUAL.name, bus.GNC_SIGNATURE.name}


def _flight(out, *extra: str) -> dict:
    done = ivhm('run', '--netns', '--scenario', str(SCENARIO), '--duration', str(DURATION_S),
                '--out', str(out), *extra)
    assert done.returncode == 0, done.stderr
    return json.loads((out / 'summary.json').read_text())


@pytest.fixture(scope='module')
def netns_flight(tmp_path_factory) -> dict:
    return _flight(tmp_path_factory.mktemp('netns'), '--rate', '0')


@pytest.fixture(scope='module')
def partition_flight(tmp_path_factory) -> dict:
    """At PARTITION_RATE: at full speed on a busy machine the central node can lag its
    inputs by more than the partition, and still be working through GN&C samples queued
    before the cut when the link returns (it would see no gap)."""
    p = PARTITION
    return _flight(tmp_path_factory.mktemp('partition'), '--rate', str(PARTITION_RATE),
                   '--partition', f'{p.node}:{p.start_s:g}:{p.seconds:g}')


def test_netns_flight_loses_nothing_and_equals_offline(netns_flight):
    assert netns_flight['lost'] == 0
    assert netns_flight['unaccounted'] == []
    assert_estimates_equal_offline(netns_flight['updates'], SCENARIO, DURATION_S)


def test_every_node_on_its_own_host_and_the_hosts_removed(netns_flight):
    hosts = netns_flight['hosts']
    assert sorted(hosts) == sorted(NODES)
    addresses = [ipaddress.ip_address(h['address']) for h in hosts.values()]
    assert len(set(addresses)) == len(NODES)
    assert all(a in netns.SUBNET for a in addresses)
    assert len({h['host'] for h in hosts.values()}) == len(NODES)
    assert not {h['host'] for h in hosts.values()} & set(netns.namespaces())


def test_partition_loses_nothing_and_equals_offline(partition_flight):
    assert partition_flight['lost'] == 0
    assert partition_flight['unaccounted'] == []
    assert_estimates_equal_offline(partition_flight['updates'], SCENARIO, DURATION_S)


def test_partition_cut_restored_and_caught_up(partition_flight):
    mine = [e for e in partition_flight['events'] if e.get('node') == PARTITION.node]
    assert [e['event'] for e in mine] == ['link down', 'link up', 'caught up']
    down, up, caught_up = mine
    assert down['vehicle_t'] >= PARTITION.start_s
    assert up['wall_s'] - down['wall_s'] >= PARTITION.seconds
    assert caught_up['delay_s'] > 0
    assert caught_up['delay_s'] == pytest.approx(caught_up['wall_s'] - up['wall_s'], abs=2e-3)


def test_central_marks_the_gnc_inputs_stale_during_the_partition_then_ok(partition_flight):
    """Each GN&C output is STALE at the central node over the middle of the partition:
    from a last sample before it to a resumption after it (vehicle time; the launcher
    knows the vehicle time of the cut only as its last progress reading, which can lag
    the samples in flight); every input ends OK. (A busy machine can add short STALE
    spells of its own.)"""
    events = partition_flight['events']
    down, up = (next(e for e in events if e['event'] == kind and e.get('node') == PARTITION.node)
                for kind in ('link down', 'link up'))
    middle_t = (down['vehicle_t'] + up['vehicle_t']) / 2
    for topic in GNC_OUTPUTS:
        mine = [e for e in events if e.get('topic') == topic]
        spells = list(zip(mine[::2], mine[1::2]))
        assert all(stale['event'] == 'input stale' and resumed['event'] == 'input resumed'
                   for stale, resumed in spells) and len(mine) % 2 == 0, mine
        assert any(stale['last_stamp'] is not None and stale['last_stamp'] < middle_t
                   and resumed['t'] > middle_t for stale, resumed in spells), mine
    finals = {}
    for e in events:
        if e['event'] in ('input stale', 'input resumed'):
            finals[e['topic']] = e['event']
    assert set(finals.values()) == {'input resumed'}


# ----------------------------------------------------------------------------- static peers
#: The receiver says when it has joined the group, then reports a datagram, or nothing
#: once told (a line on stdin) that the sender has sent all of its datagrams and a grace
#: second has passed: the kernel bridges a datagram at once, scheduling load aside.
MULTICAST_PROBE = """
import select, socket, struct, sys
group, port, me, role = '239.255.0.1', 7400, sys.argv[1], sys.argv[2]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
if role == 'receive':
    s.bind(('', port))
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                 struct.pack('4s4s', socket.inet_aton(group), socket.inet_aton(me)))
    print('ready', flush=True)
    readable, _, _ = select.select([s, sys.stdin], [], [])
    if s not in readable:
        sys.stdin.readline()
        readable, _, _ = select.select([s], [], [], 1.0)
    print('received' if s in readable else 'nothing')
else:
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(me))
    for _ in range(20):
        s.sendto(b'probe', (group, port))
"""


def _multicast_passes(network: netns.Network, sender: str, receiver: str) -> bool:
    """Whether a multicast datagram from one host reaches another."""
    hosts = network.hosts
    listen = subprocess.Popen([*network.command_prefix(receiver), sys.executable, '-c',
                               MULTICAST_PROBE, hosts[receiver].address, 'receive'],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert listen.stdout.readline().strip() == 'ready'
    subprocess.run([*network.command_prefix(sender), sys.executable, '-c', MULTICAST_PROBE,
                    hosts[sender].address, 'send'], check=True)
    return listen.communicate('sent\n', timeout=WAIT_LIMIT_S)[0].strip() == 'received'


def test_the_bridge_floods_multicast_only_when_asked():
    for multicast in (True, False):
        with netns.Network(['sender', 'receiver'], multicast=multicast) as network:
            assert _multicast_passes(network, 'sender', 'receiver') == multicast


def test_ivhm_node_on_every_host_with_static_peers_and_multicast_off(tmp_path):
    """A 30 s flight of ``ivhm.py node`` processes, one per host, that can only find each
    other through --peers: every sample reaches the recorder, the estimate equals offline."""
    from ivhm_cli.results.summary import updates_from_bag
    from ascent_sim.scenario import load_scenario
    from ivhm_bag.bag import counts_path, read_bag
    duration_s = 30.0
    n_samples = round(duration_s / bus.SAMPLE_INTERVAL_S)
    expected = {t.name: n_samples for t in traffic.COUNTED_TOPICS}
    expected.update({bus.GIMBAL_RESIDUAL.name: n_samples - 1,
                     bus.GIMBAL_SIGNATURE.name: n_samples - 1,
                     # the filling window's alarm at 5.0 s and the 25 s update
                     **{t.name: 2 for t in (bus.FAULT_ESTIMATE, bus.FAULT_SIGMA,
                                            bus.FAULT_UPDATE, bus.PROGNOSIS)}})
    out = tmp_path / 'out'
    with netns.Network(NODES, multicast=False) as network, \
            processes.allocate_domain() as lease:
        env = {**os.environ, 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
        nodes = []
        try:
            for name in NODES:   # the simulator last, as the launcher does
                peers = ','.join(h.address for h in network.hosts.values() if h.node != name)
                extra = {'ascent_sim': ['--scenario', str(SCENARIO), '--duration', str(duration_s)],
                         'central_ivhm': ['--scenario', str(SCENARIO)]}.get(name, [])
                log = tmp_path / f'{name}.log'
                with log.open('wb') as log_file:
                    popen = subprocess.Popen(
                        [*network.command_prefix(name), sys.executable, str(IVHM), 'node', name,
                         '--domain', str(lease.domain_id), '--peers', peers, '--out', str(out),
                         *extra], stdin=subprocess.DEVNULL, stdout=log_file,
                        stderr=subprocess.STDOUT, env=env, start_new_session=True)
                nodes.append(processes.NodeProcess(name, popen, log))
            simulator = nodes[-1]
            try:
                simulator.popen.wait(CLI_LIMIT_S)
            except subprocess.TimeoutExpired:
                pytest.fail(f'the simulator did not fly:\n{simulator.log_tail()}', pytrace=False)
            assert simulator.returncode == 0, simulator.log_tail()
            deadline = time.monotonic() + WAIT_LIMIT_S
            received = {}
            while received != expected and time.monotonic() < deadline:
                time.sleep(0.2)
                received = {t: c['received'] for t, c in
                            (traffic.read_counts(counts_path(out / 'flight.mcap')) or {}).items()
                            if t in expected}
        finally:
            stopped = processes.stop_all(nodes)
    assert received == expected
    # The simulator ended its flight by itself, every other node stopped in order.
    assert stopped == {**dict.fromkeys(NODES[:-1], 'SIGINT'), NODES[-1]: 'exited'}, stopped
    updates = updates_from_bag(read_bag(out / 'flight.mcap'), load_scenario(SCENARIO))
    assert_estimates_equal_offline(updates, SCENARIO, duration_s)


# ----------------------------------------------------------------------------- clean-up
def test_the_next_run_removes_what_a_killed_launcher_left(tmp_path):
    run = CliProcess('run', '--netns', '--scenario', str(SCENARIO), '--duration', str(DURATION_S),
                     '--rate', '1', '--out', str(tmp_path / 'out'))
    mine = f'{netns.PREFIX}{run.pid}-'
    wait_for_stdout(run, 'flight time')   # flying: every node has started
    left = [ns for ns in netns.namespaces() if ns.startswith(mine)]
    assert len(left) == len(NODES) + 1   # and the switch
    orphans = [pid for ns in left for pid in netns.pids_in(ns)]
    assert len(orphans) == len(NODES)
    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    assert {ns for ns in netns.namespaces() if ns.startswith(mine)} == set(left)
    with netns.Network(['next']):   # what the next run does first
        assert not [ns for ns in netns.namespaces() if ns.startswith(mine)]
    assert [pid for pid in orphans if _running(pid)] == []


def _running(pid: int) -> bool:
    """Whether a process exists and is not a zombie (an orphan nobody has reaped)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False
