"""The partition's schedule and the hosts' plan (no namespace is made here)."""
from __future__ import annotations

import ipaddress

import pytest

from ivhm_cli.flight.netns import SUBNET, Network, Partition, PartitionRun


def test_partition_parse():
    assert Partition.parse('gnc_hm:60:3') == Partition('gnc_hm', 60.0, 3.0)
    assert Partition.parse('recorder:0:0.5') == Partition('recorder', 0.0, 0.5)
    for bad in ('gnc_hm:60', 'gnc_hm:x:3', 'gnc_hm:60:0', 'gnc_hm:-1:3', 'a:1:2:3'):
        with pytest.raises(ValueError):
            Partition.parse(bad)


def test_hosts_get_distinct_addresses_and_namespaces_named_after_the_launcher():
    network = Network(['recorder', 'gnc_hm', 'central_ivhm'], owner_pid=4242)
    hosts = list(network.hosts.values())
    assert [h.namespace for h in hosts] == ['ivhm-4242-recorder', 'ivhm-4242-gnc_hm',
                                            'ivhm-4242-central_ivhm']
    assert [h.address for h in hosts] == ['198.18.0.1', '198.18.0.2', '198.18.0.3']
    assert all(ipaddress.ip_address(h.address) in SUBNET for h in hosts)
    assert network.switch == 'ivhm-4242-switch'
    assert network.command_prefix('gnc_hm') == ['ip', 'netns', 'exec', 'ivhm-4242-gnc_hm']
    # A bridge port is its node's name cut to Linux's 15 characters; two alike are refused,
    # as is a name that is no interface name.
    assert Network(['ascent_prognosis'], owner_pid=1).hosts['ascent_prognosis'].port == \
        'ascent_prognosi'
    with pytest.raises(ValueError):
        Network(['a_name_longer_than_15', 'a_name_longer_than_16'])
    with pytest.raises(ValueError):
        Network(['gnc hm'])


class FakeNetwork:
    def __init__(self):
        self.calls: list[tuple[str, bool]] = []

    def set_link(self, node: str, up: bool) -> None:
        self.calls.append((node, up))


def test_partition_run_cuts_at_start_restores_after_seconds_and_sees_the_catch_up():
    network, now = FakeNetwork(), [100.0]
    run = PartitionRun(Partition('gnc_hm', 60.0, 3.0), network, wall_start=90.0,
                       clock=lambda: now[0])

    def poll(t_s: float, wall_s: float, mine: int, others: int) -> None:
        now[0] = wall_s
        run.poll(t_s, {'gnc_hm': {'/vehicle/state': mine},
                       'propulsion_hm': {'/vehicle/state': others}})

    poll(59.9, 100.0, 599, 600)
    assert network.calls == []
    poll(60.1, 100.2, 601, 602)
    assert network.calls == [('gnc_hm', False)]
    poll(80.0, 103.1, 610, 800)     # 2.9 s of wall time: still cut
    assert network.calls == [('gnc_hm', False)]
    poll(81.0, 103.3, 610, 810)     # 3.1 s: restored; the backlog is 810 samples
    assert network.calls == [('gnc_hm', False), ('gnc_hm', True)]
    poll(90.0, 104.0, 809, 900)
    assert [e['event'] for e in run.events] == ['link down', 'link up']
    poll(95.0, 104.5, 810, 950)
    assert network.calls == [('gnc_hm', False), ('gnc_hm', True)]
    assert run.events == [
        {'event': 'link down', 'node': 'gnc_hm', 'vehicle_t': 60.1, 'wall_s': 10.2},
        {'event': 'link up', 'node': 'gnc_hm', 'vehicle_t': 81.0, 'wall_s': 13.3},
        {'event': 'caught up', 'node': 'gnc_hm', 'vehicle_t': 95.0, 'wall_s': 14.5,
         'delay_s': 1.2}]
