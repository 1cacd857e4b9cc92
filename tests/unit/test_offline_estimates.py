"""Central estimates on whole flights through the offline pipeline (the same cores the
nodes run): the paper's accuracy claims, checked against the seeded faults, the honesty of
sigma, and the carry-forward of faults a window cannot observe."""
from __future__ import annotations

import numpy as np
import pytest

from ascent_model import vehicle
from ascent_sim.scenario import load_scenario
from central_ivhm.alerts import update_alerts
from central_ivhm.estimator import EstimatorConfig
from helpers import SCENARIOS
from ivhm_common import bus
from ivhm_offline.flight import run_offline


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
    # The four faults there from lift-off are alarmed by the filling window's first test
    # (5 s of data); the scheduled updates follow once the window is full.
    alarm, *scheduled = paper.updates
    assert (alarm.kind, alarm.n_samples) == ('alarm', 50)
    assert alarm.window == pytest.approx((0.1, 5.0))
    times = [u.t for u in scheduled]
    assert times[0] == pytest.approx(25.0)
    assert scheduled[0].window == pytest.approx((0.1, 25.0))
    assert np.diff(times) == pytest.approx(10.0)
    assert {u.kind for u in scheduled} == {'scheduled'}
    assert {u.n_samples for u in scheduled} == {250}


def test_paper_first_stage_estimates_within_5_percent(paper):
    scenario = paper.flight.scenario
    first_stage = [u for u in paper.updates if u.t <= 150.0]
    assert len(first_stage) == 14          # the 5.0 s alarm and 13 scheduled updates
    for u in first_stage:
        seeded = dict(zip(bus.FAULTS, scenario.fault_vector(u.t)))
        for fault in bus.FAULTS:
            assert within_tolerance(u.estimate[fault], seeded[fault]), (u.t, fault, u.estimate[fault])


def _second_stage(paper):
    """The updates whose window lies wholly after staging."""
    return [u for u in paper.updates if u.window[0] > vehicle.STAGING_TIME]


def test_paper_second_stage_thrust_gimbal_and_pitch_within_5_percent(paper):
    # Every window wholly after staging, the last ones included: there the gimbal holds
    # still (guidance terminal freeze 40 s before cut-off), the window cannot observe its
    # sluggishness and the estimate is carried forward from the last window that could.
    second_stage = _second_stage(paper)
    assert len(second_stage) == 19
    for u in second_stage:
        for fault, seeded in (('thrust_loss', 1.0), ('gimbal_sluggishness', 25.0),
                              ('pitch_sensor_gain', 0.5)):
            assert within_tolerance(u.estimate[fault], seeded), (u.t, fault, u.estimate[fault])


def test_paper_gimbal_is_held_after_the_terminal_freeze(paper):
    # Where the hold begins on the paper flight: docs/estimator.md ("The second-order
    # residual model", the holds).
    second_stage = _second_stage(paper)
    by_t = {u.t: u for u in paper.updates}
    held = [u for u in second_stage if u.held_from['gimbal_sluggishness'] is not None]
    assert len(held) >= 2                       # the hold is exercised
    assert held == second_stage[-len(held):]    # only at the end, once the gimbal is still
    assert held[0].t > vehicle.STAGING_TIME + 150.0
    for u in held:
        source = by_t[u.held_from['gimbal_sluggishness']]
        assert not u.observable['gimbal_sluggishness']
        assert source.observable['gimbal_sluggishness']
        assert source.held_from['gimbal_sluggishness'] is None
        assert u.estimate['gimbal_sluggishness'] == source.estimate['gimbal_sluggishness']
        # The held sigma only grows: it never claims more than the source window knew.
        assert u.sigma['gimbal_sluggishness'] > source.sigma['gimbal_sluggishness']
        message = update_alerts(u)['gimbal_sluggishness'].message
        assert f"(held since {source.t:.1f} s, not observable)" in message, message


def _altitude_at(paper, t_s: float) -> float:
    k = int(np.searchsorted(paper.flight.t, t_s - 1e-9))
    return float(paper.flight.channel('altitude')[k])


#: Drag acts through the dynamic pressure; the observability decision follows it, over the
#: window's last recent_s. The bounds sit outside the altitudes where the paper flight's
#: decision changes (docs/estimator.md, "The second-order residual model").
DRAG_SEEN_BELOW_FT = 320_000.0
DRAG_UNSEEN_ABOVE_FT = 355_000.0
RECENT_S = EstimatorConfig().recent_s


def test_drag_is_reported_not_observable_and_held_above_the_atmosphere(paper):
    low = [u for u in paper.updates if _altitude_at(paper, u.t - RECENT_S) < DRAG_SEEN_BELOW_FT]
    high = [u for u in paper.updates
            if _altitude_at(paper, u.t - RECENT_S) > DRAG_UNSEEN_ABOVE_FT]
    assert len(low) >= 17 and len(high) >= 16
    for u in low:
        assert u.observable['drag_increase'] and u.held_from['drag_increase'] is None, u.t
    last_seen = max((u for u in paper.updates if u.observable['drag_increase']),
                    key=lambda u: u.t)
    assert within_tolerance(last_seen.estimate['drag_increase'], 4.0)
    for u in high:
        assert not u.observable['drag_increase'], u.t
        assert u.held_from['drag_increase'] == last_seen.t
        assert u.estimate['drag_increase'] == last_seen.estimate['drag_increase']
        assert u.sigma['drag_increase'] > last_seen.sigma['drag_increase']
        message = update_alerts(u)['drag_increase'].message
        assert message.startswith('AIR DRAG') and message.endswith(
            f'(held since {last_seen.t:.1f} s, not observable)'), message


def test_observable_estimates_are_within_two_sigma_of_the_seeded_faults(paper):
    # The model-error floor of the second-order model keeps sigma honest on noise-free
    # data (what it gives: docs/estimator.md, "The second-order residual model").
    scenario = paper.flight.scenario
    for u in paper.updates:
        seeded = dict(zip(bus.FAULTS, scenario.fault_vector(u.t)))
        for fault in bus.FAULTS:
            if u.observable[fault]:
                assert abs(u.estimate[fault] - seeded[fault]) <= 2.0 * u.sigma[fault], (u.t, fault)


def test_windows_across_staging_estimate_all_four_faults(paper):
    # First sample before staging, last after (the 155, 165 and 175 s updates): every sample
    # carries its own signature, the GLS holds across the jump; measured: all within
    # tolerance, all observable (drag too: first samples at 151, 183 and 214 kft).
    straddling = [u for u in paper.updates
                  if u.window[0] < vehicle.STAGING_TIME < u.window[1]]
    assert [u.t for u in straddling] == pytest.approx([155.0, 165.0, 175.0])
    for u in straddling:
        for fault, seeded in zip(bus.FAULTS, (1.0, 4.0, 25.0, 0.5)):
            if fault != bus.DRAG_INCREASE or _altitude_at(paper, u.window[0]) < DRAG_SEEN_BELOW_FT:
                assert u.observable[fault], (u.t, fault)
            assert within_tolerance(u.estimate[fault], seeded), (u.t, fault, u.estimate[fault])
    assert straddling[0].observable[bus.DRAG_INCREASE]


def test_nominal_estimates_zero_and_no_alert(nominal):
    assert nominal.updates
    for u in nominal.updates:
        for fault in bus.FAULTS:
            assert abs(u.estimate[fault]) <= 0.01, (u.t, fault, u.estimate[fault])
        assert {a.level for a in update_alerts(u).values()} == {'OK'}


def test_step_and_ramp_faults_once_the_window_is_past_the_change():
    # The paper's claims for windows wholly after the last change (a drag step at 60 s, a
    # gimbal ramp 40 .. 60 s): all four faults for windows ending by 150 s; thrust, gimbal
    # and pitch for windows wholly after staging, to cut-off (the gimbal held at the end).
    result = run_offline(load_scenario(SCENARIOS / 'step_ramp.yaml'))
    scenario = result.flight.scenario
    settled = max(p.settled_s for p in scenario.faults.values())
    after = [u for u in result.updates if u.window[0] >= settled]
    first_stage = [u for u in after if u.t <= 150.0]
    second_stage = [u for u in after if u.window[0] > vehicle.STAGING_TIME]
    assert len(first_stage) >= 6 and len(second_stage) == 19
    for faults, updates in ((bus.FAULTS, first_stage),
                            (('thrust_loss', 'gimbal_sluggishness', 'pitch_sensor_gain'),
                             second_stage)):
        for u in updates:
            seeded = dict(zip(bus.FAULTS, scenario.fault_vector(u.t)))
            for fault in faults:
                assert within_tolerance(u.estimate[fault], seeded[fault]), (u.t, fault)
    assert any(u.held_from['gimbal_sluggishness'] is not None for u in second_stage)
