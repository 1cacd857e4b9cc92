"""Network namespaces as the hosts of one flight (``ivhm run --netns``): a namespace per node
on a bridge of the run's own, and partitions of a node's link (docs/command_line.md).
ROS-free: it drives ``ip`` (iproute2) and needs root."""
from __future__ import annotations

import ipaddress
import os
import re
import signal
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

PREFIX = 'ivhm-'
#: The hosts' network: 198.18.0.0/15 is reserved for network tests (RFC 2544).
SUBNET = ipaddress.ip_network('198.18.0.0/24')
SWITCH = 'switch'
BRIDGE = 'br0'
INTERFACE = 'eth0'
#: Linux limits interface names to 15 characters (a bridge port is named after its node,
#: cut to that).
IFNAME_MAX = 15
#: Seconds the processes of a leftover namespace get after each signal before the next.
LEFTOVER_TERM_S = 3.0

_NAMESPACE = re.compile(rf'^{re.escape(PREFIX)}(\d+)-')


class NetnsError(RuntimeError):
    """An ``ip`` command that failed; the message has its error output."""


def ip(*args: str) -> str:
    """Run ``ip ARGS``; its output, or NetnsError with what it said."""
    try:
        done = subprocess.run(['ip', *args], capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise NetnsError('the ip command (iproute2) is not installed') from None
    if done.returncode != 0:
        raise NetnsError(f'ip {" ".join(args)}: {done.stderr.strip() or done.returncode}')
    return done.stdout


def unavailable() -> str | None:
    """Why network namespaces cannot be made here (not root, no ip, not permitted), or
    None if they can: a probe namespace is added and deleted."""
    if os.geteuid() != 0:
        return f'network namespaces need root (running as uid {os.geteuid()})'
    probe = f'{PREFIX}{os.getpid()}-probe'
    try:
        ip('netns', 'add', probe)
        ip('netns', 'delete', probe)
    except NetnsError as err:
        return f'network namespaces are not permitted here: {err}'
    return None


def namespaces() -> list[str]:
    """The names of the machine's named network namespaces."""
    return [line.split()[0] for line in ip('netns', 'list').splitlines() if line.strip()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def pids_in(namespace: str) -> list[int]:
    """The processes running in a namespace."""
    try:
        return [int(p) for p in ip('netns', 'pids', namespace).split()]
    except NetnsError:
        return []


def remove_namespace(namespace: str) -> None:
    """Delete a namespace after ending the processes still in it (ROS nodes: SIGINT, then
    SIGTERM, then SIGKILL)."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        left = pids_in(namespace)
        for pid in left:
            try:
                os.kill(pid, signum)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + LEFTOVER_TERM_S
        while left and time.monotonic() < deadline:
            time.sleep(0.1)
            left = pids_in(namespace)
        if not left:
            break
    ip('netns', 'delete', namespace)


def remove_leftovers() -> list[str]:
    """Remove the namespaces of launchers that are no longer running (their pid in the
    name is dead), with whatever still runs in them; returns their names."""
    stale = [ns for ns in namespaces()
             if (match := _NAMESPACE.match(ns)) and not _alive(int(match[1]))]
    for namespace in stale:
        remove_namespace(namespace)
    return stale


@dataclass(frozen=True)
class Host:
    """One node's host: its namespace, address and bridge port."""

    node: str
    namespace: str
    address: str
    port: str


class Network:
    """The hosts of one flight, one per node, on one bridge; a context manager that
    removes everything it made on exit (and leftovers of dead launchers on entry)."""

    def __init__(self, nodes: Sequence[str], *, multicast: bool = True,
                 owner_pid: int | None = None):
        self.owner_pid = os.getpid() if owner_pid is None else owner_pid
        self.multicast = multicast
        self.switch = f'{PREFIX}{self.owner_pid}-{SWITCH}'
        addresses = SUBNET.hosts()
        self.hosts: dict[str, Host] = {}
        for node in nodes:
            # The bridge port is named after its node, cut to what Linux allows.
            port = node[:IFNAME_MAX]
            if not re.fullmatch(r'[A-Za-z0-9_]+', node) or port in (
                    h.port for h in self.hosts.values()):
                raise ValueError(f'node name {node!r}: not a valid interface name')
            self.hosts[node] = Host(node, f'{PREFIX}{self.owner_pid}-{node}',
                                    str(next(addresses)), port)
        self._made: list[str] = []

    def __enter__(self) -> Network:
        remove_leftovers()
        try:
            self._create()
        except BaseException:
            self.remove()
            raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.remove()

    def _create(self) -> None:
        self._add_namespace(self.switch)
        ip('-n', self.switch, 'link', 'add', BRIDGE, 'type', 'bridge',
           # Multicast is flooded to every port or to none (no snooping of joins).
           'mcast_snooping', '0')
        ip('-n', self.switch, 'link', 'set', 'dev', BRIDGE, 'up')
        for host in self.hosts.values():
            self._add_namespace(host.namespace)
            ip('link', 'add', INTERFACE, 'netns', host.namespace, 'type', 'veth',
               'peer', 'name', host.port, 'netns', self.switch)
            ip('-n', self.switch, 'link', 'set', 'dev', host.port, 'master', BRIDGE)
            if not self.multicast:
                ip('-n', self.switch, 'link', 'set', 'dev', host.port,
                   'type', 'bridge_slave', 'mcast_flood', 'off')
                ip('-n', host.namespace, 'link', 'set', 'dev', INTERFACE, 'multicast', 'off')
            ip('-n', self.switch, 'link', 'set', 'dev', host.port, 'up')
            ip('-n', host.namespace, 'address', 'add', f'{host.address}/{SUBNET.prefixlen}',
               'dev', INTERFACE)
            ip('-n', host.namespace, 'link', 'set', 'dev', INTERFACE, 'up')
            ip('-n', host.namespace, 'link', 'set', 'dev', 'lo', 'up')

    def _add_namespace(self, namespace: str) -> None:
        ip('netns', 'add', namespace)
        self._made.append(namespace)

    def remove(self) -> None:
        """Delete every namespace of this network (the veths and the bridge go with them),
        ending what still runs in them; idempotent."""
        while self._made:
            namespace = self._made.pop()
            if namespace in namespaces():
                remove_namespace(namespace)

    def command_prefix(self, node: str) -> list[str]:
        """What runs a command on ``node``'s host."""
        return ['ip', 'netns', 'exec', self.hosts[node].namespace]

    def set_link(self, node: str, up: bool) -> None:
        """Connect (``up``) or cut ``node``'s host at the bridge."""
        ip('-n', self.switch, 'link', 'set', 'dev', self.hosts[node].port,
           'up' if up else 'down')

    def summary(self) -> dict[str, dict[str, str]]:
        """summary.json ``hosts``: each node's namespace and address."""
        return {h.node: {'host': h.namespace, 'address': h.address} for h in self.hosts.values()}


@dataclass(frozen=True)
class Partition:
    """``NODE:START:SECONDS``: cut NODE's link at vehicle time START (s) for SECONDS of
    wall time, then restore it."""

    node: str
    start_s: float
    seconds: float

    @classmethod
    def parse(cls, text: str) -> Partition:
        """Raises ValueError naming what is wrong."""
        parts = text.split(':')
        if len(parts) != 3:
            raise ValueError(f'{text!r}: expected NODE:START:SECONDS')
        try:
            start_s, seconds = float(parts[1]), float(parts[2])
        except ValueError:
            raise ValueError(f'{text!r}: START and SECONDS must be numbers') from None
        if not (start_s >= 0.0 and seconds > 0.0):
            raise ValueError(f'{text!r}: needs START >= 0 and SECONDS > 0')
        return cls(parts[0], start_s, seconds)


@dataclass
class PartitionRun:
    """A partition as the launcher carries it out, polled with the flight's progress.

    Events (for summary.json): ``link down`` at the first poll at or after START,
    ``link up`` SECONDS of wall time later, ``caught up`` once the node has received, of
    every topic it receives, as many samples as any other node had received at link-up
    (the backlog of the partition delivered), with ``delay_s`` since link-up."""

    partition: Partition
    network: Network
    #: time.monotonic() of the launcher's start: events carry ``wall_s`` since then.
    wall_start: float
    clock: Callable[[], float] = time.monotonic
    events: list[dict] = field(default_factory=list)
    _down_at: float | None = None
    _up_at: float | None = None
    _backlog: dict[str, int] | None = None

    def poll(self, vehicle_t_s: float, received: Mapping[str, Mapping[str, int]]) -> None:
        """``received``: per node, the samples received per topic so far."""
        node, now = self.partition.node, self.clock()
        if self._down_at is None:
            if vehicle_t_s >= self.partition.start_s:
                self.network.set_link(node, up=False)
                self._down_at = now
                self._event('link down', vehicle_t_s, now)
        elif self._up_at is None:
            if now - self._down_at >= self.partition.seconds:
                self.network.set_link(node, up=True)
                self._up_at = now
                mine = received.get(node, {})
                self._backlog = {topic: max(counts.get(topic, 0) for counts in received.values())
                                 for topic in mine}
                self._event('link up', vehicle_t_s, now)
        elif self._backlog is not None:
            mine = received.get(node, {})
            if all(mine.get(topic, 0) >= n for topic, n in self._backlog.items()):
                self._backlog = None
                self._event('caught up', vehicle_t_s, now, delay_s=round(now - self._up_at, 3))

    def _event(self, event: str, vehicle_t_s: float, now: float, **extra: float) -> None:
        self.events.append({'event': event, 'node': self.partition.node,
                            'vehicle_t': round(vehicle_t_s, 3),
                            'wall_s': round(now - self.wall_start, 3),
                            **extra})
