"""``--estimator`` through the distributed nodes: ``run`` and ``replay`` with a persistent
mode give the offline pipeline's estimates for the same options (the launcher passes the
options as central-node parameters), and the summary names the options."""
from __future__ import annotations

import json

import pytest

from ascent_sim.scenario import load_scenario
from helpers import SCENARIOS, assert_estimates_equal_offline, ivhm
from ivhm_common import bus
from ivhm_offline.flight import run_offline

SCENARIO = SCENARIOS / 'paper.yaml'
#: Long enough for updates with an arrival cost (from the 55 s update on).
DURATION_S = 80.0


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('modes')
    run = ivhm('run', '--scenario', str(SCENARIO), '--duration', str(DURATION_S),
               '--estimator', 'mode=monotone', '--out', str(tmp / 'run'))
    assert run.returncode == 0, run.stderr
    replay = ivhm('replay', str(tmp / 'run' / 'flight.mcap'), '--estimator', 'mode=persistent',
                  '--estimator', 'monotone_tolerance_sigma=0.5', '--out', str(tmp / 'replay'))
    assert replay.returncode == 0, replay.stderr
    return {name: json.loads((tmp / name / 'summary.json').read_text())
            for name in ('run', 'replay')}


@pytest.mark.parametrize('name, options', [
    ('run', {'mode': 'monotone'}),
    ('replay', {'mode': 'persistent', 'monotone_tolerance_sigma': 0.5})])
def test_distributed_estimates_equal_the_offline_ones_of_the_same_mode(runs, name, options):
    summary = runs[name]
    assert summary['estimator'] == options
    offline = assert_estimates_equal_offline(summary['updates'], SCENARIO, DURATION_S, options)
    window = run_offline(load_scenario(SCENARIO), DURATION_S).updates
    # The filling window's alarm of the paper's faults at 5.0 s, then the scheduled updates.
    assert [u.t for u in offline] == pytest.approx([5.0] + [25.0 + 10 * k for k in range(6)])
    # The mode took effect: with the arrival cost, the 55 s update's sigmas are below the
    # window GLS's.
    assert window[4].t == pytest.approx(55.0)
    assert all(offline[4].sigma[f] < window[4].sigma[f] for f in bus.FAULTS)
