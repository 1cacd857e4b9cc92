"""What the commands share on the command line: the bad-input exception (exit status 2),
the parser that raises it, argument types, the ``--estimator`` and ``--live`` options, the
shipped default scenario and the refusal to start nodes under ROS 2 security."""
from __future__ import annotations

import argparse
import os
import sys
from importlib import resources
from pathlib import Path

#: The default flight (``run``, ``node``, ``bench``): the shipped scenarios/paper.yaml.
DEFAULT_SCENARIO = Path(str(resources.files('ivhm_cli') / 'scenarios' / 'paper.yaml'))


class BadInput(Exception):
    """Bad input: exit status 2 with this one-line message."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise BadInput(message)


def program() -> str:
    """The name the command was invoked by (``ivhm``, or ``ivhm.py`` from a checkout), for
    its messages."""
    name = Path(sys.argv[0]).name
    return 'ivhm' if name in ('', '__main__.py') else name


def non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def integer(minimum: int):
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


def positive_duration(duration_s: float | None) -> None:
    """``--duration`` given as 0 (the type allows it, a flight of 0 s is no flight)."""
    if duration_s is not None and duration_s <= 0:
        raise BadInput(f'--duration: must be > 0, got {duration_s:g}')


def port(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f'expected a TCP port 1..65535, got {text!r}')
    return int(text)


def add_live_option(parser: argparse.ArgumentParser) -> None:
    from ivhm_bag.live import DEFAULT_PORT
    parser.add_argument('--live', metavar='PORT', nargs='?', type=port, const=DEFAULT_PORT,
                        default=None, help=f'serve the flight to Foxglove (WebSocket on '
                                           f'127.0.0.1, port {DEFAULT_PORT} by default)')


def add_estimator_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--estimator', metavar='KEY=VALUE', action='append', default=[],
                        help='a central-node estimator parameter, e.g. mode=persistent '
                             '(repeatable; modes: window, persistent, monotone)')


def estimator_options(args: argparse.Namespace) -> dict:
    """The central-node estimator parameters of ``--estimator KEY=VALUE`` (BadInput if bad)."""
    from ivhm_cli.estimator_options import EstimatorOptionError, parse_estimator_options
    try:
        return parse_estimator_options(args.estimator)
    except EstimatorOptionError as bad:
        raise BadInput(str(bad)) from None


def refuse_ros_security(command: str) -> None:
    """Refuse (BadInput) to start ROS nodes when the environment asks for ROS 2 security.

    The PyPI Fast DDS wheels are built without DDS-Security, so with ROS_SECURITY_ENABLE
    (or ROS_SECURITY_STRATEGY=Enforce) the nodes would run unsecured or not at all: never
    fail open silently. Any ROS_SECURITY_ENABLE value but unset, '', 'false' or '0' counts,
    as rcl itself would read 'True' as off while the user meant on."""
    enable = os.environ.get('ROS_SECURITY_ENABLE', '').strip()
    strategy = os.environ.get('ROS_SECURITY_STRATEGY', '').strip()
    asked = [f'{name}={value}' for name, value, on in (
        ('ROS_SECURITY_ENABLE', enable, enable.lower() not in ('', 'false', '0')),
        ('ROS_SECURITY_STRATEGY', strategy, strategy.lower() == 'enforce')) if on]
    if asked:
        raise BadInput(f'{" and ".join(asked)}: {command} refused: the PyPI Fast DDS of this '
                       f'environment has no DDS-Security (SROS2), so the nodes would run '
                       f'unsecured; unset it to run without security')
