"""``ivhm run``: a scenario flown through the distributed nodes, or ``--offline`` through
the same cores in one process."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from ascent_sim.scenario import load_scenario
from ivhm_cli.options import (DEFAULT_SCENARIO, BadInput, add_estimator_option,
                              add_live_option, estimator_options, non_negative,
                              positive_duration)

HELP = 'fly a scenario through the distributed nodes'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--scenario', default=str(DEFAULT_SCENARIO))
    parser.add_argument('--duration', type=non_negative, default=None,
                        help='end the flight early (s)')
    parser.add_argument('--rate', type=non_negative, default=0.0,
                        help='real-time factor (0 = as fast as the pipeline allows)')
    parser.add_argument('--out', default=str(Path('runs', 'latest')))
    parser.add_argument('--offline', action='store_true',
                        help='same computation in one process, no ROS')
    add_estimator_option(parser)
    add_live_option(parser)
    parser.add_argument('--netns', action='store_true',
                        help='each node on its own host: a network namespace (root only), '
                             'UDP only')
    parser.add_argument('--partition', metavar='NODE:START:SECONDS', default=None,
                        help='with --netns: cut NODE\'s link at vehicle time START for '
                             'SECONDS of wall time')


def needs_ros(args: argparse.Namespace) -> bool:
    return not args.offline


def main(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    positive_duration(args.duration)
    estimator = estimator_options(args)
    out = Path(args.out)
    partition = _network_options(args)
    if args.offline:
        return _fly_offline(scenario, args.duration, estimator, out)
    from ivhm_cli.flight.distributed import fly
    from ivhm_cli.flight.nodes import simulator
    from ivhm_cli.results.provenance import bag_records, estimator_settings
    scenario_file = Path(args.scenario).resolve()
    records = bag_records('run', scenario.name, scenario_file.read_text(encoding='utf-8'),
                          str(scenario_file), estimator_settings(estimator),
                          duration_s=args.duration, rate=args.rate)
    return fly(simulator(scenario_file, args.duration, args.rate), scenario, out, estimator,
               records, hosts=args.netns, partition=partition, live_port=args.live)


def _fly_offline(scenario, duration_s: float | None, estimator: dict, out: Path) -> int:
    from ivhm_offline.flight import run_offline
    from ivhm_cli.results.summary import (estimate_table, prognosis_table, update_record,
                                          write_summary)
    start = time.monotonic()
    result = run_offline(scenario, duration_s, estimator)
    updates = [update_record(u, scenario) for u in result.updates]
    flight = result.flight
    write_summary(out / 'summary.json', scenario, float(flight.t[-1]), updates, {},
                  time.monotonic() - start, estimator=estimator,
                  staging_time_s=flight.staging_time_s,
                  cutoff_time_s=flight.cutoff_time_s,
                  orbit_nmi=list(flight.final_orbit_nmi) if flight.cutoff_time_s else None,
                  prognosis=result.prognosis, outcome=result.outcome)
    print(estimate_table(updates))
    print(prognosis_table(result.prognosis, result.outcome))
    print(f'summary:   {out / "summary.json"}')
    return 0


def _network_options(args: argparse.Namespace):
    """Check --netns and --partition; the partition (or None)."""
    from ivhm_cli.flight import netns
    from ivhm_cli.flight.nodes import NODES
    partition = None
    if args.partition:
        if not args.netns:
            raise BadInput('--partition: needs --netns (it cuts a node\'s network namespace)')
        try:
            partition = netns.Partition.parse(args.partition)
        except ValueError as bad:
            raise BadInput(f'--partition: {bad}') from None
        if partition.node not in NODES:
            raise BadInput(f'--partition: no node {partition.node!r} (nodes: {", ".join(NODES)})')
    if args.netns:
        if args.offline:
            raise BadInput('--netns: not with --offline (one process, no network)')
        if args.live is not None:
            raise BadInput('--live: not with --netns (the live view runs on the host network)')
        why = netns.unavailable()
        if why:
            raise BadInput(f'--netns: {why}')
    return partition
