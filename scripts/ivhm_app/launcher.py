"""``ivhm.py run`` and ``ivhm.py replay``: the distributed flight. Every node in its own
process (own process group, isolated ROS domain), the recorder first, the source of the
vehicle bus last once every subscriber has matched; stops them with SIGINT (then SIGTERM)
once the pipeline has drained.

The source is the simulator (:func:`simulator`, ``run``) or the bag player
(:func:`player`, ``replay``); everything else is the same code path.

Whatever ends a run early (a node's death, an interrupt, a full disk), summary.json is
written of what was done, with ``failure`` naming a death, and the run fails (exit 1) with
one line naming what died and what was kept (docs/data_path.md, "When a process dies").

A recording that stopped short (the recorder could not write: disk full) does not stop
the flight: the summary is written all the same, with the central node's own record of
every estimate update and ``"recording": {"complete": false, "reason", "until_s", ...}``,
and the run fails (exit 1) with one line naming the disk and what was kept.

A replay in loops (``loops`` > 1, the soak) starts the player again for each loop once
the pipeline has drained the previous one (the nodes stay: each loop is a new flight to
them), samples every node's memory and CPU along the way (:mod:`ivhm_app.soak`); its
summary's ``updates`` are the first loop's and ``soak`` compares every loop with it."""
from __future__ import annotations

import contextlib
import json
import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from ascent_sim.scenario import Scenario
from ivhm_bag.bag import (Bag, BagError, BagWarning, counts_path, read_bag, reserve_path,
                          split_name)
from ivhm_common import bus
from ivhm_app import netns, processes, soak, traffic
from ivhm_app.interrupts import Interrupted, OrderlyStop
from ivhm_app.resources import disk_of
from ivhm_app.offline import sensor_parameters
from ivhm_app.summary import (estimate_table, event_lines, input_events_from_bag,
                              read_update_line, updates_from_bag, updates_from_file,
                              write_summary)

RECORDER = ('ivhm_bag.recorder_node', 'recorder')
#: The Foxglove live view (``--live``): outside the counted data path.
LIVE_VIEW = ('ivhm_bag.live_node', 'live_view')
#: The subsystem health monitors, which the launcher restarts when they die.
HEALTH_NODES = (('propulsion_hm.propulsion_node', 'propulsion_hm'),
                ('gnc_hm.gnc_node', 'gnc_hm'),
                ('gimbal_hm.gimbal_node', 'gimbal_hm'))
#: The central node; restarted when it dies, it estimates again once its windows refill.
CENTRAL_NODE = ('central_ivhm.central_node', 'central_ivhm')
#: Every node of a ``run`` flight by name, the simulator last.
NODES = (RECORDER[1], *(name for _, name in HEALTH_NODES), CENTRAL_NODE[1],
         bus.NODE_NAMES['ascent_sim'])
#: Subscriptions each bus topic (but /clock) must have matched before lift-off: its
#: consumers and the recorder.
BUS_SUBSCRIBERS = [len(bus.CONSUMERS[t.name]) + 1 for t in bus.BUS_TOPICS if t is not bus.CLOCK]
#: Subscriptions each health node's outputs must have matched before it takes input (its
#: consumers and the recorder; one figure per node, as its outputs share their consumers:
#: a unit test holds the bus contract to that).
OUTPUT_SUBSCRIBERS = {
    producer: len(bus.CONSUMERS[topic]) + 1
    for topic, producer in bus.PRODUCERS.items() if topic in bus.CONSUMERS}
#: Drain (s): once the source is done, the counts files are polled every DRAIN_POLL_S until
#: they balance; counts that stop changing for DRAIN_QUIET_S unbalanced mean a loss.
DRAIN_QUIET_S = 3.0
DRAIN_POLL_S = 0.05
DRAIN_TIMEOUT_S = 120.0
#: When the launcher dies, each node stops itself this long after noticing (s): the bus
#: source at once, the recorder last (:mod:`ivhm_common.lifeline`); any other node between.
SOURCE_STOP_DELAY_S = 0.0
NODE_STOP_DELAY_S = 0.2
RECORDER_STOP_DELAY_S = 0.4


class RunError(RuntimeError):
    """A node died or the pipeline did not finish; the message names it (one line).
    ``summary``: the summary written all the same (None if none could be)."""

    def __init__(self, message: str, summary: dict | None = None):
        super().__init__(message)
        self.summary = summary


@dataclass(frozen=True)
class Source:
    """The node that publishes the vehicle bus, and what the run records and summarises."""

    module: str
    name: str                     # bus.NODE_NAMES value: log and counts file name
    what: str                     # 'the simulator' | 'the player', for messages
    params: dict = field(default_factory=dict)
    bag_name: str = 'flight.mcap'
    loops: int = 1
    #: The run's identity (bus.RUN_ID_FIELD); None: a new one.
    run_id: str | None = None
    #: Extra summary.json entries.
    summary: dict = field(default_factory=dict)


def simulator(scenario_file: Path, duration_s: float | None, rate: float) -> Source:
    """``run``: the simulator flies the scenario, recorded to flight.mcap."""
    # Absolute paths: the nodes run in the repository root, not in the user's directory.
    return Source('ascent_sim.sim_node', bus.NODE_NAMES['ascent_sim'], 'the simulator',
                  {'scenario': str(Path(scenario_file).resolve()),
                   'duration': float(duration_s or 0.0),
                   'rate': float(rate)},
                  summary={'scenario_file': str(Path(scenario_file).resolve())})


def player(bag_path: Path, rate: float, problems: list[str] | None = None,
           scenario_file: str | None = None, loops: int = 1, run_id: str = '') -> Source:
    """``replay``: the player replays a bag's vehicle bus, ``loops`` times one after the
    other, recorded to replay.mcap, as run ``run_id`` (the bag's: its samples go out
    unchanged). summary.json lists ``problems`` (what of the bag could not be read) and the
    original run's ``scenario_file`` when known."""
    summary = {'replayed_bag': str(Path(bag_path).resolve()), 'bag_problems': list(problems or [])}
    if scenario_file:
        summary['scenario_file'] = scenario_file
    return Source('ivhm_bag.player_node', bus.NODE_NAMES['replay'], 'the player',
                  {'bag': str(Path(bag_path).resolve()), 'rate': float(rate)},
                  bag_name='replay.mcap', loops=loops, summary=summary, run_id=run_id)


class Pipeline:
    """The node processes of one run on one ROS domain, and what happened to them.

    A node of RESTARTABLE (the health nodes, the central node, the recorder) that dies
    during the flight is reported loudly with its last log lines and started again, up to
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


def node_launch(name: str, source: Source, bag_path: Path) -> tuple[str, dict]:
    """Module and parameters of node ``name`` of a flight (the recorder, a health node,
    the central node or ``source``), for :meth:`Pipeline.start` and ``ivhm.py node``."""
    if name == RECORDER[1]:
        return RECORDER[0], {'output': str(bag_path)}
    if name == source.name:   # on the sample stamps, never on /clock
        return source.module, {'use_sim_time': False, 'expected_subscribers': BUS_SUBSCRIBERS,
                               **source.params}
    module = {n: m for m, n in (*HEALTH_NODES, CENTRAL_NODE)}[name]
    return module, ({'output_subscribers': OUTPUT_SUBSCRIBERS[name]}
                    if name in OUTPUT_SUBSCRIBERS else {})


RESTARTABLE = frozenset((*(name for _, name in HEALTH_NODES), CENTRAL_NODE[1], RECORDER[1]))
MAX_RESTARTS = 3


def run_distributed(source: Source, scenario: Scenario, out_dir: Path,
                    estimator_options: dict | None = None, records: dict | None = None,
                    hosts: bool = False, partition: netns.Partition | None = None,
                    stop: OrderlyStop | None = None, live_port: int | None = None) -> dict:
    """Run the pipeline on ``source``'s bus; writes the bag and summary.json in ``out_dir``,
    prints the estimate table and returns the summary. ``estimator_options``: the central
    node's estimator parameters (``--estimator``). ``records``: what the bag says about the
    run (:func:`ivhm_app.provenance.bag_records`), kept in ``bag_records.json`` for the
    recorder. ``hosts``: each node in its own network namespace (:mod:`ivhm_app.netns`),
    where ``partition`` can cut one. When ``stop`` is requested during the flight, the
    source is stopped, what it published drains to every consumer, and the summary is of
    what was flown, with ``"interrupted": true``. ``live_port``: serve the flight to
    Foxglove on that port (:mod:`ivhm_bag.live_node`)."""
    out_dir = Path(out_dir).resolve()   # the nodes run in the repository root
    out_dir.mkdir(parents=True, exist_ok=True)
    logs = out_dir / 'logs'
    bag_path = out_dir / source.bag_name
    counts_dir = out_dir / 'counts'
    updates_file = central_updates_file(counts_dir)
    parts = list(out_dir.glob(f'{bag_path.stem}_*{bag_path.suffix}'))
    for stale in (bag_path, counts_path(bag_path), out_dir / 'summary.json', updates_file,
                  *parts, *map(counts_path, parts), *counts_dir.glob('*.json'),
                  *logs.glob('*.log')):
        stale.unlink(missing_ok=True)
    wall_start = time.monotonic()
    shm_cleaned = processes.clean_stale_shm()
    if shm_cleaned:
        print(f'  removed {shm_cleaned} shared-memory files of Fast DDS processes that are gone',
              flush=True)
    counts_dir.mkdir(parents=True, exist_ok=True)
    records_file = out_dir / 'bag_records.json'
    records_file.write_text(json.dumps(records or {}, indent=1), encoding='utf-8')
    sampler = soak.ResourceSampler() if source.loops > 1 else None
    run_id = bus.new_run_id() if source.run_id is None else source.run_id
    names = [*NODES[:-1], source.name]   # the source: the simulator or the player

    def read_topics() -> dict[str, dict]:
        return pipeline.topic_counts(source.name)[1]

    interrupted = False
    failure: str | None = None   # what ended the flight early (a node's death), one line
    source_node = None
    with processes.allocate_domain(honour_env=True) as lease, \
            processes.LauncherLink(lease) as link, \
            (netns.Network(names) if hosts else contextlib.nullcontext()) as network:
        # The nodes run on the sample stamps: /clock only matters to them in a paced flight
        # (a subscription per node and sample at full speed), never to the source itself.
        pipeline = Pipeline(lease.domain_id, logs, counts_dir,
                            use_sim_time=source.params['rate'] > 0.0, network=network,
                            partition=partition, link=link, source_name=source.name,
                            run_id=run_id)
        try:
            for name in names[:-1]:
                module, params = node_launch(name, source, bag_path)
                if name == CENTRAL_NODE[1]:   # told the sensors of the bus it diagnoses
                    params.update(sensor_parameters(scenario), **(estimator_options or {}),
                                  updates_file=str(updates_file))
                if name == RECORDER[1]:
                    params['metadata_file'] = str(records_file)
                pipeline.start(module, name, name != RECORDER[1], **params)
            sample = (partial(_sample_resources, sampler, pipeline, source.name)
                      if sampler is not None else None)
            # One loop at a time: a source running loops ahead of the nodes would overrun
            # the bus topics' history (bus.BUS_QOS_DEPTH: a few flights).
            if live_port is not None:
                live_node = pipeline.start(*LIVE_VIEW, counted=False, port=live_port)
                _wait_for_log(live_node, 'live view on ')
            for loop in range(source.loops):
                if source.loops > 1:
                    print(f'  loop {loop + 1} of {source.loops}', flush=True)
                module, params = node_launch(source.name, source, bag_path)
                source_node = pipeline.start(module, source.name, **params)
                progress = _wait_for_flight(pipeline, source_node, source.what, sample, stop)
                _wait_for_drain(pipeline, source_node, read_topics)
                progress.show()   # the updates of the windows the nodes finished after the source
                if sample is not None:
                    sample(force=True)
        except Interrupted:
            interrupted = True
            if source_node is not None:   # what it published still reaches every consumer
                source_node.stop()
                _wait_for_drain(pipeline, source_node, read_topics)
        except RunError as died:   # the summary of what was done is written all the same
            failure = str(died)
            if source_node is not None:
                source_node.stop()
        finally:
            cpu_s = {node.name: node.cpu_s() for node in pipeline.nodes}
            stopped = processes.stop_all(pipeline.nodes)
            for part in pipeline.bag_parts():   # what a killed recorder left
                reserve_path(part).unlink(missing_ok=True)
    wall_s = time.monotonic() - wall_start
    if partition is not None and not pipeline.events_of('link down'):
        print(f'warning: the flight ended before the partition of {partition.node} at '
              f'{partition.start_s:g} s', file=sys.stderr)
    killed = [name for name, how in stopped.items() if how == 'SIGKILL']
    if killed:
        print(f'warning: {", ".join(killed)} had to be SIGKILLed', file=sys.stderr)
    node_counts, topics = pipeline.topic_counts(source.name)
    # Nodes that exited before the stop (the source) report their own CPU time.
    cpu_s.update({name: counts['cpu_s'] for name, counts in node_counts.items()
                  if cpu_s.get(name) is None and counts and 'cpu_s' in counts})
    missing = traffic.unaccounted(node_counts)
    if missing:
        print(f'warning: no sample counts from {", ".join(missing)}', file=sys.stderr)
    flight = node_counts[source.name]
    if flight is None and not interrupted and failure is None:
        raise RunError(f'{source.what} wrote no flight record; last log lines:\n'
                       f'{source_node.log_tail(20)}')
    stopped_short = (pipeline.recorder_counts() or {}).get('recording')
    # A recorder killed (and restarted: a split bag) or stopped short leaves a truncated bag.
    recording = _read_recording(bag_path, stopped_short is not None or failure is not None
                                or len(pipeline.bag_parts()) > 1)
    looped = {}
    if stopped_short is None and failure is None and source.loops == 1:
        updates = updates_from_bag(recording, scenario)
    else:
        updates, unreadable = updates_from_file(updates_file, scenario)
    if source.loops > 1:   # the bag holds the loops on one time line: the central's record
        looped['soak'] = soak.soak_summary(updates, source.loops, sampler)
        updates = soak.split_loops(updates)[0] if updates else []
    if stopped_short is None:
        # A recorder killed (restarted into the next part, or not) leaves a bag with problems.
        recording_entry = {'complete': recording.complete,
                           **({} if recording.complete else {'problems': recording.problems})}
    else:
        recording_entry = {**stopped_short, 'updates_from': str(updates_file),
                           'unreadable_update_lines': unreadable}
    events = pipeline.events + input_events_from_bag(recording)
    # A source stopped mid-flight wrote its counts but not the flight's facts.
    flight = {'duration_s': _last_clock_stamp_s(recording), 'staging_time_s': None,
              'cutoff_time_s': None, 'orbit_nmi': None, **(flight or {})}
    summary_path = out_dir / 'summary.json'
    try:
        summary = write_summary(
            summary_path, scenario, flight['duration_s'], updates, topics, wall_s,
            interrupted=interrupted,
            staging_time_s=flight['staging_time_s'], cutoff_time_s=flight['cutoff_time_s'],
            orbit_nmi=flight['orbit_nmi'], stopped_by=stopped, cpu_s=cpu_s,
            unaccounted=missing, events=events, domain_id=lease.domain_id, run_id=run_id,
            shm_cleaned=shm_cleaned, failure=failure,
            estimator=estimator_options or {}, bag=str(bag_path),
            bag_files=[str(p) for p in pipeline.bag_parts()],
            recording=recording_entry, **looped,
            **({'hosts': network.summary()} if network else {}), **source.summary)
        summary_note = f'{summary_path} with all {len(updates)} estimate updates'
    except OSError as err:
        summary = None
        summary_note = f'{summary_path} could not be written ({err.strerror})'
    print(estimate_table(updates))
    for line in event_lines(events):
        print(line)
    loss = traffic.loss_line(topics)
    if loss is not None:
        print(f'warning: {loss}', file=sys.stderr)
    if stopped_short is not None:
        until = stopped_short['until_s']
        kept = ('no complete vehicle bus' if until is None
                else f'the vehicle bus up to t = {until:.1f} s')
        raise RunError(
            f'the recording stopped short ({stopped_short["reason"]}) on {disk_of(out_dir)}: '
            f'{bag_path} keeps {kept} of {flight["duration_s"]:.1f} s '
            f'({stopped_short["bytes"]} bytes); {summary_note}')
    if summary is None:
        raise RunError(summary_note)
    if failure is not None:
        raise RunError(f'{failure}: the flight ended at t = {flight["duration_s"]:.1f} s; kept '
                       f'{summary_note}, the bag {bag_path} ({len(recording.messages)} '
                       f'messages) and its figures', summary)
    restarted = sorted({e['node'] for e in pipeline.events if e['event'] == 'restarted'})
    if restarted:
        raise RunError(f'node {", ".join(restarted)} died during the flight and was restarted; '
                       f'the flight went on to t = {flight["duration_s"]:.1f} s; kept '
                       f'{summary_note} (events), the bag {bag_path} and its figures', summary)
    return summary


def _read_recording(bag_path: Path, stopped_short: bool) -> Bag:
    """The run's bag with its split parts; one that stopped short is read as far as it
    goes (its truncation is expected, not warned about), and as empty if not even its
    header was kept."""
    if not stopped_short:
        return read_bag(bag_path)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagWarning)
        try:
            return read_bag(bag_path)
        except BagError:
            return Bag(path=bag_path, messages=[], topics={})


def _sample_resources(sampler: soak.ResourceSampler, pipeline: Pipeline,
                      source_name: str, force: bool = False) -> None:
    """One resource sample of every node but the source (the soak)."""
    def progress(name: str) -> soak.NodeProgress | None:
        counts = (pipeline.recorder_counts() if name == RECORDER[1]
                  else pipeline.node_counts(name))
        if counts is None:
            return None
        if name == RECORDER[1]:
            received = sum(c['received'] for t, c in counts.items() if t.startswith('/'))
        else:
            received = sum(counts['received'].values())
        return soak.NodeProgress(received, counts.get('python_heap_bytes'))

    sampler.sample({n.name: n.popen.pid for n in pipeline.nodes if n.name != source_name},
                   progress, force)


def _wait_for_log(node: processes.NodeProcess, text: str, timeout_s: float = 60.0) -> None:
    """Wait until the node's log has a line with ``text`` and echo that line."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if node.returncode is not None:
            raise RunError(f'node {node.name} failed (exit status {node.returncode}); '
                           f'last log lines:\n{node.log_tail(20)}')
        for line in node.log_tail(50).splitlines():
            if text in line:
                print(f'  {line[line.index(text):]}', flush=True)
                return
        time.sleep(0.05)
    raise RunError(f'node {node.name} did not start within {timeout_s:.0f} s')


def _last_clock_stamp_s(recording: Bag) -> float:
    """The last /clock stamp of a bag (s), the flight time reached; 0 without one."""
    return max((m.log_time_ns for m in recording if m.topic == bus.CLOCK.name),
               default=0) / 1e9


def _wait_for_flight(pipeline: Pipeline, source: processes.NodeProcess, what: str,
                     sample: Callable[[], None] | None = None,
                     stop: OrderlyStop | None = None) -> Progress:
    """Supervise the nodes until the source is done, showing the progress; ``sample``
    the resources meanwhile. Raises Interrupted when ``stop`` is requested. Returns the
    progress, to show what the nodes finish after the source."""
    progress = Progress(pipeline.counts_dir / f"{bus.NODE_NAMES['central_ivhm']}.json",
                        central_updates_file(pipeline.counts_dir))
    while source.returncode is None:
        if stop is not None:
            stop.check()
        pipeline.supervise(done=source)
        progress.show()
        if sample is not None:
            sample()
        time.sleep(0.2)
    progress.show()
    if source.returncode != 0:
        print(f'warning: {what} died (exit status {source.returncode}); last log lines:\n'
              f'{source.log_tail(20)}', file=sys.stderr, flush=True)
        raise RunError(f'{what} ({source.name}) died (exit status {source.returncode})')
    return progress


def central_updates_file(counts_dir: Path) -> Path:
    """Where the central node appends its updates (one JSON line each) during a run."""
    return counts_dir / f"{bus.NODE_NAMES['central_ivhm']}.updates.jsonl"


class Progress:
    """Live progress from the central node's files: the vehicle time diagnosed so far
    (its counts file, every PROGRESS_PERIOD_S of vehicle time) with the real-time factor
    since the first sample, and every estimate update with its alert levels (the lines it
    appends to its updates file)."""

    PROGRESS_PERIOD_S = 30.0

    def __init__(self, counts_file: Path, updates_file: Path):
        self._counts_file = counts_file
        self._updates_file = updates_file
        self._read_to = 0                                 # bytes of the updates file shown
        self._first: tuple[float, float] | None = None   # (wall, vehicle time) of the first
        self._shown_t = -math.inf

    def show(self) -> None:
        t = (traffic.read_counts(self._counts_file) or {}).get('newest_stamp_s')
        if t is not None:
            now = time.monotonic()
            if self._first is None:
                self._first = (now, t)
            if t >= self._shown_t + self.PROGRESS_PERIOD_S:
                self._shown_t = t
                elapsed = now - self._first[0]
                rtf = f'  ({(t - self._first[1]) / elapsed:.1f}x real time)' if elapsed > 0 else ''
                print(f'  flight time {t:6.1f} s{rtf}', flush=True)
        for update, levels in self._new_updates():
            print(f'    estimate t={update.t:.1f} s ' + ' '.join(
                f'{f}={update.estimate[f]:.3f}+-{update.sigma[f]:.2g} {levels[f]}'
                for f in bus.FAULTS), flush=True)

    def _new_updates(self) -> list:
        try:
            with self._updates_file.open('rb') as file:
                file.seek(self._read_to)
                data = file.read()
        except FileNotFoundError:
            return []
        complete = data[:data.rfind(b'\n') + 1]
        self._read_to += len(complete)
        updates = []
        for line in complete.decode('utf-8', errors='replace').splitlines():
            try:
                updates.append(read_update_line(line))
            except (ValueError, TypeError, KeyError):
                continue   # a line cut short by a full disk: the summary reports it
        return updates


def _wait_for_drain(pipeline: Pipeline, source: processes.NodeProcess,
                    read_topics: Callable[[], dict[str, dict]]) -> None:
    """Wait until every consumer and the recorder have received everything that was
    published (:func:`traffic.drained`, from the counts files the nodes rewrite while they
    change). If the counts stop changing for DRAIN_QUIET_S without balancing, samples were
    lost: go on; the summary counts the loss from the nodes' final counts, and that one
    figure is what the console and the warning say (:func:`traffic.loss_line`)."""
    deadline = time.monotonic() + DRAIN_TIMEOUT_S
    last, quiet_since = None, time.monotonic()
    while time.monotonic() < deadline:
        pipeline.supervise(done=source)
        topics = read_topics()
        if traffic.drained(topics):
            return
        # /diagnostics keeps coming: only the counted topics tell whether data still flow.
        counted = {t.name: topics[t.name] for t in traffic.COUNTED_TOPICS}
        if counted != last:
            last, quiet_since = counted, time.monotonic()
        elif time.monotonic() - quiet_since > DRAIN_QUIET_S:
            return
        time.sleep(DRAIN_POLL_S)
    raise RunError(f'the pipeline did not drain within {DRAIN_TIMEOUT_S:.0f} s')
