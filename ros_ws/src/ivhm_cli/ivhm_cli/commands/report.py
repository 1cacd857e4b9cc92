"""``ivhm report BAG|CAMPAIGN_DIR``: the figures (PNG) and report.html of a recorded
flight, or the figures of a campaign."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ascent_sim.scenario import load_scenario
from ivhm_cli.options import BadInput, program

HELP = 'figures (PNG) of a recorded flight or a campaign'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', metavar='BAG|CAMPAIGN_DIR',
                        help='flight.mcap (or replay.mcap) of a run, or a campaign\'s --out '
                             'folder')
    parser.add_argument('--out', metavar='DIR', default=None,
                        help='where the PNG files go (default: BAG\'s directory/figures, '
                             'CAMPAIGN_DIR/figures)')
    parser.add_argument('--scenario', metavar='FILE', default=None,
                        help='scenario of the seeded faults (default: the scenario the bag '
                             'records, else the scenario_file of the summary.json next to BAG)')


def needs_ros(args: argparse.Namespace) -> bool:
    return False


def main(args: argparse.Namespace) -> int:
    """PNG figures and the HTML summary of a recorded flight; the seeded faults from
    --scenario, else from the scenario the bag flew (:func:`provenance.flown_scenario`)."""
    from ivhm_bag.bag import BagError
    from ivhm_cli.results.provenance import flown_scenario
    from ivhm_cli.results.report import load_flight, save_report
    bag_path = Path(args.bag)
    if bag_path.is_dir() and not (bag_path / 'metadata.yaml').exists() \
            and not any(bag_path.glob('*.mcap')):   # a bag directory, else a campaign's
        return _report_campaign(bag_path, args.out)
    out = Path(args.out) if args.out is not None else bag_path.parent / 'figures'
    given = load_scenario(args.scenario) if args.scenario is not None else None
    try:
        flight = load_flight(bag_path)
    except BagError as bad:
        raise BadInput(str(bad)) from None
    if given is not None:
        scenario, origin = given, args.scenario
    elif (flown := flown_scenario(flight.bag, bag_path)) is not None:
        scenario, origin = flown.scenario, flown.origin
    else:
        scenario = None
    paths = save_report(flight, out, scenario)
    if scenario is not None:
        print(f'seeded faults: scenario {scenario.name!r} ({origin})')
    else:
        print(f'{program()}: note: no scenario for {bag_path} (--scenario, the bag\'s own '
              f'record, or the scenario_file of the summary.json next to it): figures without '
              f'the seeded faults', file=sys.stderr)
    print(f'figures:   {out} ({", ".join(p.name for p in paths)})')
    return 0


def _report_campaign(campaign_dir: Path, out: str | None) -> int:
    """PNG figures of the campaign whose flights.jsonl and campaign.json are in the folder."""
    from ivhm_cli.campaigns.report import write_campaign_report
    missing = [n for n in ('campaign.json', 'flights.jsonl') if not (campaign_dir / n).exists()]
    if missing:
        raise BadInput(f'{campaign_dir}: no {missing[0]} (a campaign folder holds '
                       f'flights.jsonl and campaign.json; a flight\'s report takes its .mcap)')
    out_dir = Path(out) if out is not None else campaign_dir / 'figures'
    paths = write_campaign_report(campaign_dir, out_dir)
    print(f'figures:   {out_dir} ({", ".join(p.name for p in paths)})')
    return 0
