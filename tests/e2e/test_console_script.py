"""The ``ivhm`` console script that ``make setup`` installs: its help and every
subcommand's, and the same results as ``scripts/ivhm.py`` (the same entry point), each run
from a directory of its own, away from the checkout."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import IVHM, ROOT, cli_env

CONSOLE_SCRIPT = Path(sys.executable).parent / 'ivhm'
COMMANDS = ('run', 'node', 'replay', 'report', 'bench', 'campaign')
#: Each invocation: (program name in its messages, command line).
INVOCATIONS = {'console script': ('ivhm', [str(CONSOLE_SCRIPT)]),
               'scripts/ivhm.py': ('ivhm.py', [sys.executable, str(IVHM)])}


def invoke(how: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*INVOCATIONS[how][1], *args], capture_output=True, text=True,
                          cwd=cwd, env=cli_env(), timeout=300)


def test_the_console_script_is_installed_in_the_environment():
    assert CONSOLE_SCRIPT.is_file()
    assert 'ivhm_cli.main' in CONSOLE_SCRIPT.read_text()


@pytest.mark.parametrize('command', [None, *COMMANDS])
def test_help_of_the_command_line_and_of_every_subcommand(command, tmp_path):
    args = ['--help'] if command is None else [command, '--help']
    done = invoke('console script', *args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f'usage: ivhm {command or ""}'.rstrip())
    if command is None:   # every subcommand listed
        assert all(name in done.stdout for name in COMMANDS)
    assert done.stderr == ''
    assert list(tmp_path.iterdir()) == []   # help writes nothing


def _same_but_the_program_name(results: dict[str, subprocess.CompletedProcess]) -> None:
    (name_a, a), (name_b, b) = ((INVOCATIONS[how][0], r) for how, r in results.items())
    assert a.returncode == b.returncode
    assert a.stdout.replace(str(ROOT), '') == b.stdout.replace(str(ROOT), '')
    assert a.stderr.replace(f'{name_a}:', 'PROGRAM:') == b.stderr.replace(f'{name_b}:',
                                                                          'PROGRAM:')


def test_bad_input_is_the_same_one_line_from_both(tmp_path):
    results = {}
    for how in INVOCATIONS:
        (tmp_path / how.replace('/', '_')).mkdir()
        results[how] = invoke(how, 'node', 'gnc_hm', '--domain', '300',
                              cwd=tmp_path / how.replace('/', '_'))
    _same_but_the_program_name(results)
    done = results['console script']
    assert done.returncode == 2
    assert done.stderr == 'ivhm: error: --domain: must be 0..232, got 300\n'


def test_an_offline_flight_is_the_same_from_both_and_lands_in_the_working_directory(tmp_path):
    results, summaries = {}, {}
    for how in INVOCATIONS:
        cwd = tmp_path / how.replace('/', '_')
        cwd.mkdir()
        results[how] = invoke(how, 'run', '--offline', '--duration', '1', cwd=cwd)
        assert results[how].returncode == 0, results[how].stderr
        # The default --out: runs/latest under the working directory, not the checkout.
        summary = json.loads((cwd / 'runs' / 'latest' / 'summary.json').read_text())
        summary.pop('wall_s')
        summaries[how] = summary
    _same_but_the_program_name(results)
    assert summaries['console script'] == summaries['scripts/ivhm.py']
    assert summaries['console script']['scenario'] == 'paper'   # the shipped default
    assert 'summary:   runs/latest/summary.json' in results['console script'].stdout
