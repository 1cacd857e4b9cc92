"""The distributed data path at full speed (``--rate 0``) over the first stage: every
subscriber and the recorder get every sample, and the estimates equal the in-process
(offline) computation of the same cores, on the navigation-grade noisy paper scenario (the
central node told the sensor grade by the launcher)."""
from __future__ import annotations

import json

import pytest

from ascent_sim.scenario import load_scenario
from helpers import SCENARIOS, assert_estimates_equal_offline, ivhm
from ivhm_bag.bag import read_bag
from ivhm_common import bus
from ivhm_cli.results import traffic
from ivhm_offline.flight import run_offline

SCENARIO = SCENARIOS / 'paper_noisy.yaml'
DURATION_S = 160.0
#: Samples at 0.0, 0.1, ... 159.9 s; the gimbal residual needs two samples.
N_SAMPLES = round(DURATION_S / bus.SAMPLE_INTERVAL_S)
#: Windows of 250 samples ending at 25.0 s, then every 10 s up to the last sample; before
#: them the filling window's alarms of this flight's faults from lift-off (thrust and pitch
#: at 5.0 s, drag at 9.0 s, the gimbal at 21.0 s).
N_SCHEDULED = len(range(250, N_SAMPLES, 100))
ALARM_TIMES = [5.0, 9.0, 21.0]
N_UPDATES = len(ALARM_TIMES) + N_SCHEDULED


@pytest.fixture(scope='module')
def distributed(tmp_path_factory):
    out = tmp_path_factory.mktemp('run')
    done = ivhm('run', '--scenario', str(SCENARIO), '--duration', str(DURATION_S),
                '--rate', '0', '--out', str(out))
    assert done.returncode == 0, done.stderr
    return out, json.loads((out / 'summary.json').read_text())


def expected_count(topic: bus.Topic) -> int:
    if topic in (bus.GIMBAL_RESIDUAL, bus.GIMBAL_SIGNATURE):
        return N_SAMPLES - 1
    if topic in (bus.FAULT_ESTIMATE, bus.FAULT_SIGMA, bus.FAULT_UPDATE, bus.PROGNOSIS):
        return N_UPDATES
    return N_SAMPLES


@pytest.mark.parametrize('topic', traffic.COUNTED_TOPICS, ids=lambda t: t.name)
def test_every_subscriber_and_the_recorder_get_every_sample(distributed, topic):
    out, summary = distributed
    n = expected_count(topic)
    entry = summary['topics'][topic.name]
    assert entry['published'] == n
    assert entry['received'] == {node: n for node in bus.CONSUMERS.get(topic.name, ())}
    assert entry['recorded'] == n
    assert read_bag(out / 'flight.mcap').counts()[topic.name] == n


def test_nothing_lost_and_every_node_accounted_for(distributed):
    _, summary = distributed
    assert summary['lost'] == 0
    assert summary['unaccounted'] == []
    # Every node stopped in order: the simulator by itself at the end of its flight.
    assert summary['stopped_by'] == {'recorder': 'SIGINT', 'propulsion_hm': 'SIGINT',
                                     'gnc_hm': 'SIGINT', 'gimbal_hm': 'SIGINT',
                                     'central_ivhm': 'SIGINT', 'ascent_prognosis': 'SIGINT',
                                     'ascent_sim': 'exited'}


def test_distributed_estimates_equal_the_offline_ones(distributed):
    _, summary = distributed
    offline = assert_estimates_equal_offline(summary['updates'], SCENARIO, DURATION_S)
    assert len(offline) == N_UPDATES
    assert [u['t'] for u in summary['updates'] if u['kind'] == 'alarm'] == ALARM_TIMES
    # The noisy bus is diagnosed as such: thrust, drag and pitch alerted through stage 1.
    for record in summary['updates']:
        if record['t'] <= 150.0 and record['kind'] == 'scheduled':
            assert {record['alerts'][f] for f in (bus.THRUST_LOSS, bus.DRAG_INCREASE,
                                                  bus.PITCH_SENSOR_GAIN)} <= {'WARN', 'ERROR'}


def test_the_distributed_prognosis_is_the_offline_one(distributed):
    """Same facts and calls from the node as from the core in process; the flight cut
    short by --duration has no outcome."""
    _, summary = distributed
    offline = run_offline(load_scenario(SCENARIO), DURATION_S)
    assert summary['outcome'] is None and offline.outcome is None
    assert len(summary['prognosis']) == len(offline.prognosis) == N_UPDATES
    for record, expected in zip(summary['prognosis'], offline.prognosis, strict=True):
        for key, value in expected.items():
            if key == 'cpu_s':
                continue
            if isinstance(value, float):
                assert record[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
            else:
                assert record[key] == value, key
        assert record['advisory'] == bus.NOMINAL_ADVISORY   # the paper's faults: 1 % thrust
        assert record['delta_v_margin_ft_s'] > 1500.0
