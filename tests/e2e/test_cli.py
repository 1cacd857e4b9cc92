"""Bad input to every subcommand of ``scripts/ivhm.py``, run as a user runs it: exit status
2, exactly one line on stderr naming the field or file, no traceback, and nothing written
where a good result would go (README, "Command line").
"""
from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from helpers import ROOT

SCRIPT = ROOT / 'scripts' / 'ivhm.py'
PAPER = ROOT / 'scenarios' / 'paper.yaml'

#: Scenario files that are bad, with what the one-line message must name besides the file.
BAD_SCENARIOS = {
    'malformed YAML': ('name: x\nfaults: {thrust_loss: 1.0\n', ['malformed YAML']),
    'unknown fault': ('faults:\n  thrust_los: 1.0\n', ['faults', 'thrust_los']),
    'non-numeric value': ('faults:\n  drag_increase: lots\n', ['faults.drag_increase']),
    'negative value': ('faults:\n  thrust_loss: -1.0\n', ['faults.thrust_loss']),
    'onset beyond the duration': (
        'duration: 100.0\nfaults:\n  drag_increase: {value: 3.0, onset: 150.0}\n',
        ['faults.drag_increase.onset', 'duration']),
    'thrust loss over 100 %': ('faults:\n  thrust_loss: 150.0\n', ['faults.thrust_loss']),
    'noise without a seed': ('noise: {}\n', ['noise.seed']),
}
#: Bad options of ``run`` (with and without --offline): arguments, what the message names.
BAD_RUN_OPTIONS = {
    'unknown option': (['--bogus'], ['--bogus']),
    'negative duration': (['--duration', '-1'], ['--duration']),
    'zero duration': (['--duration', '0'], ['--duration']),
    'non-numeric duration': (['--duration', 'long'], ['--duration', 'long']),
    'non-numeric rate': (['--rate', 'abc'], ['--rate', 'abc']),
    'negative rate': (['--rate', '-2'], ['--rate']),
    'missing scenario file': (['--scenario', '{tmp}/absent.yaml'], ['absent.yaml']),
    'unknown estimator parameter': (['--estimator', 'healing=1'], ['--estimator healing']),
    'unknown estimator mode': (['--estimator', 'mode=kalman'], ['mode', 'kalman']),
    'non-numeric estimator value': (['--estimator', 'window_samples=many'],
                                    ['window_samples', 'many']),
    'estimator option without a value': (['--estimator', 'mode'], ['KEY=VALUE']),
    'live view port 0': (['--live', '0'], ['--live', '0']),
    'non-numeric live view port': (['--live', 'web'], ['--live', 'web']),
}
#: Bags that cannot be read, for ``replay`` and ``report``.
BAD_BAGS = ('missing', 'directory', 'not MCAP', 'empty', 'unreadable')
#: Environments asking for ROS 2 security, and the settings the refusal must name.
SECURITY_ENVIRONMENTS = {
    'enable': ({'ROS_SECURITY_ENABLE': 'true'}, ['ROS_SECURITY_ENABLE=true']),
    'enable, Enforce': ({'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': 'Enforce'},
                        ['ROS_SECURITY_ENABLE=true', 'ROS_SECURITY_STRATEGY=Enforce']),
    'enable, Permissive': ({'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': 'Permissive'},
                           ['ROS_SECURITY_ENABLE=true']),
    'enable as True': ({'ROS_SECURITY_ENABLE': 'True'}, ['ROS_SECURITY_ENABLE=True']),
    'Enforce alone': ({'ROS_SECURITY_STRATEGY': 'Enforce'}, ['ROS_SECURITY_STRATEGY=Enforce']),
}


@dataclass
class Case:
    """One invocation: arguments ({tmp} = the case's own directory), what the message must
    name ({tmp} allowed), where a good result would have gone, extra environment."""

    args: list[str]
    needles: list[str]
    outputs: list[str] = field(default_factory=lambda: ['{tmp}/out'])
    env: dict[str, str] = field(default_factory=dict)
    setup: str | None = None           # a bad bag to make: one of BAD_BAGS
    skip: str | None = None


def _cases() -> dict[str, Case]:
    cases: dict[str, Case] = {}
    for mode, extra in (('run', []), ('run --offline', ['--offline'])):
        for name, (_, needles) in BAD_SCENARIOS.items():
            cases[f'{mode}: {name}'] = Case(
                ['run', *extra, '--scenario', f'{{tmp}}/{_slug(name)}.yaml', '--duration', '1',
                 '--out', '{tmp}/out'], [f'{_slug(name)}.yaml', *needles])
        for name, (args, needles) in BAD_RUN_OPTIONS.items():
            cases[f'{mode}: {name}'] = Case(['run', *extra, *args, '--out', '{tmp}/out'], needles)
    unreadable_skip = ('running as root: chmod 000 does not stop root from reading'
                       if os.geteuid() == 0 else None)
    for command in ('replay', 'report'):
        for what in BAD_BAGS:
            cases[f'{command}: {what} bag'] = Case(
                [command, '{tmp}/flight.mcap', '--out', '{tmp}/out'], ['{tmp}/flight.mcap'],
                setup=what, skip=unreadable_skip if what == 'unreadable' else None)
        cases[f'{command}: unknown option'] = Case(
            [command, '{tmp}/flight.mcap', '--bogus', '--out', '{tmp}/out'], ['--bogus'],
            setup='not MCAP')
        cases[f'{command}: no bag'] = Case([command, '--out', '{tmp}/out'], ['BAG'])
    cases['replay: non-numeric rate'] = Case(
        ['replay', '{tmp}/flight.mcap', '--rate', 'abc', '--out', '{tmp}/out'], ['--rate', 'abc'],
        setup='not MCAP')
    cases['replay: unknown estimator mode'] = Case(
        ['replay', '{tmp}/flight.mcap', '--estimator', 'mode=kalman', '--out', '{tmp}/out'],
        ['mode', 'kalman'], setup='not MCAP')
    cases['report: bad scenario'] = Case(
        ['report', '{tmp}/flight.mcap', '--scenario', '{tmp}/unknown-fault.yaml', '--out',
         '{tmp}/out'], ['unknown-fault.yaml', 'thrust_los'], setup='not MCAP')
    for name, (args, needles) in (('negative duration', (['--duration', '-1'], ['--duration'])),
                                  ('zero duration', (['--duration', '0'], ['--duration'])),
                                  ('non-numeric duration', (['--duration', 'x'], ['--duration'])),
                                  ('unknown option', (['--bogus'], ['--bogus'])),
                                  ('bad scenario', (['--scenario', '{tmp}/negative-value.yaml'],
                                                    ['negative-value.yaml', 'thrust_loss']))):
        cases[f'bench: {name}'] = Case(['bench', *args, '--out', '{tmp}/out'], needles)
    cases['run: partition without --netns'] = Case(
        ['run', '--partition', 'gnc_hm:60:3', '--out', '{tmp}/out'], ['--partition', '--netns'])
    cases['run: partition without SECONDS'] = Case(
        ['run', '--netns', '--partition', 'gnc_hm:60', '--out', '{tmp}/out'],
        ['--partition', 'gnc_hm:60', 'NODE:START:SECONDS'])
    cases['run: partition of no node'] = Case(
        ['run', '--netns', '--partition', 'gnc:60:3', '--out', '{tmp}/out'],
        ['--partition', "'gnc'", 'gnc_hm'])
    cases['run: netns offline'] = Case(
        ['run', '--netns', '--offline', '--out', '{tmp}/out'], ['--netns', '--offline'],
        skip='not root: --netns is refused first' if os.geteuid() != 0 else None)
    cases['run: netns not root'] = Case(
        ['run', '--netns', '--out', '{tmp}/out'], ['--netns', 'root'],
        skip='running as root' if os.geteuid() == 0 else None)
    for name, (args, needles) in {
            'unknown node': (['bogus'], ["'bogus'", 'gnc_hm']),
            'scenario for a health node': (['gnc_hm', '--scenario', str(PAPER)],
                                           ['--scenario', 'gnc_hm']),
            'duration for a health node': (['gnc_hm', '--duration', '10'],
                                           ['--duration', 'gnc_hm']),
            'bad scenario': (['ascent_sim', '--scenario', '{tmp}/negative-value.yaml'],
                             ['negative-value.yaml', 'thrust_loss']),
            'domain out of range': (['gnc_hm', '--domain', '300'], ['--domain', '300']),
            'estimator for a health node': (['gnc_hm', '--estimator', 'mode=persistent'],
                                            ['--estimator', 'gnc_hm']),
            'unknown estimator mode': (['central_ivhm', '--estimator', 'mode=kalman'],
                                       ['mode', 'kalman'])}.items():
        cases[f'node: {name}'] = Case(['node', *args, '--out', '{tmp}/out'], needles)
    cases['no subcommand'] = Case([], ['command'], outputs=[])
    cases['unknown subcommand'] = Case(['fly'], ['fly'], outputs=[])
    # ROS 2 security asked for: the commands that start nodes refuse before anything starts.
    for name, (env, named) in SECURITY_ENVIRONMENTS.items():
        for command in (['run', '--duration', '1'], ['replay', '{tmp}/flight.mcap'],
                        ['bench', '--duration', '1']):
            cases[f'{command[0]}: security {name}'] = Case(
                [*command, '--out', '{tmp}/out'], [*named, 'DDS-Security', 'unsecured'],
                env=env, setup='not MCAP' if command[0] == 'replay' else None)
    return cases


def _slug(name: str) -> str:
    return name.replace(' ', '-').replace('%', 'pct')


CASES = _cases()


@dataclass
class Result:
    tmp: Path
    returncode: int
    stdout: str
    stderr: str


def _invoke(case: Case, tmp: Path) -> Result:
    tmp.mkdir(parents=True)
    for name, (text, _) in BAD_SCENARIOS.items():
        (tmp / f'{_slug(name)}.yaml').write_text(text)
    bag = tmp / 'flight.mcap'
    if case.setup == 'directory':
        bag.mkdir()
    elif case.setup == 'not MCAP':
        bag.write_text('name: not a bag\n')
    elif case.setup == 'empty':
        bag.write_bytes(b'')
    elif case.setup == 'unreadable':
        bag.write_bytes(b'\x89MCAP0\r\n')
        bag.chmod(0)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith('ROS_SECURITY')}
    env.update(case.env)
    done = subprocess.run([sys.executable, str(SCRIPT), *(a.format(tmp=tmp) for a in case.args)],
                          capture_output=True, text=True, env=env, cwd=tmp, timeout=120)
    return Result(tmp, done.returncode, done.stdout, done.stderr)


@pytest.fixture(scope='module')
def results(tmp_path_factory) -> dict[str, Result]:
    """Every case's result: bad input is rejected before any node starts, so each takes only
    the start-up of the script, and the cases run concurrently (each its own process and
    directory) to be checked one by one."""
    base = tmp_path_factory.mktemp('cli')
    runnable = {name: case for name, case in CASES.items() if case.skip is None}
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {name: pool.submit(_invoke, case, base / f'case{i}')
                   for i, (name, case) in enumerate(runnable.items())}
        return {name: future.result() for name, future in futures.items()}


@pytest.mark.parametrize('name', CASES)
def test_bad_input_is_exit_status_2_with_one_line_naming_it(results, name):
    case = CASES[name]
    if case.skip:
        pytest.skip(case.skip)
    result = results[name]
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert 'Traceback' not in result.stderr + result.stdout
    assert lines[0].startswith('ivhm.py: error: '), lines[0]
    for needle in case.needles:
        assert needle.format(tmp=result.tmp) in lines[0], f'{needle!r} not in {lines[0]!r}'
    # Nothing written where a good result would go: no directory, no summary, no bag.
    for output in case.outputs:
        assert not Path(output.format(tmp=result.tmp)).exists(), output


def test_security_setting_does_not_stop_the_offline_run(tmp_path):
    """run --offline starts no ROS node: a security setting has nothing to fail open."""
    env = dict(os.environ, ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce')
    done = subprocess.run([sys.executable, str(SCRIPT), 'run', '--offline', '--duration', '1',
                           '--out', str(tmp_path / 'out')],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / 'out' / 'summary.json').is_file()


def test_security_off_values_are_not_refused():
    """ROS_SECURITY_ENABLE=false (or empty) is no request for security."""
    from ivhm_cli.options import BadInput, refuse_ros_security
    with pytest.MonkeyPatch.context() as mp:
        for value in ('', 'false', 'FALSE', '0'):
            mp.setenv('ROS_SECURITY_ENABLE', value)
            mp.setenv('ROS_SECURITY_STRATEGY', 'Permissive')
            refuse_ros_security('run')   # no exception
        mp.setenv('ROS_SECURITY_ENABLE', 'true')
        with pytest.raises(BadInput, match='ROS_SECURITY_ENABLE=true'):
            refuse_ros_security('run')
