"""Fixtures of the rclpy integration tests: an isolated ROS domain per test, node
processes started through :mod:`ivhm_app.processes` and stopped after the test, and an
in-test rclpy context with an executor."""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ivhm_app import processes

# The test process's own participants use the nodes' Fast DDS timing too (read when the
# first participant is created).
os.environ.setdefault(processes.DDS_PROFILE_VARIABLE, str(processes.DDS_PROFILE))

#: Longest wait (s) for discovery or delivery: a guard against a hang, not a timing check.
WAIT_LIMIT_S = 60.0


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test session holds, set in os.environ for the test."""
    with processes.allocate_domain() as lease:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(lease.domain_id))
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        monkeypatch.setenv('RMW_IMPLEMENTATION', processes.RMW_IMPLEMENTATION)
        yield lease.domain_id


@pytest.fixture
def node_process(ros_domain: int, tmp_path) -> Iterator[Callable[..., processes.NodeProcess]]:
    """``node_process('pkg.module', param=value, ...)`` starts a node on the test's domain.

    At teardown every node still running is stopped; the test fails with the node's last
    log lines if a node had died by itself or did not end cleanly on SIGINT."""
    started: list[processes.NodeProcess] = []

    def start(module: str, **params: bool | int | float | str) -> processes.NodeProcess:
        node = processes.start_node(module, domain_id=ros_domain, log_dir=tmp_path / 'logs',
                                    params=params)
        started.append(node)
        return node

    yield start
    failures = []
    for node in started:
        how = node.stop()
        if how != 'SIGINT' or node.returncode != 0:
            failures.append(f'{node.name} {"died" if how == "exited" else f"stopped by {how}"}'
                            f' with exit status {node.returncode}:\n{node.log_tail()}')
    if failures:
        pytest.fail('\n\n'.join(failures), pytrace=False)


class RosSession:
    """The test's own rclpy context, its nodes and a single-threaded executor."""

    def __init__(self, domain_id: int):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes: list[Node] = []

    def node(self, name: str) -> Node:
        """A node in this context, spun by :meth:`spin_until`."""
        node = rclpy.create_node(name, context=self.context)
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def spin_until(self, condition: Callable[[], bool], what: str,
                   watch: Sequence[processes.NodeProcess] = ()) -> None:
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
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros(ros_domain: int) -> Iterator[RosSession]:
    """An rclpy context of the test on its isolated domain, shut down after the test."""
    session = RosSession(ros_domain)
    yield session
    session.shutdown()
