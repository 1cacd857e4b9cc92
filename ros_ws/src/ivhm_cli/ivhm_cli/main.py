"""The ``ivhm`` entry point: one subcommand per module of :mod:`ivhm_cli.commands`.

Exit status 0 on success, 2 on bad input (one line naming what is wrong), 130 / 143 when
stopped by SIGINT / SIGTERM (``run`` and ``replay`` first write what was flown), 1 otherwise.
"""
from __future__ import annotations

import importlib
import signal
import sys

from ascent_sim.scenario import ScenarioError
from ivhm_cli.commands import COMMANDS
from ivhm_cli.interrupts import StopNow, exit_status
from ivhm_cli.options import BadInput, Parser, program, refuse_ros_security

DESCRIPTION = 'IVHM command line: run, node, replay, report, bench, campaign.'


def parser() -> Parser:
    """The command line: each subcommand's arguments from its module."""
    top = Parser(prog=program(), description=DESCRIPTION)
    sub = top.add_subparsers(dest='command', required=True, parser_class=Parser)
    for name in COMMANDS:
        command = importlib.import_module(f'ivhm_cli.commands.{name}')
        arguments = sub.add_parser(name, help=command.HELP)
        command.add_arguments(arguments)
        arguments.set_defaults(command_module=command)
    return top


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        if args.command_module.needs_ros(args):
            refuse_ros_security(args.command)
        return args.command_module.main(args)
    except (BadInput, ScenarioError) as bad:
        print(f'{program()}: error: {bad}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:   # before or after an orderly-stop scope
        print(f'{program()}: interrupted', file=sys.stderr)
        return exit_status(signal.SIGINT)
    except StopNow as now:
        return now.exit_status
    except Exception as failure:  # one line, not a traceback, for every other failure
        print(f'{program()}: failed: {failure}', file=sys.stderr)
        return 1
