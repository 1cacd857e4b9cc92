"""Central estimates on whole flights through the offline pipeline (the same cores the
nodes run): the paper's accuracy claims, checked against the seeded faults."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ascent_sim import bus, vehicle
from ascent_sim.scenario import load_scenario
from central_ivhm.alerts import update_alerts
from ivhm_app.offline import run_offline

SCENARIOS = Path(__file__).resolve().parent.parent / 'scenarios'


def within_tolerance(estimate: float, seeded: float) -> bool:
    """The issue's bound: |f_hat - f| <= 0.05 |f| + 0.01 percentage points."""
    return abs(estimate - seeded) <= 0.05 * abs(seeded) + 0.01


@pytest.fixture(scope='module')
def paper():
    return run_offline(load_scenario(SCENARIOS / 'paper.yaml'))


@pytest.fixture(scope='module')
def nominal():
    return run_offline(load_scenario(SCENARIOS / 'nominal.yaml'))


def test_first_update_fills_the_window_then_every_10_s(paper):
    times = [u.t for u in paper.updates]
    assert times[0] == pytest.approx(25.0)
    assert paper.updates[0].window == pytest.approx((0.1, 25.0))
    assert np.diff(times) == pytest.approx(10.0)
    assert {u.n_samples for u in paper.updates} == {250}


def test_paper_first_stage_estimates_within_5_percent(paper):
    scenario = paper.flight.scenario
    first_stage = [u for u in paper.updates if u.t <= 150.0]
    assert len(first_stage) == 13
    for u in first_stage:
        seeded = dict(zip(bus.FAULTS, scenario.fault_vector(u.t)))
        for fault in bus.FAULTS:
            assert within_tolerance(u.estimate[fault], seeded[fault]), (u.t, fault, u.estimate[fault])


def test_paper_second_stage_thrust_and_pitch_within_5_percent(paper):
    second_stage = [u for u in paper.updates if u.window[0] > vehicle.STAGING_TIME]
    assert len(second_stage) >= 18
    for u in second_stage:
        assert within_tolerance(u.estimate['thrust_loss'], 1.0), u
        assert within_tolerance(u.estimate['pitch_sensor_gain'], 0.5), u


def test_paper_second_stage_gimbal_while_the_gimbal_moves(paper):
    # Towards cut-off (guidance terminal freeze) the gimbal holds still: little servo-rate
    # information, the sigma grows, and at the end the estimate is flagged not observable.
    second_stage = [u for u in paper.updates if u.window[0] > vehicle.STAGING_TIME]
    precise = [u for u in second_stage if u.sigma['gimbal_sluggishness'] < 1.0]
    assert len(precise) >= len(second_stage) // 2   # measured: 12 of 19
    for u in precise:
        assert within_tolerance(u.estimate['gimbal_sluggishness'], 25.0), u
    for u in second_stage:
        if u.observable['gimbal_sluggishness']:
            assert abs(u.estimate['gimbal_sluggishness'] - 25.0) <= 2.0 * u.sigma['gimbal_sluggishness']


def test_drag_is_reported_unobservable_above_the_atmosphere(paper):
    late = [u for u in paper.updates if u.window[0] > 250.0]
    assert late
    for u in late:
        assert not u.observable['drag_increase']
        assert u.estimate['drag_increase'] == 0.0
        # The sigma says it: most of the prior's 3.16 % is left.
        assert u.sigma['drag_increase'] > 2.0


def test_nominal_estimates_zero_and_no_alert(nominal):
    assert nominal.updates
    for u in nominal.updates:
        for fault in bus.FAULTS:
            assert abs(u.estimate[fault]) <= 0.01, (u.t, fault, u.estimate[fault])
        assert {a.level for a in update_alerts(u).values()} == {'OK'}


def test_step_and_ramp_faults_once_the_window_is_past_the_change():
    result = run_offline(load_scenario(SCENARIOS / 'step_ramp.yaml'), duration_s=150.0)
    scenario = result.flight.scenario
    settled = max(p.settled_s for p in scenario.faults.values())
    after = [u for u in result.updates if u.window[0] >= settled]
    assert len(after) >= 6
    for u in after:
        seeded = dict(zip(bus.FAULTS, scenario.fault_vector(u.t)))
        for fault in bus.FAULTS:
            assert within_tolerance(u.estimate[fault], seeded[fault]), (u.t, fault)
