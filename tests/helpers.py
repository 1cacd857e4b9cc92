"""What the tests share: the test's own rclpy session, the command-line runner, the Fast
DDS shared-memory clean-up after a SIGKILL. Imported by the tests and by conftest.py."""
from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from ivhm_cli.flight import processes

ROOT = Path(__file__).resolve().parents[1]
IVHM = ROOT / 'scripts' / 'ivhm.py'
SCENARIOS = ROOT / 'scenarios'
#: Longest wait (s) for discovery or delivery: a guard against a hang, not a timing check.
WAIT_LIMIT_S = 60.0
#: Longest run (s) of one command-line invocation, and so of any wait for what a running
#: command prints or writes (a wait also ends, failing, as soon as the command ends).
CLI_LIMIT_S = 600.0


# ----------------------------------------------------------------------------- command line
def cli_env(**extra: str) -> dict[str, str]:
    """The environment of a command-line run: localhost discovery, and no ROS_DOMAIN_ID,
    so that the launcher takes a free domain of its own."""
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', **extra}
    env.pop('ROS_DOMAIN_ID', None)
    return env


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str


class CliProcess:
    """``scripts/ivhm.py ARGS`` running in the background. Its output goes to files, read
    whenever asked: a pipe read only at the end would block the child past 64 kB. One that
    is still running when its test ends (a test that failed while it ran) is stopped by
    conftest.py (:meth:`stop_all`)."""

    running: set[CliProcess] = set()

    def __init__(self, *args: str, cwd: Path = ROOT, env: dict[str, str] | None = None,
                 log_dir: Path | None = None):
        import tempfile
        self._dir = Path(tempfile.mkdtemp(prefix='ivhm-cli-', dir=log_dir))
        self._out = (self._dir / 'stdout').open('w+')
        self._err = (self._dir / 'stderr').open('w+')
        self.popen = subprocess.Popen([sys.executable, str(IVHM), *args], cwd=cwd,
                                      env=cli_env() if env is None else env,
                                      stdin=subprocess.DEVNULL, stdout=self._out,
                                      stderr=self._err, text=True)
        CliProcess.running.add(self)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def stdout(self) -> str:
        return (self._dir / 'stdout').read_text()

    def stderr(self) -> str:
        return (self._dir / 'stderr').read_text()

    def wait(self, timeout_s: float = CLI_LIMIT_S) -> CliResult:
        try:
            self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            pytest.fail(f'ivhm.py did not finish in {timeout_s} s:\n{self.stderr()[-4000:]}',
                        pytrace=False)
        self._close()
        return CliResult(self.popen.returncode, self.stdout(), self.stderr())

    def stop(self) -> None:
        """Stop it as a user would: SIGINT (an orderly stop), then SIGTERM (the second
        signal: at once); SIGKILL only for a command that ignored both."""
        for signum, grace_s in ((signal.SIGINT, WAIT_LIMIT_S), (signal.SIGTERM, 30.0),
                                (signal.SIGKILL, 30.0)):
            if self.popen.poll() is not None:
                break
            self.popen.send_signal(signum)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(grace_s)
        self._close()

    def _close(self) -> None:
        CliProcess.running.discard(self)
        self._out.close()
        self._err.close()

    @classmethod
    def stop_all(cls) -> None:
        """Stop every command still running."""
        for process in list(cls.running):
            process.stop()


def wait_for(cli: CliProcess, condition: Callable[[], bool], what: str,
             timeout_s: float = CLI_LIMIT_S) -> None:
    """Wait until ``condition()`` while a command runs; fails as soon as it ends first."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if cli.poll() is not None:
            pytest.fail(f'ivhm.py ended (exit status {cli.poll()}) before {what}:\n'
                        f'{cli.stderr()[-3000:]}', pytrace=False)
        if time.monotonic() > deadline:
            pytest.fail(f'no {what} after {timeout_s} s:\n{cli.stdout()[-3000:]}',
                        pytrace=False)
        time.sleep(0.05)


def wait_for_stdout(cli: CliProcess, text: str) -> None:
    """Wait until the regular expression ``text`` matches a running command's stdout."""
    wait_for(cli, lambda: re.search(text, cli.stdout()) is not None, f'{text!r} on stdout')


def ivhm(*args: str, timeout_s: float = CLI_LIMIT_S, cwd: Path = ROOT,
         env: dict[str, str] | None = None) -> CliResult:
    """Run ``scripts/ivhm.py ARGS`` to its end."""
    return CliProcess(*args, cwd=cwd, env=env).wait(timeout_s)


def assert_estimates_equal_offline(updates: list[dict], scenario: Path, duration_s: float,
                                   options: dict | None = None) -> list:
    """A distributed run's summary.json ``updates`` equal those of the in-process (offline)
    computation of the same flight with the same estimator ``options`` (the same cores:
    equal to rounding): times, estimates, sigmas, Cramer-Rao bounds and alert levels.
    Returns the offline updates."""
    from ascent_sim.scenario import load_scenario
    from ivhm_offline.flight import run_offline
    offline = run_offline(load_scenario(scenario), duration_s, options).updates
    assert_updates_equal(updates, offline)
    return offline


def assert_updates_equal(updates: list[dict], offline: list) -> None:
    """summary.json ``updates`` equal the offline ``Update`` objects of the same flight:
    times, estimates, sigmas, Cramer-Rao bounds and alert levels (to rounding)."""
    from central_ivhm.alerts import update_alerts
    from ivhm_common import bus
    assert [u['t'] for u in updates] == pytest.approx([u.t for u in offline], abs=1e-9)
    for record, update in zip(updates, offline, strict=True):
        alerts = update_alerts(update)
        for f in bus.FAULTS:
            assert record['estimate'][f] == pytest.approx(update.estimate[f], rel=1e-9, abs=1e-12)
            assert record['sigma'][f] == pytest.approx(update.sigma[f], rel=1e-9, abs=1e-12)
            assert record['crlb'][f] == pytest.approx(update.crlb[f], rel=1e-9, abs=1e-12)
            assert record['alerts'][f] == alerts[f].level, (record['t'], f)


# ----------------------------------------------------------------------------- small disk
@contextlib.contextmanager
def small_tmpfs(directory: Path, size: str):
    """A tmpfs of ``size`` (mount's syntax: '600k') mounted on ``directory`` for the
    duration, to fill a disk for real; skips the test where mounting is not permitted."""
    directory.mkdir(parents=True, exist_ok=True)
    mount = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs',
                            str(directory)], capture_output=True, text=True)
    if mount.returncode != 0:
        pytest.skip(f'cannot mount a {size} tmpfs (needs root): {mount.stderr.strip()}')
    try:
        yield directory
    finally:
        subprocess.run(['umount', '--lazy', str(directory)], check=True)


# ----------------------------------------------------------------------------- rclpy
class RosSession:
    """The test's own rclpy context, its nodes and a single-threaded executor."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes = []

    def node(self, name: str):
        """A node in this context, spun by :meth:`spin_until`."""
        node = self._rclpy.create_node(name, context=self.context)
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def spin_until(self, condition: Callable[[], bool], what: str,
                   watch: Sequence = (), timeout_s: float = WAIT_LIMIT_S) -> None:
        """Spin until ``condition()``; fail at once if a watched node process dies, and
        after ``timeout_s`` (default: a discovery or a delivery) if the condition never
        comes."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            for process in watch:
                if process.returncode is not None:
                    pytest.fail(f'{process.name} died (exit status {process.returncode}) while '
                                f'waiting for {what}:\n{process.log_tail()}', pytrace=False)
            if time.monotonic() > deadline:
                pytest.fail(f'no {what} after {timeout_s} s', pytrace=False)
            self.executor.spin_once(timeout_sec=0.1)

    def shutdown(self) -> None:
        self.executor.shutdown()
        for node in self._nodes:
            node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


# ----------------------------------------------------------------------------- shared memory
# A SIGKILLed Fast DDS process leaves its shared-memory files in /dev/shm; a test that kills
# one removes them (what ``fastdds shm clean`` does, but only for the killed process).

def shm_files_of(pid: int) -> set[Path]:
    """The /dev/shm files a live process has mapped or open (Fast DDS segments, ports and
    their lock files)."""
    files = set()
    with open(f'/proc/{pid}/maps') as maps:
        files |= {Path(line.split()[-1]) for line in maps if ' /dev/shm/' in line}
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            target = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if target.startswith('/dev/shm/'):
            files.add(Path(target))
    return {f for f in files if f.name.startswith(processes.SHM_PREFIXES)}


#: The rule of ``fastdds shm clean``, also applied by the launcher at start.
remove_zombie_shm = processes.remove_zombie_shm


#: Recorded flight arrays (tests/unit/reference/NAME.json): every RECORDED_EVERY-th sample.
RECORDED = ROOT / 'tests' / 'unit' / 'reference'
RECORDED_EVERY = 50


def write_recorded(name: str, arrays: dict[str, np.ndarray]) -> Path:
    """Record ``arrays`` (samples first) as NAME.json, every RECORDED_EVERY-th sample."""
    path = RECORDED / f'{name}.json'
    path.write_text(json.dumps({k: np.asarray(a, dtype=float)[::RECORDED_EVERY].tolist()
                                for k, a in arrays.items()}) + '\n')
    return path


def assert_matches_recorded(name: str, arrays: dict[str, np.ndarray], relative: float) -> None:
    """``arrays`` equal the recorded NAME.json to ``relative`` of each column's largest
    magnitude (trailing axes flattened; at least 1e-3 of the array's, for columns of
    near-zero finite differences): not bit for bit, since another CPU's SIMD paths of
    numpy's functions move the last bits, and they grow over a flight (docs/vehicle_model.md)."""
    recorded = json.loads((RECORDED / f'{name}.json').read_text())
    assert set(recorded) == set(arrays)
    for key, values in arrays.items():
        ours = np.asarray(values, dtype=float)[::RECORDED_EVERY]
        theirs = np.asarray(recorded[key], dtype=float)
        assert ours.shape == theirs.shape, f'{key}: shape {ours.shape}, recorded {theirs.shape}'
        ours, theirs = ours.reshape(len(ours), -1), theirs.reshape(len(theirs), -1)
        scale = np.maximum(np.abs(theirs).max(axis=0), 1e-3 * np.abs(theirs).max())
        worst = float(np.max(np.abs(ours - theirs) / np.where(scale > 0, scale, 1.0)))
        assert worst <= relative, f'{key}: differs from the recorded by {worst:.1e} of its scale'
