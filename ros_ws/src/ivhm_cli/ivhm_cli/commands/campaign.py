"""``ivhm campaign FILE``: a Monte Carlo campaign of offline flights on Dask
(docs/campaigns.md)."""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from ivhm_cli.interrupts import Interrupted, OrderlyStop
from ivhm_cli.options import (BadInput, add_estimator_option, estimator_options, integer,
                              program)

HELP = 'Monte Carlo campaign of offline flights on Dask'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('file', metavar='FILE', help='campaign file (YAML, see campaigns/)')
    parser.add_argument('--flights', type=integer(1), default=None,
                        help="number of flights (default: the file's)")
    parser.add_argument('--workers', type=integer(1), default=2,
                        help='worker processes of the local Dask cluster')
    parser.add_argument('--scheduler', metavar='ADDRESS', default=None,
                        help='an existing Dask scheduler (tcp://HOST:PORT) instead of a '
                             'local cluster')
    parser.add_argument('--out', metavar='DIR', default=None,
                        help='writes DIR/flights.jsonl and DIR/campaign.json '
                             '(default: runs/campaigns/NAME)')
    parser.add_argument('--seed', type=integer(0), default=None,
                        help="campaign seed (default: the file's)")
    parser.add_argument('--resume', action='store_true',
                        help='complete the campaign in DIR without repeating a flight')
    add_estimator_option(parser)


def needs_ros(args: argparse.Namespace) -> bool:
    return False


def main(args: argparse.Namespace) -> int:
    """A Monte Carlo campaign of offline flights on Dask (progress on stderr)."""
    from ivhm_cli.campaigns.anomaly import anomaly_table
    from ivhm_cli.campaigns.runner import SpecMismatch, run_campaign
    from ivhm_cli.campaigns.spec import load_campaign
    from ivhm_cli.campaigns.statistics import onset_table, statistics_table, tail_table
    campaign = load_campaign(args.file)
    options = estimator_options(args)
    if args.seed is not None:
        campaign = dataclasses.replace(campaign, seed=args.seed)
    if args.scheduler is not None and not args.scheduler.startswith(('tcp://', 'tls://')):
        raise BadInput(f'--scheduler {args.scheduler}: expected tcp://HOST:PORT')
    out = Path(args.out) if args.out else Path('runs', 'campaigns', campaign.name)
    # Explicitly, SIGINT too: a process started in the background by a shell inherits
    # SIGINT ignored, and Python then installs no KeyboardInterrupt for it.
    with OrderlyStop(program()) as stop:
        try:
            summary = run_campaign(campaign, out, flights=args.flights, workers=args.workers,
                                   scheduler=args.scheduler, resume=args.resume,
                                   estimator=options, stop=stop,
                                   progress=lambda line: print(line, file=sys.stderr,
                                                               flush=True))
        except SpecMismatch as bad:
            raise BadInput(str(bad)) from None
        except Interrupted as interrupt:   # the cluster is closed, the flights are kept
            print(f'{program()}: interrupted: the finished flights are kept in '
                  f'{out / "flights.jsonl"}; --resume completes the campaign', file=sys.stderr)
            return interrupt.exit_status
    for table in (statistics_table, onset_table, tail_table):
        print(table(summary), end='\n\n')
    if any(part['kinds'] or part['false_alarms']['fault_free']['flights_alarmed']
           for part in summary['anomalies'].values()):
        print(anomaly_table(summary['anomalies']))
    print(f"{summary['flights']} flights in {summary['wall_s']:.1f} s on {summary['workers']} "
          f"worker{'s' if summary['workers'] != 1 else ''} "
          f"({summary['flights_per_min']:.1f} flights/min)")
    print(f'flights:   {out / "flights.jsonl"}')
    print(f'campaign:  {out / "campaign.json"}')
    return stop.exit_status   # a stop asked for once the last flight was in: still 130 / 143
