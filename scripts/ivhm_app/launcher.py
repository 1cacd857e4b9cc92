"""``ivhm.py run``: the distributed flight. Every node in its own process (own process
group, isolated ROS domain), the recorder first, the simulator last once every subscriber
has matched; stops them with SIGINT (then SIGTERM) once the pipeline has drained."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ascent_sim import bus
from ascent_sim.recorder_node import counts_path
from ascent_sim.scenario import Scenario
from ivhm_app import processes, traffic
from ivhm_app.summary import estimate_table, updates_from_bag, write_summary

RECORDER = ('ascent_sim.recorder_node', 'recorder')
#: The node that publishes the vehicle bus.
SOURCE = 'ascent_sim'
HEALTH_NODES = (('propulsion_hm.propulsion_node', 'propulsion_hm'),
                ('gnc_hm.gnc_node', 'gnc_hm'),
                ('gimbal_hm.gimbal_node', 'gimbal_hm'),
                ('central_ivhm.central_node', 'central_ivhm'))
#: Subscriptions each bus topic (but /clock) must have matched before lift-off: its
#: consumers and the recorder.
BUS_SUBSCRIBERS = [len(bus.CONSUMERS[t.name]) + 1 for t in bus.BUS_TOPICS if t is not bus.CLOCK]
#: Subscriptions each health node's outputs must have matched before it takes input.
OUTPUT_SUBSCRIBERS = {
    name: max((len(bus.CONSUMERS.get(topic, ())) + 1
               for topic, producer in bus.PRODUCERS.items() if producer == name
               and topic in bus.CONSUMERS), default=0)
    for _, name in HEALTH_NODES}
#: After the simulator is done, the run waits this long without a new estimate-path
#: message before it stops the nodes (s).
DRAIN_QUIET_S = 1.5
DRAIN_TIMEOUT_S = 120.0


class RunError(RuntimeError):
    """A node died or the pipeline did not finish; the message names it."""


def _check_alive(nodes: list[processes.NodeProcess]) -> None:
    for node in nodes:
        if node.returncode is not None:
            raise RunError(f'node {node.name} died (exit status {node.returncode}); '
                           f'last log lines:\n{node.log_tail(20)}')


def run_distributed(scenario_file: Path, scenario: Scenario, out_dir: Path,
                    duration_s: float | None, rate: float) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    logs = out_dir / 'logs'
    bag_path = out_dir / 'flight.mcap'
    counts_dir = out_dir / 'counts'
    for stale in (bag_path, counts_path(bag_path), out_dir / 'summary.json',
                  *counts_dir.glob('*.json')):
        stale.unlink(missing_ok=True)
    wall_start = time.monotonic()
    nodes: list[processes.NodeProcess] = []
    with processes.allocate_domain(honour_env=True) as lease:
        def start(module: str, name: str, **params) -> processes.NodeProcess:
            nodes.append(processes.start_node(module, domain_id=lease.domain_id, log_dir=logs,
                                              name=name, params={'use_sim_time': True, **params}))
            return nodes[-1]

        counts_dir.mkdir(parents=True, exist_ok=True)
        try:
            start(*RECORDER, output=str(bag_path))
            for module, name in HEALTH_NODES:
                start(module, name, counts_file=str(counts_dir / f'{name}.json'),
                      output_subscribers=OUTPUT_SUBSCRIBERS[name])
            sim = start('ascent_sim.sim_node', SOURCE, scenario=str(scenario_file),
                        duration=float(duration_s or 0.0), rate=float(rate),
                        counts_file=str(counts_dir / f'{SOURCE}.json'),
                        expected_subscribers=BUS_SUBSCRIBERS)
            _wait_for_flight(nodes, sim)
            _wait_for_drain(nodes, bag_path, logs)
        finally:
            cpu_s = {node.name: node.cpu_s() for node in nodes}
            stopped = {node.name: node.stop() for node in reversed(nodes)}
    wall_s = time.monotonic() - wall_start
    killed = [name for name, how in stopped.items() if how == 'SIGKILL']
    if killed:
        print(f'warning: {", ".join(killed)} had to be SIGKILLed', file=sys.stderr)
    node_counts = {node.name: traffic.read_counts(counts_dir / f'{node.name}.json')
                   for node in nodes if node.name != RECORDER[1]}
    topics = traffic.topic_counts(node_counts, traffic.read_counts(counts_path(bag_path)), SOURCE)
    missing = traffic.unaccounted(node_counts)
    if missing:
        print(f'warning: no sample counts from {", ".join(missing)}', file=sys.stderr)
    flight = node_counts[SOURCE]
    if flight is None:
        raise RunError(f'the simulator wrote no flight record; last log lines:\n'
                       f'{sim.log_tail(20)}')
    updates = updates_from_bag(bag_path, scenario)
    summary = write_summary(out_dir / 'summary.json', scenario, flight['duration_s'], updates,
                            topics, wall_s, staging_time_s=flight['staging_time_s'],
                            cutoff_time_s=flight['cutoff_time_s'], orbit_nmi=flight['orbit_nmi'],
                            stopped_by=stopped, cpu_s=cpu_s, unaccounted=missing,
                            bag=str(bag_path))
    print(estimate_table(updates))
    return summary


def _wait_for_flight(nodes: list[processes.NodeProcess], sim: processes.NodeProcess) -> None:
    last_line = ''
    while sim.returncode is None:
        _check_alive([n for n in nodes if n is not sim])
        line = sim.log_tail(1)
        if 'flight time' in line and line != last_line:
            print('  ' + line.rsplit(']', 1)[-1].strip(), flush=True)
            last_line = line
        time.sleep(0.2)
    if sim.returncode != 0:
        raise RunError(f'the simulator failed (exit status {sim.returncode}); '
                       f'last log lines:\n{sim.log_tail(20)}')


def _wait_for_drain(nodes: list[processes.NodeProcess], bag_path: Path, logs: Path) -> None:
    """Wait until neither the bag (flushed chunk by chunk) nor any node log (the central
    node logs every update) has grown for DRAIN_QUIET_S: the pipeline is idle."""
    deadline = time.monotonic() + DRAIN_TIMEOUT_S
    last_size, quiet_since = -1, time.monotonic()
    while time.monotonic() < deadline:
        _check_alive([n for n in nodes if n.name != 'ascent_sim'])
        size = (bag_path.stat().st_size if bag_path.exists() else 0) + sum(
            p.stat().st_size for p in logs.glob('*.log'))
        if size != last_size:
            last_size, quiet_since = size, time.monotonic()
        elif time.monotonic() - quiet_since > DRAIN_QUIET_S:
            return
        time.sleep(0.1)
    raise RunError(f'the pipeline did not drain within {DRAIN_TIMEOUT_S:.0f} s')
