"""What the tests share: the test's own rclpy session, the command-line runner, the Fast
DDS shared-memory clean-up after a SIGKILL. Imported by the tests and by conftest.py."""
from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

from ivhm_app import processes

ROOT = Path(__file__).resolve().parents[1]
IVHM = ROOT / 'scripts' / 'ivhm.py'
SCENARIOS = ROOT / 'scenarios'
#: Longest wait (s) for discovery or delivery: a guard against a hang, not a timing check.
WAIT_LIMIT_S = 60.0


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
    whenever asked: a pipe read only at the end would block the child past 64 kB."""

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

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def stdout(self) -> str:
        return (self._dir / 'stdout').read_text()

    def stderr(self) -> str:
        return (self._dir / 'stderr').read_text()

    def wait(self, timeout_s: float = 600.0) -> CliResult:
        try:
            self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.terminate()
            self.popen.wait(30)
            pytest.fail(f'ivhm.py did not finish in {timeout_s} s:\n{self.stderr()[-4000:]}',
                        pytrace=False)
        self._out.close()
        self._err.close()
        return CliResult(self.popen.returncode, self.stdout(), self.stderr())


def wait_for_stdout(cli: CliProcess, text: str, timeout_s: float = 4 * WAIT_LIMIT_S) -> None:
    """Wait until the regular expression ``text`` matches a running command's stdout
    (fails if it ends first)."""
    deadline = time.monotonic() + timeout_s
    while not re.search(text, cli.stdout()):
        assert cli.poll() is None, f'ended before {text!r}:\n{cli.stderr()[-3000:]}'
        assert time.monotonic() < deadline, f'no {text!r} on stdout:\n{cli.stdout()[-3000:]}'
        time.sleep(0.05)


def ivhm(*args: str, timeout_s: float = 600.0, cwd: Path = ROOT,
         env: dict[str, str] | None = None) -> CliResult:
    """Run ``scripts/ivhm.py ARGS`` to its end."""
    return CliProcess(*args, cwd=cwd, env=env).wait(timeout_s)


def assert_estimates_equal_offline(updates: list[dict], scenario: Path, duration_s: float) -> None:
    """A distributed run's summary.json ``updates`` equal those of the in-process (offline)
    computation of the same flight (the same cores: equal to rounding)."""
    from ascent_sim.scenario import load_scenario
    from ivhm_app.offline import run_offline
    from ivhm_common import bus
    offline = run_offline(load_scenario(scenario), duration_s).updates
    assert [u['t'] for u in updates] == pytest.approx([u.t for u in offline], abs=1e-9)
    for record, update in zip(updates, offline, strict=True):
        for f in bus.FAULTS:
            assert record['estimate'][f] == pytest.approx(update.estimate[f], rel=1e-9, abs=1e-12)
            assert record['sigma'][f] == pytest.approx(update.sigma[f], rel=1e-9, abs=1e-12)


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
                   watch: Sequence = ()) -> None:
        """Spin until ``condition()``; fail at once if a watched node process dies, and
        after WAIT_LIMIT_S if the condition never comes."""
        deadline = time.monotonic() + WAIT_LIMIT_S
        while not condition():
            for process in watch:
                if process.returncode is not None:
                    pytest.fail(f'{process.name} died (exit status {process.returncode}) while '
                                f'waiting for {what}:\n{process.log_tail()}', pytrace=False)
            if time.monotonic() > deadline:
                pytest.fail(f'no {what} after {WAIT_LIMIT_S} s', pytrace=False)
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
