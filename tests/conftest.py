"""Fixtures of the rclpy tests: an isolated ROS domain per test, node
processes started through :mod:`ivhm_cli.flight.processes` and stopped after the test, and an
in-test rclpy context with an executor."""
from __future__ import annotations

import os
from collections.abc import Callable, Iterator

import pytest

from helpers import CliProcess, RosSession, assert_matches_recorded, write_recorded
from ivhm_cli.flight import processes

# The test process's own participants use the nodes' Fast DDS timing too (read when the
# first participant is created).
os.environ.setdefault(processes.DDS_PROFILE_VARIABLE, str(processes.DDS_PROFILE))


def pytest_addoption(parser) -> None:
    parser.addoption('--write-recorded', action='store_true',
                     help='rewrite the recorded flight arrays (tests/unit/reference) '
                          'instead of comparing with them, after a deliberate model change')


@pytest.fixture
def recorded(request) -> Callable[[str, dict, float], None]:
    """check(name, arrays, relative): ``arrays`` equal the recorded NAME.json
    (helpers.assert_matches_recorded), or are recorded with --write-recorded."""
    def check(name: str, arrays: dict, relative: float) -> None:
        if request.config.getoption('--write-recorded'):
            write_recorded(name, arrays)
        assert_matches_recorded(name, arrays, relative)
    return check


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item) -> None:
    """A command a test started and left running (it failed while the command ran) is
    stopped: left alone, it would load the machine for the tests that follow."""
    CliProcess.stop_all()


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


@pytest.fixture
def ros(ros_domain: int) -> Iterator[RosSession]:
    """An rclpy context of the test on its isolated domain, shut down after the test."""
    session = RosSession(ros_domain)
    yield session
    session.shutdown()


def pytest_collection_modifyitems(items) -> None:
    """Each test carries the marker of its layer, the folder it lives in."""
    for item in items:
        layer = item.path.parent.name
        if layer in ('unit', 'node', 'e2e'):
            item.add_marker(layer)
