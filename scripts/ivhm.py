#!/usr/bin/env python3
"""IVHM command line (CONTRACT.md): run, replay, report, bench.

Exit status 0 on success, 2 on bad input (one line naming what is wrong), 1 otherwise.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / 'scripts')] + [str(p) for p in sorted((ROOT / 'ros_ws' / 'src').iterdir())]

from ascent_sim.scenario import ScenarioError, load_scenario  # noqa: E402

DEFAULT_SCENARIO = ROOT / 'scenarios' / 'paper.yaml'


class BadInput(Exception):
    """Bad input: exit status 2 with this one-line message."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise BadInput(message)


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def cmd_run(args) -> int:
    scenario = load_scenario(args.scenario)
    if args.duration is not None and args.duration <= 0:
        raise BadInput(f'--duration: must be > 0, got {args.duration:g}')
    out = Path(args.out)
    if args.offline:
        from ivhm_app.offline import run_offline
        from ivhm_app.summary import estimate_table, update_record, write_summary
        start = time.monotonic()
        result = run_offline(scenario, args.duration)
        updates = [update_record(u, scenario) for u in result.updates]
        flight = result.flight
        write_summary(out / 'summary.json', scenario, float(flight.t[-1]), updates, {},
                      time.monotonic() - start, staging_time_s=flight.staging_time_s,
                      cutoff_time_s=flight.cutoff_time_s,
                      orbit_nmi=list(flight.final_orbit_nmi) if flight.cutoff_time_s else None)
        print(estimate_table(updates))
    else:
        from ivhm_app.launcher import run_distributed
        summary = run_distributed(Path(args.scenario), scenario, out, args.duration, args.rate)
        print(f"lost samples: {summary['lost']}   wall time: {summary['wall_s']:.1f} s")
        print(f'recording: {out / "flight.mcap"}')
    print(f'summary:   {out / "summary.json"}')
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog='ivhm.py', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True, parser_class=Parser)
    run = sub.add_parser('run', help='fly a scenario through the distributed nodes')
    run.add_argument('--scenario', default=str(DEFAULT_SCENARIO))
    run.add_argument('--duration', type=_non_negative, default=None, help='end the flight early (s)')
    run.add_argument('--rate', type=_non_negative, default=0.0,
                     help='real-time factor (0 = as fast as the pipeline allows)')
    run.add_argument('--out', default=str(ROOT / 'runs' / 'latest'))
    run.add_argument('--offline', action='store_true', help='same computation in one process, no ROS')
    run.set_defaults(func=cmd_run)
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except (BadInput, ScenarioError) as bad:
        print(f'ivhm.py: error: {bad}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('ivhm.py: interrupted', file=sys.stderr)
        return 1
    except Exception as failure:  # one line, not a traceback, for every other failure
        print(f'ivhm.py: failed: {failure}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
