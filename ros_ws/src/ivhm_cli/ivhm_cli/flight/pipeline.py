"""The node processes of one run and their supervision: started with their counts files,
restarted when they die (up to MAX_RESTARTS), their counts added up over restarts, and a
network partition carried out (docs/data_path.md, "When a process dies")."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ivhm_bag.bag import counts_path, split_name
from ivhm_common import bus
from ivhm_cli.flight import netns, processes
from ivhm_cli.flight.nodes import (MAX_RESTARTS, NODE_STOP_DELAY_S, RECORDER,
                                   RECORDER_STOP_DELAY_S, RESTARTABLE, SOURCE_STOP_DELAY_S)
from ivhm_cli.results import traffic


class RunError(RuntimeError):
    """A node died or the pipeline did not finish; the message names it (one line).
    ``summary``: the summary written all the same (None if none could be)."""

    def __init__(self, message: str, summary: dict | None = None):
        super().__init__(message)
        self.summary = summary


class Pipeline:
    """The node processes of one run on one ROS domain, and what happened to them.

    A node of RESTARTABLE (the health nodes, the central node, the prognosis, the
    recorder) that dies during the flight is reported loudly with its last log lines and started again, up to
    MAX_RESTARTS times (``ros2 launch``'s respawn): the central node marks its inputs STALE
    meanwhile and the estimation resumes as the windows refill; a restarted central node
    estimates again once it holds a whole window; a restarted recorder goes on in the next
    part of the bag (``flight_1.mcap``, :meth:`bag_parts`). Each incarnation writes its
    own counts file (``NAME.json``, ``NAME.2.json``, ...; the recorder's beside each
    part), which the accounting adds up; what the node missed while it was down counts as
    lost. The source dying (the vehicle) ends the run.

    Every node gets the run's id (``run_id``, bus.RUN_ID_FIELD) and the ``link``: it stops
    itself, in the order of :meth:`stop_delay_s`, when this process dies."""

    def __init__(self, domain_id: int, logs: Path, counts_dir: Path, use_sim_time: bool,
                 network: netns.Network | None = None, partition: netns.Partition | None = None,
                 link: processes.LauncherLink | None = None, source_name: str | None = None,
                 run_id: str = ''):
        self.domain_id = domain_id
        #: Every node's run_id parameter: the identity its samples carry and it accepts.
        self.run_id = run_id
        #: Ties every node to this process (they stop when it dies) and holds the domain.
        self.link = link
        self.source_name = source_name
        self.use_sim_time = use_sim_time
        self.logs = logs
        self.counts_dir = counts_dir
        #: Each node on its own host (network namespace), and a partition to carry out.
        self.network = network
        self._wall_start = time.monotonic()
        self.partition = netns.PartitionRun(partition, network, self._wall_start) \
            if partition else None
        self.nodes: list[processes.NodeProcess] = []
        self.events: list[dict] = []
        self._launch: dict[str, tuple[str, bool, dict]] = {}
        self._incarnations: dict[str, int] = {}

    def start(self, module: str, name: str, counted: bool = True,
              **params) -> processes.NodeProcess:
        """Start node ``name``; a ``counted`` one (a CountingNode) gets its counts file."""
        self._launch[name] = (module, counted, params)
        self._incarnations[name] = self._incarnations.get(name, 0) + 1
        if name == RECORDER[1]:   # a restarted recorder goes on in the next part of the bag
            params = {**params, 'output': str(self.bag_parts()[-1])}
        if counted:
            params = {**params, 'counts_file': str(self.counts_files(name)[-1])}
        on_host = {} if self.network is None else {
            'prefix': self.network.command_prefix(name),
            'env_overrides': processes.network_env(udp_only=True)}
        if self._incarnations[name] > 1 and self.network is None:
            # A SIGKILLed process's shared-memory port is taken over by its successor
            # while the others still hold the dead one's: the new incarnation would match
            # and receive nothing (eProsima/Fast-DDS#5053). It talks over UDP instead.
            on_host = {'env_overrides': {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}}
        node = processes.start_node(module, domain_id=self.domain_id, log_dir=self.logs,
                                    name=name,
                                    params={'use_sim_time': self.use_sim_time,
                                            'run_id': self.run_id, **params},
                                    link=self.link, stop_delay_s=self.stop_delay_s(name),
                                    **on_host)
        self.nodes = [n for n in self.nodes if n.name != name] + [node]
        return node

    def stop_delay_s(self, name: str) -> float:
        """When node ``name`` stops itself after the launcher's death: the order of an
        orderly stop, source first, recorder last."""
        if name == self.source_name:
            return SOURCE_STOP_DELAY_S
        return RECORDER_STOP_DELAY_S if name == RECORDER[1] else NODE_STOP_DELAY_S

    def counts_files(self, name: str) -> list[Path]:
        """The counts file of every incarnation of node ``name`` so far."""
        return [self.counts_dir / (f'{name}.json' if k == 1 else f'{name}.{k}.json')
                for k in range(1, self._incarnations.get(name, 0) + 1)]

    def bag_parts(self) -> list[Path]:
        """The bag file of every incarnation of the recorder so far (flight.mcap,
        flight_1.mcap, ...)."""
        first = Path(self._launch[RECORDER[1]][2]['output'])
        return [first if k == 0 else split_name(first, k)
                for k in range(self._incarnations.get(RECORDER[1], 0))]

    def recorder_counts(self) -> dict | None:
        """The recorder's counts over all its bag parts (None if none wrote any)."""
        return traffic.merge_recorder_counts(
            [c for c in map(traffic.read_counts, map(counts_path, self.bag_parts()))
             if c is not None])

    def node_counts(self, name: str) -> dict | None:
        """A node's counts over all its incarnations (None if none wrote any)."""
        parts = [c for c in map(traffic.read_counts, self.counts_files(name)) if c is not None]
        return traffic.merge_counts(parts) if parts else None

    def supervise(self, done: processes.NodeProcess | None = None) -> None:
        """Restart a dead health node or raise RunError; ``done``: a node allowed to have
        exited (the source, once its flight is over). Carries out the partition."""
        if self.partition is not None:
            self._poll_partition()
        for node in list(self.nodes):
            if node is done or node.returncode is None:
                continue
            name, status = node.name, node.returncode
            restarts = self._incarnations[name] - 1
            event = {'event': 'died', 'node': name, 'exit_status': status,
                     'wall_s': round(time.monotonic() - self._wall_start, 3),
                     'received': (traffic.read_counts(self.counts_files(name)[-1]) or {})
                     .get('received', {})}
            self.events.append(event)
            if name not in RESTARTABLE or restarts >= MAX_RESTARTS:
                print(f'warning: node {name} died (exit status {status}); last log lines:\n'
                      f'{node.log_tail(20)}', file=sys.stderr, flush=True)
                raise RunError(f'node {name} died (exit status {status})'
                               + (f' after {restarts} restarts' if restarts else ''))
            print(f'warning: node {name} died (exit status {status}); last log lines:\n'
                  f'{node.log_tail(10)}\nwarning: restarting {name}', file=sys.stderr, flush=True)
            module, counted, params = self._launch[name]
            self.start(module, name, counted, **params)
            self.events.append({'event': 'restarted', 'node': name,
                                'wall_s': round(time.monotonic() - self._wall_start, 3)})

    def events_of(self, kind: str) -> list[dict]:
        return [e for e in self.events if e['event'] == kind]

    def _poll_partition(self) -> None:
        received = {node.name: (self.node_counts(node.name) or {}).get('received', {})
                    for node in self.nodes}
        if RECORDER[1] in self._launch:   # not a CountingNode: its counts file is the bag's
            received[RECORDER[1]] = {topic: counts['received'] for topic, counts in (
                self.recorder_counts() or {}).items() if topic.startswith('/')}
        # Vehicle time: the samples of the bus its consumers have received so far.
        vehicle_t_s = max((counts.get(bus.VEHICLE_STATE.name, 0) for counts in received.values()),
                          default=0) * bus.SAMPLE_INTERVAL_S
        before = len(self.partition.events)
        self.partition.poll(vehicle_t_s, received)
        self.events += self.partition.events[before:]

    def topic_counts(self, source_name: str) -> tuple[dict[str, dict | None], dict[str, dict]]:
        """Every node's counts (None where missing) and summary.json ``topics`` from them."""
        node_counts = {node.name: self.node_counts(node.name)
                       for node in self.nodes if self._launch[node.name][1]}
        return node_counts, traffic.topic_counts(node_counts, self.recorder_counts(),
                                                 source_name)
