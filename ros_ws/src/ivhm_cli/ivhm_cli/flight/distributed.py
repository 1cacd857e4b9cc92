"""The distributed flight of ``ivhm run`` and ``ivhm replay``: every node in its own process
on an isolated ROS domain, the recorder first, the bus source last once every subscriber
has matched (again per loop of a soak), the nodes stopped once the pipeline has drained,
and summary.json of whatever was flown (docs/data_path.md)."""
from __future__ import annotations

import contextlib
import json
import time
from functools import partial
from pathlib import Path

from ascent_sim.scenario import Scenario
from ivhm_bag.bag import counts_path, reserve_path
from ivhm_common import bus
from ivhm_cli.flight import netns, processes, soak
from ivhm_cli.flight.assembly import Ending, summarise
from ivhm_cli.flight.nodes import (CENTRAL_NODE, LIVE_VIEW, NODES, PROGNOSIS_NODE, RECORDER,
                                   Source, node_launch)
from ivhm_cli.flight.pipeline import Pipeline, RunError
from ivhm_cli.flight.progress import central_updates_file, prognosis_file
from ivhm_cli.flight.waits import wait_for_drain, wait_for_flight, wait_for_log
from ivhm_cli.interrupts import Interrupted, OrderlyStop
from ivhm_offline.flight import sensor_parameters


def fly(source: Source, scenario: Scenario, out: Path, estimator: dict, records: dict,
        **network) -> int:
    """The distributed flight of ``run`` and ``replay`` with its console lines: the bag,
    summary.json and the figures; SIGINT or SIGTERM stop it in order (exit 130 or 143
    after writing them). ``network``: :func:`run_distributed`'s network options."""
    from ivhm_cli.options import program
    from ivhm_cli.results.report import write_report
    with OrderlyStop(program()) as stop:
        try:
            summary = run_distributed(source, scenario, out, estimator, records, stop=stop,
                                      **network)
        except RunError as failed:   # the figures of what was done, but of a bag cut by a full disk
            if failed.summary is not None and 'reason' not in failed.summary['recording']:
                write_report(out / source.bag_name, out / 'figures', scenario)
            raise
        if 'soak' in summary:
            print(soak.soak_table(summary['soak']))
        if summary['interrupted']:
            print(f"interrupted after {summary['duration_s']:.1f} s of flight: "
                  f"{len(summary['updates'])} estimate updates", flush=True)
        print(f"lost samples: {summary['lost']}   wall time: {summary['wall_s']:.1f} s")
        for node, host in summary.get('hosts', {}).items():
            print(f"host:      {node} on {host['host']} ({host['address']})")
        print(f'recording: {out / source.bag_name}')
        print(f'summary:   {out / "summary.json"}', flush=True)
        paths = write_report(out / source.bag_name, out / 'figures', scenario)
        print(f'figures:   {out / "figures"} ({", ".join(p.name for p in paths)})')
    return stop.exit_status


def run_distributed(source: Source, scenario: Scenario, out_dir: Path,
                    estimator_options: dict | None = None, records: dict | None = None,
                    hosts: bool = False, partition: netns.Partition | None = None,
                    stop: OrderlyStop | None = None, live_port: int | None = None) -> dict:
    """Run the pipeline on ``source``'s bus; writes the bag and summary.json in ``out_dir``,
    prints the estimate table and returns the summary. ``estimator_options``: the central
    node's estimator parameters (``--estimator``). ``records``: what the bag says about the
    run (:func:`ivhm_cli.results.provenance.bag_records`), kept in ``bag_records.json`` for the
    recorder. ``hosts``: each node in its own network namespace (:mod:`ivhm_cli.flight.netns`),
    where ``partition`` can cut one. When ``stop`` is requested during the flight, the
    source is stopped, what it published drains to every consumer, and the summary is of
    what was flown, with ``"interrupted": true``. ``live_port``: serve the flight to
    Foxglove on that port (:mod:`ivhm_bag.live_node`)."""
    out_dir = Path(out_dir).resolve()   # the nodes' parameters: absolute paths
    out_dir.mkdir(parents=True, exist_ok=True)
    logs = out_dir / 'logs'
    bag_path = out_dir / source.bag_name
    counts_dir = out_dir / 'counts'
    updates_file = central_updates_file(counts_dir)
    parts = list(out_dir.glob(f'{bag_path.stem}_*{bag_path.suffix}'))
    for stale in (bag_path, counts_path(bag_path), out_dir / 'summary.json', updates_file,
                  prognosis_file(counts_dir),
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
                if name == PROGNOSIS_NODE[1]:
                    params['progress_file'] = str(prognosis_file(counts_dir))
                if name == RECORDER[1]:
                    params['metadata_file'] = str(records_file)
                pipeline.start(module, name, name != RECORDER[1], **params)
            sample = (partial(_sample_resources, sampler, pipeline, source.name)
                      if sampler is not None else None)
            # One loop at a time: a source running loops ahead of the nodes would overrun
            # the bus topics' history (bus.BUS_QOS_DEPTH: a few flights).
            if live_port is not None:
                live_node = pipeline.start(*LIVE_VIEW, counted=False, port=live_port)
                wait_for_log(live_node, 'live view on ')
            for loop in range(source.loops):
                if source.loops > 1:
                    print(f'  loop {loop + 1} of {source.loops}', flush=True)
                module, params = node_launch(source.name, source, bag_path)
                # The recorder records /clock, and in a paced flight every node started
                # keeps its time by a subscription of its own: all matched before the first.
                params['expected_clock_subscribers'] = 1 + (sum(
                    n.name != source.name for n in pipeline.nodes) if pipeline.use_sim_time else 0)
                source_node = pipeline.start(module, source.name, **params)
                progress = wait_for_flight(pipeline, source_node, source.what, sample, stop)
                wait_for_drain(pipeline, source_node, read_topics)
                progress.show()   # the updates of the windows the nodes finished after the source
                if sample is not None:
                    sample(force=True)
        except Interrupted:
            interrupted = True
            if source_node is not None:   # what it published still reaches every consumer
                source_node.stop()
                wait_for_drain(pipeline, source_node, read_topics)
        except RunError as died:   # the summary of what was done is written all the same
            failure = str(died)
            if source_node is not None:
                source_node.stop()
        finally:
            cpu_s = {node.name: node.cpu_s() for node in pipeline.nodes}
            stopped = processes.stop_all(pipeline.nodes)
            for part in pipeline.bag_parts():   # what a killed recorder left
                reserve_path(part).unlink(missing_ok=True)
    end = Ending(pipeline, source_node, stopped, cpu_s, time.monotonic() - wall_start,
                 interrupted, failure)
    return summarise(source, scenario, out_dir, end, estimator_options, partition, sampler,
                     domain_id=lease.domain_id, run_id=run_id, shm_cleaned=shm_cleaned,
                     **({'hosts': network.summary()} if network else {}))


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
