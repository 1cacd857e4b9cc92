"""The whole paper flight as a user runs it (``ivhm.py run``), watched by an rclpy
subscriber from the start and by one that joins after several updates; then its bag read
without project code by rosbags (AnyReader) and by mcap-ros2-support."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

from ascent_sim.scenario import load_scenario
from helpers import CLI_LIMIT_S, SCENARIOS, CliProcess, RosSession, assert_updates_equal, cli_env
from ivhm_common import bus
from ivhm_common.bus_msgs import qos_for, time_to_ns
from ivhm_offline.flight import run_offline
from ivhm_cli.results.summary import estimate_table

SCENARIO = SCENARIOS / 'paper.yaml'
LATE_AFTER_UPDATES = 5


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    """The run, the estimates the two subscribers got, and the offline reference."""
    from ivhm_cli.flight import processes
    out = tmp_path_factory.mktemp('flight')
    with processes.allocate_domain() as lease, pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        ros = RosSession(lease.domain_id)
        try:
            node = ros.node('test_estimate_listener')
            early, late = [], []
            node.create_subscription(JointState, bus.FAULT_ESTIMATE.name, early.append,
                                     qos_for(bus.FAULT_ESTIMATE))
            run = CliProcess('run', '--out', str(out),
                             env={**cli_env(), 'ROS_DOMAIN_ID': str(lease.domain_id)})
            # Waits on the whole flight: bounded by the command's limit, not a delivery's.
            ros.spin_until(lambda: len(early) >= LATE_AFTER_UPDATES or run.poll() is not None,
                           f'{LATE_AFTER_UPDATES} estimates', timeout_s=CLI_LIMIT_S)
            joined_after = len(early)
            node.create_subscription(JointState, bus.FAULT_ESTIMATE.name, late.append,
                                     qos_for(bus.FAULT_ESTIMATE))
            # Spin while the run goes on: a TRANSIENT_LOCAL history lives in the writer.
            ros.spin_until(lambda: run.poll() is not None, 'the end of the run',
                           timeout_s=CLI_LIMIT_S)
            done = run.wait()
        finally:
            ros.shutdown()
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / 'summary.json').read_text())
    offline = run_offline(load_scenario(SCENARIO))
    return dict(out=out, summary=summary, early=early, late=late, joined_after=joined_after,
                offline=offline, stdout=done.stdout)


def test_subscribers_get_every_estimate_even_when_they_join_late(flight):
    n_updates = len(flight['summary']['updates'])
    # The four faults from lift-off alarmed by the filling window at 5.0 s, then the 35
    # scheduled updates.
    assert [u['kind'] for u in flight['summary']['updates']] == ['alarm'] + ['scheduled'] * 35
    assert_updates_equal(flight['summary']['updates'], flight['offline'].updates)
    assert LATE_AFTER_UPDATES <= flight['joined_after'] < n_updates
    for received in (flight['early'], flight['late']):
        assert [time_to_ns(m.header.stamp) / 1e9 for m in received] == pytest.approx(
            [u['t'] for u in flight['summary']['updates']])
        for msg, update in zip(received, flight['summary']['updates']):
            assert list(msg.name) == list(bus.FAULTS)
            assert list(msg.position) == [update['estimate'][f] for f in bus.FAULTS]


def rosbags_messages(path: Path) -> dict[str, list]:
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        messages: dict[str, list] = {topic: [] for topic in types}
        for connection, _, raw in reader.messages():
            messages[connection.topic].append(reader.deserialize(raw, connection.msgtype))
    return types, messages


def test_rosbags_reads_every_topic_with_the_published_counts(flight):
    types, messages = rosbags_messages(flight['out'] / 'flight.mcap')
    assert types == {t.name: t.type for t in bus.ALL_TOPICS}
    for topic in bus.ALL_TOPICS:
        counts = flight['summary']['topics'][topic.name]
        assert len(messages[topic.name]) == counts['recorded']
        if 'published' in counts:
            assert len(messages[topic.name]) == counts['published']


def test_mcap_ros2_decodes_the_values_the_cores_computed(flight):
    offline = flight['offline']
    decoded: dict[str, list] = {t.name: [] for t in bus.ALL_TOPICS}
    for item in read_ros2_messages(str(flight['out'] / 'flight.mcap')):
        decoded[item.channel.topic].append(item.ros_msg)
    state = np.array([m.position for m in decoded[bus.VEHICLE_STATE.name]])
    np.testing.assert_array_equal(state, offline.flight.state)   # the simulator's floats
    assert [list(m.name) for m in decoded[bus.VEHICLE_STATE.name][:1]] == [list(bus.STATE_CHANNELS)]
    gnc = np.array([m.position for m in decoded[bus.GNC_RESIDUAL.name]])[1:]
    gimbal = np.array([m.position for m in decoded[bus.GIMBAL_RESIDUAL.name]])
    # The GN&C node derives time from the stamp (ns / 1e9), the offline path as k x 0.1 s:
    # one-ulp time differences, so equal to rounding, not bit for bit.
    np.testing.assert_allclose(np.column_stack([gnc, gimbal]), offline.residual,
                               rtol=1e-9, atol=1e-15)
    estimates = np.array([m.position for m in decoded[bus.FAULT_ESTIMATE.name]])
    np.testing.assert_allclose(
        estimates, [[u.estimate[f] for f in bus.FAULTS] for u in offline.updates],
        rtol=1e-9, atol=1e-12)


def test_the_run_prints_the_table_and_where_everything_is(flight):
    stdout, out, updates = flight['stdout'], flight['out'], flight['summary']['updates']
    # The table of every update, as summary.json holds them.
    assert estimate_table(updates) in stdout
    # One progress line per update, in order, with the update's estimates.
    progress = re.findall(r'^    estimate t=([0-9.]+) s (.*)$', stdout, re.MULTILINE)
    assert [float(t) for t, _ in progress] == pytest.approx([u['t'] for u in updates], abs=0.05)
    for (_, line), update in zip(progress, updates):
        shown = dict(re.findall(r'(\w+)=(-?[0-9.]+)\+-', line))
        assert [float(shown[f]) for f in bus.FAULTS] == pytest.approx(
            [update['estimate'][f] for f in bus.FAULTS], abs=6e-4)   # printed to 3 decimals
    flight_times = [float(t) for t in re.findall(r'^  flight time +([0-9.]+) s', stdout,
                                                 re.MULTILINE)]
    assert flight_times and flight_times == sorted(flight_times)
    assert re.search(r'^lost samples: 0   wall time: [0-9.]+ s$', stdout, re.MULTILINE)
    where = dict(re.findall(r'^(recording|summary|figures): +(\S+)', stdout, re.MULTILINE))
    assert where == {'recording': str(out / 'flight.mcap'), 'summary': str(out / 'summary.json'),
                     'figures': str(out / 'figures')}
    listed = re.search(r'^figures: +\S+ \((.*)\)$', stdout, re.MULTILINE).group(1).split(', ')
    # The report of a flight (README, "The two commands"): Fig. 2, 3, 5, 6, 7, the
    # trajectory and the HTML page, each listed once and each on disk.
    assert sorted(listed) == sorted(p.name for p in (out / 'figures').iterdir()) == [
        'fig2_bus.png', 'fig3_residuals.png', 'fig5_signatures.png', 'fig6_estimates.png',
        'fig7_prognosis.png', 'report.html', 'trajectory.png']
    assert all((out / 'figures' / name).stat().st_size > 0 for name in listed)
