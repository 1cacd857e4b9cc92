"""A health node killed with SIGKILL in mid-flight: the launcher reports it loudly and
restarts it, the central node reports its inputs STALE within 1 s of vehicle time and
resumes, the summary records it all, and the run ends with exit status 1."""
from __future__ import annotations

import json
import os
import signal

import pytest

from helpers import CliProcess, remove_zombie_shm, shm_files_of, wait_for
from ivhm_common import bus

DURATION_S = 56.0           # updates at 25 s, then (after the restart) at 35 s or the first
                            # sample after it, 45 and 55 s
RATE = 1.0                  # real time: the central node's 0.5 s stale timeouts (vehicle
                            # and wall time) both mean 0.5 s of vehicle time
KILL_AFTER_SAMPLES = 280    # kill once the GN&C node has had 28 s of the flight
FAULTS_SEEDED = {'thrust_loss': 1.0, 'drag_increase': 4.0, 'gimbal_sluggishness': 25.0,
                 'pitch_sensor_gain': 0.5}


@pytest.fixture(scope='module')
def killed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('restart')
    run = CliProcess('run', '--duration', str(DURATION_S), '--rate', str(RATE), '--out', str(out))
    counts_file = out / 'counts' / 'gnc_hm.json'

    def gnc_counts() -> dict:
        return json.loads(counts_file.read_text()) if counts_file.exists() else {}

    wait_for(run, lambda: gnc_counts().get('received', {}).get(bus.VEHICLE_STATE.name, 0)
             >= KILL_AFTER_SAMPLES, f'{KILL_AFTER_SAMPLES} samples at the GN&C node')
    victim = gnc_counts()['pid']
    shm = shm_files_of(victim)
    os.killpg(victim, signal.SIGKILL)
    done = run.wait()
    remove_zombie_shm(shm)
    return done.returncode, done.stdout, done.stderr, json.loads((out / 'summary.json').read_text())


def test_the_run_fails_loudly_naming_the_node(killed_run):
    returncode, _, stderr, _ = killed_run
    assert returncode == 1
    assert 'node gnc_hm died (exit status -9)' in stderr
    assert 'restarting gnc_hm' in stderr
    assert 'Traceback' not in stderr


def test_the_summary_records_the_death_and_the_restart(killed_run):
    *_, summary = killed_run
    node_events = [(e['event'], e['node']) for e in summary['events'] if 'node' in e]
    assert node_events == [('died', 'gnc_hm'), ('restarted', 'gnc_hm')]
    died = next(e for e in summary['events'] if e['event'] == 'died')
    assert died['exit_status'] == -signal.SIGKILL
    assert died['received'][bus.VEHICLE_STATE.name] >= KILL_AFTER_SAMPLES
    # The other nodes were stopped cleanly at the end, the restarted one too.
    assert {n: how for n, how in summary['stopped_by'].items() if n != 'ascent_sim'} == {
        n: 'SIGINT' for n in ('recorder', 'propulsion_hm', 'gnc_hm', 'gimbal_hm', 'central_ivhm',
                              'ascent_prognosis')}


def test_central_reports_the_gnc_inputs_stale_within_1_s_then_resumed(killed_run):
    *_, summary = killed_run
    for topic in (bus.GNC_RESIDUAL.name, bus.GNC_SIGNATURE.name):
        events = [e for e in summary['events'] if e.get('topic') == topic]
        assert [e['event'] for e in events] == ['input stale', 'input resumed']
        stale = events[0]
        assert stale['last_stamp'] >= KILL_AFTER_SAMPLES * bus.SAMPLE_INTERVAL_S - 1.0
        assert stale['t'] - stale['last_stamp'] <= 1.0
    assert not [e for e in summary['events']
                if e.get('topic') in (bus.GIMBAL_RESIDUAL.name, bus.GIMBAL_SIGNATURE.name)]


def test_estimation_goes_on_and_the_missed_samples_count_as_lost(killed_run):
    *_, summary = killed_run
    # Before the kill (at 28 s): the filling window's alarm of the paper's faults at 5.0 s
    # and the update at 25 s. After it, the first update is due at 35 s, or, if the
    # restarted GN&C node's samples only come after 35 s (a slow restart), at the first
    # complete stamp after it; then on the grid. Not when, but that estimation goes on: at
    # least two updates after the restart, in order.
    alarm, *updates = summary['updates']
    assert (alarm['t'], alarm['kind']) == (5.0, 'alarm')
    times = [u['t'] for u in updates]
    assert times[0] == pytest.approx(25.0)
    after_kill = times[1:]
    assert len(after_kill) >= 2, times
    assert after_kill[0] >= 35.0 - 1e-6 and after_kill == sorted(set(after_kill)), times
    assert after_kill[-1] <= DURATION_S, times
    for update in updates:
        for fault, seeded in FAULTS_SEEDED.items():
            assert abs(update['estimate'][fault] - seeded) <= 0.05 * seeded + 0.01, (update, fault)
    # The first window over the gap reaches further back: it holds 250 complete stamps.
    after = updates[1]
    assert after['window'][0] < after['t'] - 25.0
    gnc_in = summary['topics'][bus.VEHICLE_STATE.name]
    missed = gnc_in['published'] - gnc_in['received']['gnc_hm']
    assert missed > 0 and summary['lost'] >= missed
