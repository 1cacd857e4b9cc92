"""``ivhm node NAME``: one node of a flight in the foreground on this host, for
deployments across machines (docs/multi_host.md)."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ascent_sim.scenario import load_scenario
from ivhm_common import bus
from ivhm_cli.options import (DEFAULT_SCENARIO, BadInput, add_estimator_option,
                              estimator_options, non_negative, positive_duration, program)

HELP = 'one node of a flight on this host (deployment across machines: docs/multi_host.md)'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('name', metavar='NAME',
                        help='recorder, a health node (e.g. gnc_hm), central_ivhm or ascent_sim')
    parser.add_argument('--domain', type=int, default=None,
                        help='ROS domain of the flight (default: ROS_DOMAIN_ID, else 0)')
    parser.add_argument('--peers', metavar='HOST,...', default=None,
                        help='the other hosts (ROS_STATIC_PEERS), where multicast does not pass')
    parser.add_argument('--scenario', default=None,
                        help='simulator: the flight; central_ivhm: its sensor noise '
                             '(default: the shipped scenarios/paper.yaml)')
    parser.add_argument('--duration', type=non_negative, default=None,
                        help='simulator only: end the flight early (s)')
    parser.add_argument('--rate', type=non_negative, default=None,
                        help='simulator only: real-time factor (0, the default: full speed)')
    parser.add_argument('--out', metavar='DIR', default=str(Path('runs', 'node')),
                        help='recorder: DIR/flight.mcap; every node: DIR/counts/NAME.json')
    add_estimator_option(parser)


def needs_ros(args: argparse.Namespace) -> bool:
    return True


def main(args: argparse.Namespace) -> int:
    """Run one node of a flight in the foreground (this process becomes the node)."""
    from ivhm_cli.flight import processes
    from ivhm_cli.flight.nodes import NODES, node_launch, simulator
    if args.name not in NODES:
        raise BadInput(f'node {args.name!r}: not a node of a flight (nodes: {", ".join(NODES)})')
    positive_duration(args.duration)
    simulator_node = args.name == bus.NODE_NAMES['ascent_sim']
    if not simulator_node and (args.duration is not None or args.rate is not None):
        raise BadInput(f'--duration and --rate: only for the simulator '
                       f'({bus.NODE_NAMES["ascent_sim"]}), not {args.name}')
    if args.scenario is not None and not simulator_node and args.name != 'central_ivhm':
        raise BadInput(f'--scenario: only for the simulator and central_ivhm, not {args.name}')
    scenario_file = Path(args.scenario or DEFAULT_SCENARIO)
    scenario = load_scenario(scenario_file)   # bad input before the node
    if args.estimator and args.name != 'central_ivhm':
        raise BadInput(f'--estimator: only for central_ivhm, not {args.name}')
    domain = args.domain if args.domain is not None else int(os.environ.get('ROS_DOMAIN_ID') or 0)
    if not 0 <= domain <= 232:
        raise BadInput(f'--domain: must be 0..232, got {domain}')
    out = Path(args.out).resolve()
    source = simulator(scenario_file, args.duration, args.rate or 0.0)
    module, params = node_launch(args.name, source, out / 'flight.mcap')
    if args.name == 'central_ivhm':   # told the sensors of the bus it diagnoses
        from ivhm_offline.flight import sensor_parameters
        params.update(sensor_parameters(scenario), **estimator_options(args))
    if args.name != 'recorder':
        params['counts_file'] = str(out / 'counts' / f'{args.name}.json')
    (out / 'counts').mkdir(parents=True, exist_ok=True)
    peers = [p for p in (args.peers or '').split(',') if p]
    env = {**processes.node_env(domain), **processes.network_env(peers)}
    command = processes.node_command(module, params)   # on the sample stamps, not /clock
    print(f'{program()}: {args.name} on ROS domain {domain}, discovery '
          f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}'
          + (f', peers {env["ROS_STATIC_PEERS"]}' if peers else ''), file=sys.stderr, flush=True)
    os.execve(command[0], command, env)
