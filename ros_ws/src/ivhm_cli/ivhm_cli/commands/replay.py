"""``ivhm replay BAG``: the recorded vehicle bus, byte for byte, through fresh health and
central nodes; ``--loop N`` the soak (docs/soak.md)."""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ascent_sim.scenario import Scenario
from ivhm_common import bus
from ivhm_cli.options import (BadInput, add_estimator_option, add_live_option,
                              estimator_options, integer, non_negative, program)

HELP = 'replay the vehicle bus of a recorded flight through fresh health and central nodes'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', metavar='BAG', help='flight.mcap of a run')
    parser.add_argument('--rate', type=non_negative, default=0.0,
                        help='real-time factor (0 = as fast as the pipeline allows)')
    parser.add_argument('--out', metavar='DIR', default=str(Path('runs', 'replay')),
                        help='writes DIR/replay.mcap and DIR/summary.json')
    add_estimator_option(parser)
    add_live_option(parser)
    parser.add_argument('--loop', metavar='N', type=integer(1), default=1,
                        help='replay the bus N times back to back through the same nodes '
                             '(the soak: memory and CPU per node sampled, every loop\'s '
                             'estimates compared with the first\'s)')


def needs_ros(args: argparse.Namespace) -> bool:
    return True


def main(args: argparse.Namespace) -> int:
    from ivhm_bag.bag import BagError, BagWarning, read_bag
    from ivhm_bag.playback import bus_messages, original_summary, recorded_run_id
    from ivhm_cli.flight.distributed import fly
    from ivhm_cli.flight.nodes import player
    from ivhm_cli.results import provenance
    bag_path, out = Path(args.bag), Path(args.out)
    estimator = estimator_options(args)
    if (out / 'replay.mcap').resolve() == bag_path.resolve() or (
            (out / 'summary.json').resolve() == (bag_path.parent / 'summary.json').resolve()
            and (out / 'summary.json').exists()):
        raise BadInput(f'--out {out}: the bag\'s own directory, whose files the replay would '
                       f'overwrite')
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagWarning)   # reported below, one line each
        try:
            recording = read_bag(bag_path)
            replayed = bus_messages(recording)
        except BagError as bad:
            raise BadInput(str(bad)) from None
    if not replayed:
        raise BadInput(f'{bag_path}: no vehicle-bus messages '
                       f'({", ".join(t.name for t in bus.BUS_TOPICS)}) to replay')
    for problem in recording.problems:
        print(f'{program()}: warning: {bag_path}: {problem}; replaying the {len(replayed)} '
              f'readable bus messages', file=sys.stderr)
    flown = provenance.flown_scenario(recording, bag_path)
    if flown is None:
        flown = provenance.FlownScenario(
            Scenario(name=original_summary(bag_path).get('scenario') or 'unknown'), '', '', '')
        print(f'{program()}: note: no scenario for {bag_path} (neither in the bag nor from the '
              f'summary.json next to it): the seeded faults are shown as 0', file=sys.stderr)
    scenario = flown.scenario
    print(f'replaying {bag_path}: scenario {scenario.name!r}'
          + (f' ({flown.source})' if flown.source else ''), flush=True)
    records = provenance.bag_records(
        'replay', scenario.name, flown.yaml, flown.source,
        provenance.estimator_settings(estimator), rate=args.rate,
        replayed_bag=str(bag_path.resolve()),
        replayed_version=recording.metadata.get(provenance.RUN_RECORD, {}).get('version', ''))
    source = player(bag_path, args.rate, recording.problems, flown.source or None,
                    args.loop, run_id=recorded_run_id(replayed))
    return fly(source, scenario, out, estimator, records, live_port=args.live)
