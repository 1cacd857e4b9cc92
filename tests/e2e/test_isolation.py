"""Two distributed runs at once on one machine do not see each other: each gets its own ROS
domain from the launcher (read from its nodes' environment while they run), and each
summary.json counts exactly its own flight and estimates its own scenario's faults.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from helpers import CLI_LIMIT_S, SCENARIOS, CliProcess
from ivhm_cli.results.traffic import COUNTED_TOPICS
from ivhm_common import bus

DURATION_S = 30.0            # one update: the 25 s window is full at 25.0 s
SAMPLES = 300                # stamps 0.0 .. 29.9 s
RUNS = ('paper', 'nominal')


def children_domains(pid: int) -> set[str]:
    """ROS_DOMAIN_ID of the running child processes of ``pid`` (the launcher's nodes)."""
    domains = set()
    try:
        children = Path(f'/proc/{pid}/task/{pid}/children').read_text().split()
    except OSError:
        return domains
    for child in children:
        try:
            environ = Path(f'/proc/{child}/environ').read_bytes().split(b'\0')
        except OSError:
            continue
        for entry in environ:
            if entry.startswith(b'ROS_DOMAIN_ID='):
                domains.add(entry.split(b'=', 1)[1].decode())
    return domains


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp('isolation')
    procs, domains = {}, {name: set() for name in RUNS}
    for name in RUNS:
        procs[name] = CliProcess('run', '--scenario', str(SCENARIOS / f'{name}.yaml'),
                                 '--duration', str(DURATION_S), '--out', str(base / name))
    deadline = time.monotonic() + CLI_LIMIT_S
    try:
        while any(p.poll() is None for p in procs.values()):
            if time.monotonic() > deadline:
                pytest.fail('the two runs did not finish', pytrace=False)
            for name, proc in procs.items():
                domains[name] |= children_domains(proc.pid)
            time.sleep(0.1)
    finally:
        done = {name: proc.wait(30) for name, proc in procs.items()}
    for name, result in done.items():
        assert result.returncode == 0, f'{name}:\n{result.stderr}'
    summaries = {name: json.loads((base / name / 'summary.json').read_text())
                 for name in RUNS}
    return summaries, domains


def test_runs_got_different_domains(runs):
    _, domains = runs
    for name in RUNS:
        assert len(domains[name]) == 1, (name, domains[name])   # every node on one domain
    assert domains['paper'] != domains['nominal'], domains


@pytest.mark.parametrize('name', RUNS)
def test_each_run_counts_exactly_its_own_flight(runs, name):
    """Had the runs shared a domain, every subscriber would have received both simulators'
    samples (twice the count per bus topic, stamps repeated and dropped as duplicates) and
    the recorders would have recorded both flights."""
    summary = runs[0][name]
    assert summary['scenario'] == name
    assert summary['lost'] == 0
    expected = {topic: SAMPLES for topic in (
        bus.CLOCK.name, bus.VEHICLE_STATE.name, bus.VEHICLE_ACCEL.name, bus.GIMBAL_SERVO.name,
        bus.PROPULSION_THRUST.name, bus.GNC_RESIDUAL.name, bus.GNC_SIGNATURE.name)}
    # The gimbal residual needs two samples; one scheduled update (at 25 s) in a 30 s
    # flight, and before it, in the paper's, the filling window's alarm at 5.0 s.
    updates = 2 if name == 'paper' else 1
    expected.update({bus.GIMBAL_RESIDUAL.name: SAMPLES - 1, bus.GIMBAL_SIGNATURE.name: SAMPLES - 1,
                     bus.FAULT_ESTIMATE.name: updates, bus.FAULT_SIGMA.name: updates,
                     bus.FAULT_UPDATE.name: updates, bus.PROGNOSIS.name: updates})
    topics = summary['topics']
    # Every counted topic is checked (/diagnostics is periodic, by wall time: not counted).
    assert set(expected) == {t.name for t in COUNTED_TOPICS}
    assert set(topics) == {t.name for t in bus.ALL_TOPICS}
    for topic, count in expected.items():
        counts = topics[topic]
        assert counts['published'] == count, (topic, counts)
        assert counts['recorded'] == count, (topic, counts)
        consumers = bus.CONSUMERS.get(topic, ())
        assert counts['received'] == dict.fromkeys(consumers, count), (topic, counts)


@pytest.mark.parametrize('name', RUNS)
def test_each_run_estimates_its_own_scenario(runs, name):
    summary = runs[0][name]
    # The paper's faults from lift-off are alarmed by the filling window at 5.0 s.
    alarms = [u['t'] for u in summary['updates'] if u['kind'] == 'alarm']
    assert alarms == ([5.0] if name == 'paper' else [])
    (update,) = [u for u in summary['updates'] if u['kind'] == 'scheduled']
    assert update['t'] == pytest.approx(25.0)
    for fault in bus.FAULTS:
        seeded, estimate = update['seeded'][fault], update['estimate'][fault]
        if name == 'nominal':
            assert seeded == 0.0
        else:
            assert seeded > 0.0
        # README results table: within 5 % of the seeded value + 0.01 percentage points.
        assert abs(estimate - seeded) <= 0.05 * abs(seeded) + 0.01, (fault, estimate, seeded)
