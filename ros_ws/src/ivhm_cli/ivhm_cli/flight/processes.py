"""Node processes for the launcher and the integration tests: each node in its own process
group on an isolated ROS domain, stopped with SIGINT, then SIGTERM, then SIGKILL, and tied
to its launcher so that it stops itself when the launcher dies (docs/command_line.md). ROS-free."""
from __future__ import annotations

import errno
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ivhm_common import dds, lifeline
from ivhm_cli.flight.resources import process_sample

RMW_IMPLEMENTATION = dds.RMW_IMPLEMENTATION
DDS_PROFILE = dds.PROFILE
DDS_PROFILE_VARIABLE = dds.PROFILE_VARIABLE

#: ROS_DOMAIN_ID values handed out (1..100: 0, the default, is left to interactive use).
DOMAIN_IDS = range(1, 101)
#: Lock files of the domains in use; not sticky, so that protected_regular lets every user
#: of the machine open every lock file.
DOMAIN_LOCK_DIR = Path('/tmp/ivhm-ros-domains')

#: Seconds to wait after SIGINT, then after SIGTERM, before the next signal.
STOP_TIMEOUT_S = 10.0
TERM_TIMEOUT_S = 5.0


class ProcessError(RuntimeError):
    """A node process that could not be started, or no free ROS domain."""


# ----------------------------------------------------------------------------- domains
@dataclass
class DomainLease:
    """A ROS_DOMAIN_ID held for this process; the lock goes with release() or exit."""

    domain_id: int
    _fd: int | None = field(default=None, repr=False)

    @property
    def lock_fd(self) -> int | None:
        """The open lock file (None for a domain the user chose): a node process that
        inherits it keeps the domain locked for as long as it lives."""
        return self._fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)   # closing drops the flock
            self._fd = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.release()


def allocate_domain(*, honour_env: bool = False) -> DomainLease:
    """A ROS domain no other caller on this machine holds (an fcntl lock per id).

    With ``honour_env`` a ROS_DOMAIN_ID set by the user is used as it is, unlocked: the
    user chose it and answers for it."""
    if honour_env and os.environ.get('ROS_DOMAIN_ID'):
        value = os.environ['ROS_DOMAIN_ID']
        if not value.isdigit():
            raise ProcessError(f'ROS_DOMAIN_ID={value!r} is not a domain number')
        return DomainLease(int(value))
    for domain_id in DOMAIN_IDS:
        lease = _try_lock(domain_id)
        if lease is not None:
            return lease
    raise ProcessError(f'no free ROS domain in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}')


def hold_domain(domain_id: int, timeout_s: float) -> DomainLease:
    """The lock of one domain, waited for up to ``timeout_s`` (the nodes of a run that is
    ending keep it until they are gone): so that no other run on this machine takes the
    domain while its holder runs there with ROS_DOMAIN_ID set."""
    deadline = time.monotonic() + timeout_s
    while (lease := _try_lock(domain_id)) is None:
        if time.monotonic() > deadline:
            raise ProcessError(f'ROS domain {domain_id} still held after {timeout_s:.0f} s')
        time.sleep(0.1)
    return lease


def _try_lock(domain_id: int) -> DomainLease | None:
    """The domain's lock if no one holds it, else None."""
    DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
    try:
        DOMAIN_LOCK_DIR.chmod(0o777)
    except PermissionError:
        pass   # created by another user, who made it shared
    fd = os.open(DOMAIN_LOCK_DIR / f'{domain_id}.lock', os.O_RDONLY | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            return None
        raise
    return DomainLease(domain_id, fd)


class LauncherLink:
    """What ties the node processes of a run to their launcher: the read end of a pipe
    (end-of-file once the launcher is gone, however it went) and the domain's lock, both
    inherited by every node (:func:`start_node`). :meth:`close` at the end of the run."""

    def __init__(self, lease: DomainLease):
        self.read_fd, self._write_fd = os.pipe()   # both non-inheritable
        self.fds = (self.read_fd,) + (() if lease.lock_fd is None else (lease.lock_fd,))

    def close(self) -> None:
        for fd in (self.read_fd, self._write_fd):
            os.close(fd)

    def __enter__(self) -> LauncherLink:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- shared memory
#: Where Fast DDS keeps its shared-memory segments and ports, and their names.
SHM_DIR = Path('/dev/shm')
SHM_PREFIXES = ('fastrtps_', 'fastdds_', 'fast_datasharing_')


def lock_is_free(lock_file: Path) -> bool:
    """Whether nobody holds the flock of a Fast DDS ``_el`` file (its owner is gone)."""
    try:
        with lock_file.open('rb') as file:
            fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(file, fcntl.LOCK_UN)
        return True
    except OSError:
        return False


def remove_zombie_shm(files: set[Path]) -> list[Path]:
    """Remove those of the Fast DDS ``files`` whose owner is gone, as ``fastdds shm clean``
    decides: a segment or port whose ``_el`` lock file nobody holds goes with its lock (and
    a port's ``sem.*_mutex``). Returns what is left of ``files`` (still in use by a live
    process, e.g. a port other participants share, or without a lock file to tell)."""
    bases = {f.with_name(f.name[:-3]) if f.name.endswith('_el') else f for f in files}
    for base in bases:
        lock = base.with_name(base.name + '_el')
        if not lock.exists() or not lock_is_free(lock):
            continue
        for path in (base, lock, base.with_name(f'sem.{base.name}_mutex')):
            path.unlink(missing_ok=True)
    return sorted(f for f in files if f.exists())


def clean_stale_shm(shm_dir: Path = SHM_DIR) -> int:
    """Remove the shared-memory files that Fast DDS processes now gone (SIGKILLed) left in
    ``shm_dir`` (:func:`remove_zombie_shm`); returns how many files went."""
    try:
        files = {f for f in shm_dir.iterdir()
                 if f.name.removeprefix('sem.').startswith(SHM_PREFIXES)}
    except OSError:
        return 0
    return len(files) - len(remove_zombie_shm(files))


# ----------------------------------------------------------------------------- nodes
def node_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a node: isolated domain, the project's Fast DDS profile unless the environment names one."""
    env = dict(os.environ if base is None else base)
    env.update({
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'RMW_IMPLEMENTATION': RMW_IMPLEMENTATION,
        'PYTHONUNBUFFERED': '1',
    })
    env.setdefault(DDS_PROFILE_VARIABLE, str(DDS_PROFILE))
    return env


def network_env(peers: Sequence[str] = (), *, udp_only: bool = False) -> dict[str, str]:
    """Over :func:`node_env` for nodes on separate hosts: discovery on the subnet
    (multicast) and at ``peers`` (ROS_STATIC_PEERS; none: only the subnet). ``udp_only``:
    no shared-memory transport, which hosts sharing one kernel (network namespaces) would
    otherwise use past their network."""
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': ';'.join(peers)}
    if udp_only:
        env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    return env


def param_arg(name: str, value: bool | int | float | str | list) -> str:
    """``name:=value`` for ``--ros-args -p``, the value typed as it is in Python."""
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, (int, float)):
        text = repr(value)
    elif isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                         for v in value):
        text = json.dumps(value)
    elif isinstance(value, str):
        # A string YAML would read as something else ('1', 'true', 'a: b') goes quoted.
        text = value if yaml.safe_load(value) == value else json.dumps(value)
    else:
        raise TypeError(f'parameter {name}: unsupported type {type(value).__name__}')
    return f'{name}:={text}'


@dataclass
class NodeProcess:
    """A running node process and its log file."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    #: How stop() ended it: 'SIGINT', 'SIGTERM', 'SIGKILL', or 'exited' (it was gone).
    stopped_by: str | None = None

    @property
    def returncode(self) -> int | None:
        """Exit status once the process has ended (negative: killed by that signal)."""
        return self.popen.poll()

    def cpu_s(self) -> float | None:
        """CPU seconds (user + system) the node's process has used so far; None once it is
        gone. Read from /proc before stop(), while the process still exists."""
        sample = process_sample(self.popen.pid)
        return None if sample is None else sample.cpu_s

    def log_tail(self, lines: int = 30) -> str:
        """The last lines of the node's output."""
        try:
            text = self.log_path.read_text(encoding='utf-8', errors='replace')
        except FileNotFoundError:
            return ''
        return '\n'.join(text.splitlines()[-lines:])

    def _signal(self, signum: int) -> None:
        try:
            os.killpg(self.popen.pid, signum)
        except ProcessLookupError:
            pass   # the whole group is already gone

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> str:
        """Stop the node's process group: SIGINT, then SIGTERM, then SIGKILL; returns the
        signal that ended it (SIGKILL is also written to the log, as a defect to fix)."""
        if self.stopped_by is not None:
            return self.stopped_by
        if self.returncode is not None:
            self.stopped_by = 'exited'
            return self.stopped_by
        for signum, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGTERM, TERM_TIMEOUT_S)):
            self._signal(signum)
            try:
                self.popen.wait(wait_s)
            except subprocess.TimeoutExpired:
                continue
            self.stopped_by = signum.name
            return self.stopped_by
        self._signal(signal.SIGKILL)
        self.popen.wait()
        with self.log_path.open('a', encoding='utf-8') as log:
            log.write(f'[processes] {self.name} ignored SIGINT and SIGTERM: SIGKILLed\n')
        self.stopped_by = 'SIGKILL'
        return self.stopped_by


def stop_all(nodes: Sequence[NodeProcess]) -> dict[str, str]:
    """Stop every node at once (each: SIGINT, then SIGTERM, then SIGKILL); returns how each
    ended, by name. In parallel, because each node takes a while to shut down
    (docs/data_path.md)."""
    with ThreadPoolExecutor(max_workers=max(1, len(nodes))) as pool:
        return dict(zip((n.name for n in nodes), pool.map(NodeProcess.stop, nodes)))


def node_command(module: str,
                 params: Mapping[str, bool | int | float | str] | None = None) -> list[str]:
    """``python -m module --ros-args -p name:=value ...`` (``python FILE ...`` for a
    plug-in monitor's node file, monitors.Monitor.node)."""
    command = [sys.executable, module] if module.endswith('.py') else [sys.executable, '-m', module]
    if params:
        command.append('--ros-args')
        for key, value in params.items():
            command += ['-p', param_arg(key, value)]
    return command


def start_node(module: str, *, domain_id: int, log_dir: str | os.PathLike,
               params: Mapping[str, bool | int | float | str] | None = None,
               name: str | None = None, env: Mapping[str, str] | None = None,
               prefix: Sequence[str] = (), env_overrides: Mapping[str, str] | None = None,
               link: LauncherLink | None = None, stop_delay_s: float = 0.0) -> NodeProcess:
    """Start ``python -m module --ros-args -p ...`` in its own session on ``domain_id``;
    output goes to ``log_dir/<name>.log`` (name: the module's last part by default),
    appended, so that a restarted node's log keeps what its first run said. ``prefix``
    (e.g. ``ip netns exec NS``, which execs the node in the same process) goes before the
    command, ``env_overrides`` over :func:`node_env`. With ``link`` the node stops itself
    ``stop_delay_s`` after its launcher is gone (see :class:`LauncherLink`)."""
    name = name or module.removesuffix('.py').rsplit('.', 1)[-1]
    log_path = Path(log_dir, f'{name}.log')
    log_path.parent.mkdir(parents=True, exist_ok=True)
    command = [*prefix, *node_command(module, params)]
    watch = {} if link is None else {lifeline.LAUNCHER_FD_VARIABLE: str(link.read_fd),
                                     lifeline.STOP_DELAY_VARIABLE: repr(float(stop_delay_s))}
    with log_path.open('ab') as log:
        try:
            popen = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT,
                                     env={**node_env(domain_id, env), **(env_overrides or {}),
                                          **watch},
                                     pass_fds=() if link is None else link.fds,
                                     # in its log folder: nothing there shadows a
                                     # package on the path ``python -m`` starts with
                                     cwd=log_path.parent, start_new_session=True)
        except OSError as err:
            raise ProcessError(f'cannot start {module}: {err.strerror}') from None
    return NodeProcess(name, popen, log_path)

