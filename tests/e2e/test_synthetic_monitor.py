"""A fifth health monitor added through its record alone (a JSON record named by
IVHM_MONITORS, and the plug-in tests/plugins/synthetic_monitor.py that is its node and
offline core), flown offline and distributed by the unchanged command line: the central
node estimates its new fault within 5 % + 0.01 pp of the seeded value, and the four paper
faults as well as without it (docs/architecture.md, "Add a monitor")."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from helpers import ROOT, cli_env, ivhm

pytestmark = pytest.mark.e2e

PLUGIN = ROOT / 'tests' / 'plugins' / 'synthetic_monitor.py'
FAULT = 'synthetic_fault'
SEEDED_PCT = 3.0
NOISE_SIGMA = 1e-5   # rad/s: the noise-free bus's residual noise floor at channel scale 1
DURATION_S = 60.0
PAPER = {'thrust_loss': 1.0, 'drag_increase': 4.0, 'gimbal_sluggishness': 25.0,
         'pitch_sensor_gain': 0.5}
RECORD = {
    'name': 'synthetic_hm', 'package': 'synthetic_hm', 'node': str(PLUGIN),
    'inputs': ['VEHICLE_STATE'],
    'residual_topic': '/synthetic/residual', 'signature_topic': '/synthetic/signature',
    'residual_channels': [{'name': 'synthetic_rate', 'unit': 'rad/s', 'scale': 1.0,
                           'model_error_fraction': 0.0, 'white_sigma': NOISE_SIGMA}],
    'signs': [{'name': FAULT, 'label': 'SYNTHETIC ACTUATOR', 'short': 'synth',
               'prior_sigma_pct': 10.0, 'warn_pct': 1.0, 'error_pct': 5.0}],
    'offline': f'{PLUGIN}:offline_synthetic',
    'parameters': {'fault_pct': SEEDED_PCT, 'noise_sigma': NOISE_SIGMA, 'seed': 11},
}


@pytest.fixture(scope='module')
def flights(tmp_path_factory):
    """summary.json of the paper flight with the plug-in: offline, distributed, and offline
    with navigation-grade sensor noise (the new channel's noise from its record, the
    others' from the calibration)."""
    tmp = tmp_path_factory.mktemp('synthetic')
    record = tmp / 'synthetic_hm.json'
    record.write_text(json.dumps(RECORD))
    faults = {**PAPER, FAULT: SEEDED_PCT}
    scenario = tmp / 'paper_synthetic.yaml'
    scenario.write_text(json.dumps({'name': 'paper_synthetic', 'faults': faults}))
    noisy = tmp / 'paper_synthetic_noisy.yaml'
    noisy.write_text(json.dumps({'name': 'paper_synthetic_noisy', 'faults': faults,
                                 'noise': {'seed': 1, 'grade': 'navigation'}}))
    env = cli_env(IVHM_MONITORS=str(record))
    summaries = {}
    for how, extra in (('offline', ['--offline']), ('distributed', []),
                       ('offline_noisy', ['--offline'])):
        out = tmp / how
        run = ivhm('run', '--scenario', str(noisy if how.endswith('noisy') else scenario),
                   '--duration', str(DURATION_S),
                   '--out', str(out), *extra, env=env)
        assert run.returncode == 0, run.stderr
        summaries[how] = json.loads((out / 'summary.json').read_text())
    return summaries


@pytest.mark.parametrize('how', ['offline', 'distributed', 'offline_noisy'])
def test_the_new_fault_is_estimated_within_5_percent(flights, how):
    # The faults from lift-off are alarmed by the filling window before 25 s; then the
    # scheduled updates.
    alarms = [u['t'] for u in flights[how]['updates'] if u['kind'] == 'alarm']
    assert alarms and max(alarms) < 25.0
    updates = [u for u in flights[how]['updates'] if u['kind'] == 'scheduled']
    assert [u['t'] for u in updates] == pytest.approx([25.0, 35.0, 45.0, 55.0])
    for update in updates:
        assert update['seeded'][FAULT] == SEEDED_PCT
        assert update['observable'][FAULT]
        assert update['estimate'][FAULT] == pytest.approx(SEEDED_PCT,
                                                          abs=0.05 * SEEDED_PCT + 0.01)


@pytest.mark.parametrize('how', ['offline', 'distributed'])
def test_the_paper_faults_are_estimated_beside_it(flights, how):
    last = flights[how]['updates'][-1]
    for fault, seeded in PAPER.items():
        assert last['estimate'][fault] == pytest.approx(seeded, abs=0.05 * seeded + 0.01), fault


def test_the_distributed_flight_is_the_offline_one(flights):
    offline, distributed = flights['offline']['updates'], flights['distributed']['updates']
    assert len(distributed) == len(offline)
    for d, o in zip(distributed, offline):
        assert set(d['estimate']) == {*PAPER, FAULT}
        for fault in d['estimate']:
            assert d['estimate'][fault] == pytest.approx(o['estimate'][fault], rel=1e-9,
                                                         abs=1e-12)
            assert d['sigma'][fault] == pytest.approx(o['sigma'][fault], rel=1e-9, abs=1e-12)
        assert d['alerts'] == o['alerts']
    assert flights['distributed']['lost'] == 0
    topics = flights['distributed']['topics']
    for topic in ('/synthetic/residual', '/synthetic/signature'):
        assert topics[topic]['published'] == topics[topic]['recorded'] > 0, topic


@pytest.mark.parametrize('record, named', [
    ({'name': 'x', 'bogus': 1}, 'bogus'),
    ({**RECORD, 'inputs': ['NO_SUCH_TOPIC']}, 'NO_SUCH_TOPIC'),
    ({**RECORD, 'signs': ['no_such_fault']}, 'no_such_fault'),
], ids=['unknown field', 'unknown input', 'unknown fault'])
def test_a_bad_record_is_bad_input(tmp_path, record, named):
    path = tmp_path / 'bad.json'
    path.write_text(json.dumps(record))
    run = ivhm('run', '--offline', '--out', str(tmp_path / 'out'),
               env=cli_env(IVHM_MONITORS=str(path)))
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0] and 'IVHM_MONITORS' in lines[0], lines
    assert not (tmp_path / 'out').exists()
