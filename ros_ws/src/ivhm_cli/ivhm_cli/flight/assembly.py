"""The summary of a distributed flight, once its nodes are stopped: their counts and the
bag (or, where the bag stopped short, the central node's own record) made into
summary.json and the console tables, and the one line of RunError for a flight that did
not end well (a node's death or restart, a recording stopped short)."""
from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

from ascent_sim.scenario import Scenario
from ivhm_bag.bag import Bag, BagError, BagWarning, read_bag
from ivhm_common import bus
from ivhm_cli.flight import netns, processes, soak
from ivhm_cli.flight.nodes import Source
from ivhm_cli.flight.pipeline import Pipeline, RunError
from ivhm_cli.flight.progress import central_updates_file
from ivhm_cli.flight.resources import disk_of
from ivhm_cli.results import traffic
from ivhm_cli.results.summary import (estimate_table, event_lines, input_events_from_bag,
                                      prognosis_from_bag, prognosis_table, updates_from_bag,
                                      updates_from_file, write_summary)


@dataclass(frozen=True)
class Ending:
    """How the flight of one run ended: its nodes, stopped."""

    pipeline: Pipeline
    #: The source's process (None if it never started).
    source_node: processes.NodeProcess | None
    #: How each node was stopped ('SIGINT', ..., 'exited'), by name.
    stopped: dict[str, str]
    #: CPU seconds of each node, read before the stop (None where gone already).
    cpu_s: dict[str, float | None]
    wall_s: float
    interrupted: bool
    #: What ended the flight early (a node's death), one line.
    failure: str | None


def summarise(source: Source, scenario: Scenario, out_dir: Path, end: Ending,
              estimator_options: dict | None = None,
              partition: netns.Partition | None = None,
              sampler: soak.ResourceSampler | None = None, **facts: object) -> dict:
    """Write ``out_dir``/summary.json of the flight that ``end`` ended, print its tables and
    return it; RunError where it did not end well. ``facts``: further summary entries."""
    pipeline, source_node, stopped = end.pipeline, end.source_node, end.stopped
    cpu_s, wall_s, interrupted, failure = dict(end.cpu_s), end.wall_s, end.interrupted, end.failure
    bag_path = out_dir / source.bag_name
    updates_file = central_updates_file(out_dir / 'counts')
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
    recording = read_recording(bag_path, stopped_short is not None or failure is not None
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
    flight = {'duration_s': last_clock_stamp_s(recording), 'staging_time_s': None,
              'cutoff_time_s': None, 'orbit_nmi': None, **(flight or {})}
    prognosis = prognosis_from_bag(recording)
    outcome = (None if interrupted else flight['outcome'] if 'outcome' in flight
               else scenario_outcome(scenario))
    summary_path = out_dir / 'summary.json'
    try:
        summary = write_summary(
            summary_path, scenario, flight['duration_s'], updates, topics, wall_s,
            interrupted=interrupted,
            staging_time_s=flight['staging_time_s'], cutoff_time_s=flight['cutoff_time_s'],
            orbit_nmi=flight['orbit_nmi'], prognosis=prognosis, outcome=outcome,
            stopped_by=stopped, cpu_s=cpu_s,
            unaccounted=missing, events=events, failure=failure,
            estimator=estimator_options or {}, bag=str(bag_path),
            bag_files=[str(p) for p in pipeline.bag_parts()],
            recording=recording_entry, **looped, **facts, **source.summary)
        summary_note = f'{summary_path} with all {len(updates)} estimate updates'
    except OSError as err:
        summary = None
        summary_note = f'{summary_path} could not be written ({err.strerror})'
    print(estimate_table(updates))
    print(prognosis_table(prognosis, outcome))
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


def scenario_outcome(scenario: Scenario) -> dict | None:
    """The outcome of a replayed bag: its scenario flown again (the simulator's truth does
    not depend on the sensor noise, which the GN&C does not fly on)."""
    from ascent_sim.outcome import flight_outcome
    from ascent_sim.simulator import simulate
    return flight_outcome(simulate(scenario))


def read_recording(bag_path: Path, stopped_short: bool) -> Bag:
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


def last_clock_stamp_s(recording: Bag) -> float:
    """The last /clock stamp of a bag (s), the flight time reached; 0 without one."""
    return max((m.log_time_ns for m in recording if m.topic == bus.CLOCK.name),
               default=0) / 1e9
