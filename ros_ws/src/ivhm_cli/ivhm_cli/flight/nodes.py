"""The nodes of a flight: the module each runs and its parameters, the source of the
vehicle bus (the simulator of ``run``, the player of ``replay``), which nodes the launcher
restarts, and the order they stop in when the launcher dies."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ivhm_common import bus, monitors

RECORDER = ('ivhm_bag.recorder_node', 'recorder')
#: The Foxglove live view (``--live``): outside the counted data path.
LIVE_VIEW = ('ivhm_bag.live_node', 'live_view')
#: The subsystem health monitors (their records), which the launcher restarts when they die.
HEALTH_NODES = tuple((m.node, m.name) for m in monitors.MONITORS)
#: The central node; restarted when it dies, it estimates again once its windows refill.
CENTRAL_NODE = ('central_ivhm.central_node', 'central_ivhm')
#: The prognosis (mission management) on the central node's estimates.
PROGNOSIS_NODE = ('ascent_prognosis.prognosis_node', 'ascent_prognosis')
#: Every node of a ``run`` flight by name, the simulator last.
NODES = (RECORDER[1], *(name for _, name in HEALTH_NODES), CENTRAL_NODE[1], PROGNOSIS_NODE[1],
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
#: When the launcher dies, each node stops itself this long after noticing (s): the bus
#: source at once, the recorder last (:mod:`ivhm_common.lifeline`); any other node between.
SOURCE_STOP_DELAY_S = 0.0
NODE_STOP_DELAY_S = 0.2
RECORDER_STOP_DELAY_S = 0.4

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
    # Absolute paths: the nodes run in their log folder, not in the user's directory.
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


def node_launch(name: str, source: Source, bag_path: Path) -> tuple[str, dict]:
    """Module and parameters of node ``name`` of a flight (the recorder, a health node,
    the central node or ``source``), for :meth:`Pipeline.start` and ``ivhm node``."""
    if name == RECORDER[1]:
        return RECORDER[0], {'output': str(bag_path)}
    if name == source.name:   # on the sample stamps, never on /clock
        return source.module, {'use_sim_time': False, 'expected_subscribers': BUS_SUBSCRIBERS,
                               **source.params}
    module = {n: m for m, n in (*HEALTH_NODES, CENTRAL_NODE, PROGNOSIS_NODE)}[name]
    record = {m.name: m for m in monitors.MONITORS}.get(name)
    return module, ({**({} if record is None else record.parameters),
                     **({'output_subscribers': OUTPUT_SUBSCRIBERS[name]}
                        if name in OUTPUT_SUBSCRIBERS else {})})


RESTARTABLE = frozenset((*(name for _, name in HEALTH_NODES), CENTRAL_NODE[1], PROGNOSIS_NODE[1],
                         RECORDER[1]))
MAX_RESTARTS = 3
