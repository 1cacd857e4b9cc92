#!/usr/bin/env python3
"""IVHM command line: run, node, replay, report, bench, campaign.

Exit status 0 on success, 2 on bad input (one line naming what is wrong), 130 / 143 when
stopped by SIGINT / SIGTERM (``run`` and ``replay`` first write what was flown), 1 otherwise.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from ascent_sim.scenario import Scenario, ScenarioError, load_scenario
from ivhm_common import bus
from ivhm_app.interrupts import StopNow, exit_status

ROOT = Path(__file__).resolve().parent.parent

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


def _loops(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {text}')
    return value


def refuse_ros_security(command: str) -> None:
    """Refuse (BadInput) to start ROS nodes when the environment asks for ROS 2 security.

    The PyPI Fast DDS wheels are built without DDS-Security, so with ROS_SECURITY_ENABLE
    (or ROS_SECURITY_STRATEGY=Enforce) the nodes would run unsecured or not at all: never
    fail open silently. Any ROS_SECURITY_ENABLE value but unset, '', 'false' or '0' counts,
    as rcl itself would read 'True' as off while the user meant on."""
    import os
    enable = os.environ.get('ROS_SECURITY_ENABLE', '').strip()
    strategy = os.environ.get('ROS_SECURITY_STRATEGY', '').strip()
    asked = [f'{name}={value}' for name, value, on in (
        ('ROS_SECURITY_ENABLE', enable, enable.lower() not in ('', 'false', '0')),
        ('ROS_SECURITY_STRATEGY', strategy, strategy.lower() == 'enforce')) if on]
    if asked:
        raise BadInput(f'{" and ".join(asked)}: {command} refused: the PyPI Fast DDS of this '
                       f'environment has no DDS-Security (SROS2), so the nodes would run '
                       f'unsecured; unset it to run without security')


def _estimator_options(args) -> dict:
    """The central-node estimator parameters of ``--estimator KEY=VALUE`` (BadInput if bad)."""
    from ivhm_app.estimator_options import EstimatorOptionError, parse_estimator_options
    try:
        return parse_estimator_options(args.estimator)
    except EstimatorOptionError as bad:
        raise BadInput(str(bad)) from None


def _port(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f'expected a TCP port 1..65535, got {text!r}')
    return int(text)


def _add_live_option(parser: argparse.ArgumentParser) -> None:
    from ivhm_bag.live import DEFAULT_PORT
    parser.add_argument('--live', metavar='PORT', nargs='?', type=_port, const=DEFAULT_PORT,
                        default=None, help=f'serve the flight to Foxglove (WebSocket on '
                                           f'127.0.0.1, port {DEFAULT_PORT} by default)')


def _add_estimator_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--estimator', metavar='KEY=VALUE', action='append', default=[],
                        help='a central-node estimator parameter, e.g. mode=persistent '
                             '(repeatable; modes: window, persistent, monotone)')


def cmd_run(args) -> int:
    scenario = load_scenario(args.scenario)
    if args.duration is not None and args.duration <= 0:
        raise BadInput(f'--duration: must be > 0, got {args.duration:g}')
    estimator = _estimator_options(args)
    out = Path(args.out)
    partition = _network_options(args)
    if args.offline:
        from ivhm_app.offline import run_offline
        from ivhm_app.summary import estimate_table, update_record, write_summary
        start = time.monotonic()
        result = run_offline(scenario, args.duration, estimator)
        updates = [update_record(u, scenario) for u in result.updates]
        flight = result.flight
        write_summary(out / 'summary.json', scenario, float(flight.t[-1]), updates, {},
                      time.monotonic() - start, estimator=estimator,
                      staging_time_s=flight.staging_time_s,
                      cutoff_time_s=flight.cutoff_time_s,
                      orbit_nmi=list(flight.final_orbit_nmi) if flight.cutoff_time_s else None)
        print(estimate_table(updates))
        print(f'summary:   {out / "summary.json"}')
        return 0
    from ivhm_app.launcher import simulator
    from ivhm_app.provenance import bag_records, estimator_settings
    scenario_file = Path(args.scenario).resolve()
    records = bag_records('run', scenario.name, scenario_file.read_text(encoding='utf-8'),
                          str(scenario_file), estimator_settings(estimator),
                          duration_s=args.duration, rate=args.rate)
    return _fly_distributed(simulator(scenario_file, args.duration, args.rate), scenario,
                            out, estimator, records, hosts=args.netns, partition=partition,
                            live_port=args.live)


def _fly_distributed(source, scenario: Scenario, out: Path, estimator: dict,
                     records: dict, **network) -> int:
    """The distributed flight of ``run`` and ``replay``: the bag, summary.json and the
    figures; SIGINT or SIGTERM stop it in order (exit 130 or 143 after writing them)."""
    from ivhm_app.interrupts import OrderlyStop
    from ivhm_app.launcher import RunError, run_distributed
    from ivhm_app.report import write_report
    with OrderlyStop() as stop:
        try:
            summary = run_distributed(source, scenario, out, estimator, records, stop=stop,
                                      **network)
        except RunError as failed:   # the figures of what was done, but of a bag cut by a full disk
            if failed.summary is not None and 'reason' not in failed.summary['recording']:
                write_report(out / source.bag_name, out / 'figures', scenario)
            raise
        if 'soak' in summary:
            from ivhm_app.soak import soak_table
            print(soak_table(summary['soak']))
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


def _network_options(args):
    """Check ``run``'s --netns and --partition; the partition (or None)."""
    from ivhm_app import netns
    from ivhm_app.launcher import NODES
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


def cmd_node(args) -> int:
    """Run one node of a flight in the foreground (this process becomes the node)."""
    import os
    from ivhm_app import processes
    from ivhm_app.launcher import NODES, node_launch, simulator
    if args.name not in NODES:
        raise BadInput(f'node {args.name!r}: not a node of a flight (nodes: {", ".join(NODES)})')
    if args.duration is not None and args.duration <= 0:
        raise BadInput(f'--duration: must be > 0, got {args.duration:g}')
    simulator_node = args.name == bus.NODE_NAMES['ascent_sim']
    if not simulator_node and (args.duration is not None or args.rate is not None):
        raise BadInput(f'--duration and --rate: only for the simulator '
                       f'({bus.NODE_NAMES["ascent_sim"]}), not {args.name}')
    if args.scenario is not None and not simulator_node and args.name != 'central_ivhm':
        raise BadInput(f'--scenario: only for the simulator and central_ivhm, not {args.name}')
    scenario = load_scenario(args.scenario or DEFAULT_SCENARIO)   # bad input before the node
    if args.estimator and args.name != 'central_ivhm':
        raise BadInput(f'--estimator: only for central_ivhm, not {args.name}')
    domain = args.domain if args.domain is not None else int(os.environ.get('ROS_DOMAIN_ID') or 0)
    if not 0 <= domain <= 232:
        raise BadInput(f'--domain: must be 0..232, got {domain}')
    out = Path(args.out).resolve()
    source = simulator(Path(args.scenario or DEFAULT_SCENARIO), args.duration, args.rate or 0.0)
    module, params = node_launch(args.name, source, out / 'flight.mcap')
    if args.name == 'central_ivhm':   # told the sensors of the bus it diagnoses
        from ivhm_app.offline import sensor_parameters
        params.update(sensor_parameters(scenario), **_estimator_options(args))
    if args.name != 'recorder':
        params['counts_file'] = str(out / 'counts' / f'{args.name}.json')
    (out / 'counts').mkdir(parents=True, exist_ok=True)
    peers = [p for p in (args.peers or '').split(',') if p]
    env = {**processes.node_env(domain), **processes.network_env(peers)}
    command = processes.node_command(module, params)   # on the sample stamps, not /clock
    print(f'ivhm.py: {args.name} on ROS domain {domain}, discovery '
          f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}'
          + (f', peers {env["ROS_STATIC_PEERS"]}' if peers else ''), file=sys.stderr, flush=True)
    os.chdir(processes.ROOT)
    os.execve(command[0], command, env)


def cmd_replay(args) -> int:
    """Replay the bus of a recorded flight through fresh health and central nodes."""
    import warnings
    from ivhm_bag.bag import BagError, BagWarning, read_bag
    from ivhm_bag.playback import bus_messages, original_summary, recorded_run_id
    bag_path, out = Path(args.bag), Path(args.out)
    estimator = _estimator_options(args)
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
        print(f'ivhm.py: warning: {bag_path}: {problem}; replaying the {len(replayed)} '
              f'readable bus messages', file=sys.stderr)
    from ivhm_app import provenance
    original = original_summary(bag_path)
    scenario = provenance.recorded_scenario(recording)
    if scenario is not None:
        recorded = recording.metadata[provenance.SCENARIO_RECORD]
        scenario_yaml, scenario_source = recorded['yaml'], recorded.get('source', '')
    else:
        scenario = _recorded_scenario(original)
        if scenario is not None:
            scenario_source = original['scenario_file']
            scenario_yaml = Path(scenario_source).read_text(encoding='utf-8')
    if scenario is None:
        scenario = Scenario(name=original.get('scenario') or 'unknown')
        scenario_yaml, scenario_source = '', ''
        print(f'ivhm.py: note: no scenario for {bag_path} (neither in the bag nor from the '
              f'summary.json next to it): the seeded faults are shown as 0', file=sys.stderr)
    print(f'replaying {bag_path}: scenario {scenario.name!r}'
          + (f' ({scenario_source})' if scenario_source else ''), flush=True)
    from ivhm_app.launcher import player
    records = provenance.bag_records(
        'replay', scenario.name, scenario_yaml, scenario_source,
        provenance.estimator_settings(estimator), rate=args.rate,
        replayed_bag=str(bag_path.resolve()),
        replayed_version=recording.metadata.get(provenance.RUN_RECORD, {}).get('version', ''))
    source = player(bag_path, args.rate, recording.problems, scenario_source or None,
                    args.loop, run_id=recorded_run_id(replayed))
    return _fly_distributed(source, scenario, out, estimator, records, live_port=args.live)


def _recorded_scenario(original: dict) -> Scenario | None:
    """The scenario of the run that recorded a bag (its summary.json's ``scenario_file``,
    if that still loads under the recorded name), or None."""
    if not original.get('scenario_file'):
        return None
    try:
        scenario = load_scenario(original['scenario_file'])
    except ScenarioError:
        return None
    return scenario if scenario.name == original.get('scenario') else None


def cmd_report(args) -> int:
    """PNG figures and the HTML summary of a recorded flight; the seeded faults from
    --scenario, else from the scenario the bag records, else from the scenario file of the
    summary.json beside it."""
    from ivhm_bag.bag import BagError
    from ivhm_bag.playback import original_summary
    from ivhm_app.provenance import recorded_scenario
    from ivhm_app.report import load_flight, save_report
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
    elif (scenario := recorded_scenario(flight.bag)) is not None:
        origin = 'recorded in the bag'
    else:
        scenario, origin = _recorded_scenario(original_summary(bag_path)), 'summary.json'
    paths = save_report(flight, out, scenario)
    if scenario is not None:
        print(f'seeded faults: scenario {scenario.name!r} ({origin})')
    else:
        print(f'ivhm.py: note: no scenario for {bag_path} (--scenario, the bag\'s own record, '
              f'or the scenario_file of the summary.json next to it): figures without the '
              f'seeded faults', file=sys.stderr)
    print(f'figures:   {out} ({", ".join(p.name for p in paths)})')
    return 0


def _report_campaign(campaign_dir: Path, out: str | None) -> int:
    """PNG figures of the campaign whose flights.jsonl and campaign.json are in the folder."""
    from ivhm_app.campaign_report import write_campaign_report
    missing = [n for n in ('campaign.json', 'flights.jsonl') if not (campaign_dir / n).exists()]
    if missing:
        raise BadInput(f'{campaign_dir}: no {missing[0]} (a campaign folder holds '
                       f'flights.jsonl and campaign.json; a flight\'s report takes its .mcap)')
    out_dir = Path(out) if out is not None else campaign_dir / 'figures'
    paths = write_campaign_report(campaign_dir, out_dir)
    print(f'figures:   {out_dir} ({", ".join(p.name for p in paths)})')
    return 0


def cmd_bench(args) -> int:
    """Performance figures as one JSON object on stdout (progress on stderr)."""
    import json
    from ivhm_app.bench import run_bench
    if args.duration is not None and args.duration <= 0:
        raise BadInput(f'--duration: must be > 0, got {args.duration:g}')
    print(json.dumps(run_bench(Path(args.scenario), args.duration, Path(args.out)), indent=1))
    return 0


def _integer(minimum: int):
    """An argparse type: a whole number >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f'must be >= {minimum}, got {text}')
        return value
    return parse


def cmd_campaign(args) -> int:
    """A Monte Carlo campaign of offline flights on Dask (progress on stderr)."""
    import dataclasses
    from ivhm_app.campaign import SpecMismatch, run_campaign
    from ivhm_app.campaign_file import load_campaign
    from ivhm_app.campaign_anomaly import anomaly_table
    from ivhm_app.campaign_stats import onset_table, statistics_table, tail_table
    campaign = load_campaign(args.file)
    options = _estimator_options(args)
    if args.seed is not None:
        campaign = dataclasses.replace(campaign, seed=args.seed)
    if args.scheduler is not None and not args.scheduler.startswith(('tcp://', 'tls://')):
        raise BadInput(f'--scheduler {args.scheduler}: expected tcp://HOST:PORT')
    out = Path(args.out) if args.out else ROOT / 'runs' / 'campaigns' / campaign.name

    def stop(signum, _frame):   # close the cluster, keep the flights
        raise KeyboardInterrupt(signum)

    # SIGINT too, explicitly: a process started in the background by a shell inherits
    # SIGINT ignored, and Python then installs no KeyboardInterrupt for it.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, stop)
    try:
        summary = run_campaign(campaign, out, flights=args.flights, workers=args.workers,
                               scheduler=args.scheduler, resume=args.resume,
                               estimator=options,
                               progress=lambda line: print(line, file=sys.stderr, flush=True))
    except SpecMismatch as bad:
        raise BadInput(str(bad)) from None
    except KeyboardInterrupt as interrupt:
        print(f'ivhm.py: interrupted: the finished flights are kept in {out / "flights.jsonl"};'
              f' --resume completes the campaign', file=sys.stderr)
        return exit_status(interrupt.args[0] if interrupt.args else signal.SIGINT)
    for table in (statistics_table, onset_table, tail_table):
        print(table(summary), end='\n\n')
    if any(part['kinds'] or part['false_alarms']['fault_free']['flights_alarmed']
           for part in summary['anomalies'].values()):
        print(anomaly_table(summary['anomalies']))
    print(f"{summary['flights']} flights in {summary['wall_s']:.1f} s on {summary['workers']} "
          f"worker{'s' if summary['workers'] != 1 else ''} ({summary['flights_per_min']:.1f} flights/min)")
    print(f'flights:   {out / "flights.jsonl"}')
    print(f'campaign:  {out / "campaign.json"}')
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
    _add_estimator_option(run)
    _add_live_option(run)
    run.add_argument('--netns', action='store_true',
                     help='each node on its own host: a network namespace (root only), UDP only')
    run.add_argument('--partition', metavar='NODE:START:SECONDS', default=None,
                     help='with --netns: cut NODE\'s link at vehicle time START for SECONDS '
                          'of wall time')
    run.set_defaults(func=cmd_run)
    node = sub.add_parser('node', help='one node of a flight on this host (deployment across '
                                       'machines: docs/multi_host.md)')
    node.add_argument('name', metavar='NAME',
                      help='recorder, a health node (e.g. gnc_hm), central_ivhm or ascent_sim')
    node.add_argument('--domain', type=int, default=None,
                      help='ROS domain of the flight (default: ROS_DOMAIN_ID, else 0)')
    node.add_argument('--peers', metavar='HOST,...', default=None,
                      help='the other hosts (ROS_STATIC_PEERS), where multicast does not pass')
    node.add_argument('--scenario', default=None,
                      help=f'simulator: the flight; central_ivhm: its sensor noise '
                           f'(default: {DEFAULT_SCENARIO.relative_to(ROOT)})')
    node.add_argument('--duration', type=_non_negative, default=None,
                      help='simulator only: end the flight early (s)')
    node.add_argument('--rate', type=_non_negative, default=None,
                      help='simulator only: real-time factor (0, the default: full speed)')
    node.add_argument('--out', metavar='DIR', default=str(ROOT / 'runs' / 'node'),
                      help='recorder: DIR/flight.mcap; every node: DIR/counts/NAME.json')
    _add_estimator_option(node)
    node.set_defaults(func=cmd_node)
    replay = sub.add_parser('replay', help='replay the vehicle bus of a recorded flight '
                                           'through fresh health and central nodes')
    replay.add_argument('bag', metavar='BAG', help='flight.mcap of a run')
    replay.add_argument('--rate', type=_non_negative, default=0.0,
                        help='real-time factor (0 = as fast as the pipeline allows)')
    replay.add_argument('--out', metavar='DIR', default=str(ROOT / 'runs' / 'replay'),
                        help='writes DIR/replay.mcap and DIR/summary.json')
    _add_estimator_option(replay)
    _add_live_option(replay)
    replay.add_argument('--loop', metavar='N', type=_loops, default=1,
                        help='replay the bus N times back to back through the same nodes '
                             '(the soak: memory and CPU per node sampled, every loop\'s '
                             'estimates compared with the first\'s)')
    replay.set_defaults(func=cmd_replay)
    report = sub.add_parser('report', help='figures (PNG) of a recorded flight or a campaign')
    report.add_argument('bag', metavar='BAG|CAMPAIGN_DIR',
                        help='flight.mcap (or replay.mcap) of a run, or a campaign\'s --out folder')
    report.add_argument('--out', metavar='DIR', default=None,
                        help='where the PNG files go (default: BAG\'s directory/figures, '
                             'CAMPAIGN_DIR/figures)')
    report.add_argument('--scenario', metavar='FILE', default=None,
                        help='scenario of the seeded faults (default: the scenario_file of the '
                             'summary.json next to BAG)')
    report.set_defaults(func=cmd_report)
    bench = sub.add_parser('bench', help='performance figures (JSON on stdout): distributed '
                                         'with recording against offline')
    bench.add_argument('--duration', type=_non_negative, default=None,
                       help='end the flight early (s; default: to engine cut-off)')
    bench.add_argument('--scenario', default=str(DEFAULT_SCENARIO))
    bench.add_argument('--out', metavar='DIR', default=str(ROOT / 'runs' / 'bench'),
                       help='where the benchmark run leaves its bag, logs and summary')
    bench.set_defaults(func=cmd_bench)
    campaign = sub.add_parser('campaign', help='Monte Carlo campaign of offline flights on Dask')
    campaign.add_argument('file', metavar='FILE', help='campaign file (YAML, see campaigns/)')
    campaign.add_argument('--flights', type=_integer(1), default=None,
                          help="number of flights (default: the file's)")
    campaign.add_argument('--workers', type=_integer(1), default=2,
                          help='worker processes of the local Dask cluster')
    campaign.add_argument('--scheduler', metavar='ADDRESS', default=None,
                          help='an existing Dask scheduler (tcp://HOST:PORT) instead of a '
                               'local cluster')
    campaign.add_argument('--out', metavar='DIR', default=None,
                          help='writes DIR/flights.jsonl and DIR/campaign.json '
                               '(default: runs/campaigns/NAME)')
    campaign.add_argument('--seed', type=_integer(0), default=None,
                          help="campaign seed (default: the file's)")
    campaign.add_argument('--resume', action='store_true',
                          help='complete the campaign in DIR without repeating a flight')
    _add_estimator_option(campaign)
    campaign.set_defaults(func=cmd_campaign)
    try:
        args = parser.parse_args(argv)
        if args.command in ('replay', 'bench', 'node') or (args.command == 'run'
                                                           and not args.offline):
            refuse_ros_security(args.command)
        return args.func(args)
    except (BadInput, ScenarioError) as bad:
        print(f'ivhm.py: error: {bad}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:   # before or after an orderly-stop scope
        print('ivhm.py: interrupted', file=sys.stderr)
        return exit_status(signal.SIGINT)
    except StopNow as now:
        return now.exit_status
    except Exception as failure:  # one line, not a traceback, for every other failure
        print(f'ivhm.py: failed: {failure}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
