"""``ivhm.py run``: the distributed flight. Every node in its own process (own process
group, isolated ROS domain), the recorder first, the simulator last once every subscriber
has matched; stops them with SIGINT (then SIGTERM) once the pipeline has drained."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ascent_sim import bus
from ascent_sim.recorder_node import counts_path
from ascent_sim.scenario import Scenario
from ivhm_app import processes
from ivhm_app.summary import estimate_table, updates_from_bag, write_summary

HEALTH_NODES = (('propulsion_hm.propulsion_node', 'propulsion_hm'),
                ('gnc_hm.gnc_node', 'gnc_hm'),
                ('gimbal_hm.gimbal_node', 'gimbal_hm'),
                ('central_ivhm.central_node', 'central_ivhm'))
#: Subscriptions each bus topic must have matched before lift-off (recorder included).
BUS_SUBSCRIBERS = {bus.VEHICLE_STATE.name: 3, bus.VEHICLE_ACCEL.name: 2, bus.GIMBAL_SERVO.name: 3}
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
    sim_counts = out_dir / 'sim_counts.json'
    for stale in (bag_path, sim_counts, out_dir / 'summary.json'):
        stale.unlink(missing_ok=True)
    wall_start = time.monotonic()
    nodes: list[processes.NodeProcess] = []
    with processes.allocate_domain(honour_env=True) as lease:
        def start(module: str, name: str, **params) -> processes.NodeProcess:
            nodes.append(processes.start_node(module, domain_id=lease.domain_id, log_dir=logs,
                                              name=name, params={'use_sim_time': True, **params}))
            return nodes[-1]

        try:
            start('ascent_sim.recorder_node', 'recorder', output=str(bag_path))
            for module, name in HEALTH_NODES:
                start(module, name)
            sim = start('ascent_sim.sim_node', 'ascent_sim', scenario=str(scenario_file),
                        duration=float(duration_s or 0.0), rate=float(rate),
                        counts_file=str(sim_counts),
                        expected_subscribers=[BUS_SUBSCRIBERS[t.name] for t in bus.BUS_TOPICS
                                              if t is not bus.CLOCK])
            _wait_for_flight(nodes, sim)
            _wait_for_drain(nodes, bag_path, logs)
        finally:
            cpu_s = {node.name: node.cpu_s() for node in nodes}
            stopped = {node.name: node.stop() for node in reversed(nodes)}
    wall_s = time.monotonic() - wall_start
    killed = [name for name, how in stopped.items() if how == 'SIGKILL']
    if killed:
        print(f'warning: {", ".join(killed)} had to be SIGKILLed', file=sys.stderr)
    flight = json.loads(sim_counts.read_text())
    recorded = json.loads(counts_path(bag_path).read_text())
    n = flight['published'][bus.VEHICLE_STATE.name]
    published = {**flight['published'], bus.PROPULSION_THRUST.name: n, bus.GNC_RESIDUAL.name: n,
                 bus.GNC_SIGNATURE.name: n, bus.GIMBAL_RESIDUAL.name: n - 1,
                 bus.GIMBAL_SIGNATURE.name: n - 1}
    topics = {name: {'published': published.get(name, c['received']), 'recorded': c['recorded']}
              for name, c in recorded.items()}
    updates = updates_from_bag(bag_path, scenario)
    summary = write_summary(out_dir / 'summary.json', scenario, flight['duration_s'], updates,
                            topics, wall_s, staging_time_s=flight['staging_time_s'],
                            cutoff_time_s=flight['cutoff_time_s'], orbit_nmi=flight['orbit_nmi'],
                            stopped_by=stopped, cpu_s=cpu_s, bag=str(bag_path))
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
