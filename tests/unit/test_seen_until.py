"""An update's ``seen_until``: the latest onset a change of each fault's WARN size would
have shown by. Thrust is seen within tenths of a second at navigation grade; a gimbal
step in the tactical-grade second stage takes seconds, and the update before it shows
says so instead of claiming the fault now."""
from __future__ import annotations

import pytest

from ascent_sim.scenario import parse_scenario
from ivhm_offline.flight import run_offline
from ivhm_cli.results.summary import update_record

THRUST, GIMBAL = 'thrust_loss', 'gimbal_sluggishness'


def records(faults: dict, seed: int, grade: str, duration_s: float) -> list[dict]:
    scenario = parse_scenario({'name': 'seen', 'faults': faults, 'duration': duration_s,
                               'noise': {'seed': seed, 'grade': grade}}, 'seen')
    return [update_record(u, scenario) for u in run_offline(scenario).updates]


def test_a_thrust_change_is_seen_up_to_the_last_few_samples():
    updates = records({THRUST: {'value': 1.82, 'onset': 106.9}}, 1, 'navigation', 140.0)
    seen = [u for u in updates if u['observable'][THRUST]]
    assert len(seen) == len(updates)
    for u in seen:
        assert u['t'] - 0.5 <= u['seen_until'][THRUST] <= u['t']
    assert all(u['seen_until'][f] is None for u in updates for f in u['observable']
               if not u['observable'][f])


def test_a_gimbal_step_not_yet_seen_is_not_claimed():
    onset_s = 163.89
    updates = records({GIMBAL: {'value': 47.29, 'onset': onset_s}}, 61388619, 'tactical', 180.0)
    first_after = next(u for u in updates if u['t'] > onset_s)
    assert first_after['kind'] == 'scheduled' and first_after['observable'][GIMBAL]
    # The update 1.1 s after the onset: its data cannot show the step yet, and it says so;
    # its estimate is the vehicle before the step, within its sigma.
    assert first_after['seen_until'][GIMBAL] < onset_s
    assert abs(first_after['estimate'][GIMBAL]) < 3.0 * first_after['sigma'][GIMBAL]


def test_a_fitted_step_is_seen_from_its_onset():
    # A gimbal step at lift-off is alarmed seconds after it, as a change: the value after
    # it holds at least from the first sample after the break.
    updates = records({GIMBAL: {'value': 20.0, 'onset': 10.0}}, 5, 'navigation', 30.0)
    alarm = updates[0]
    assert alarm['kind'] == 'alarm' and alarm['change']['hypothesis'] == GIMBAL
    assert alarm['change']['onset_s'] + 0.05 - 1e-9 <= alarm['seen_until'][GIMBAL] <= alarm['t']
    assert abs(alarm['change']['onset_s'] - 10.0) < 0.5
    assert abs(alarm['estimate'][GIMBAL] - 20.0) < 3.0 * alarm['sigma'][GIMBAL]


def test_a_recording_without_seen_until_reads_as_not_seen():
    from ivhm_common import bus
    scenario = parse_scenario({'name': 'seen', 'duration': 40.0,
                               'noise': {'seed': 3, 'grade': 'navigation'}}, 'seen')
    update = run_offline(scenario).updates[0]
    values = dict(zip(bus.FAULT_UPDATE_CHANNELS, update.fault_update_values({})))
    decoded = bus.decode_fault_update(values)['seen_until']
    assert decoded == {f: update.seen_until[f] for f in bus.FAULTS}
    assert all(update.window[0] <= v <= update.t for v in decoded.values() if v is not None)
    older = {k: v for k, v in values.items() if not k.startswith('seen_until/')}
    assert bus.decode_fault_update(older)['seen_until'] == dict.fromkeys(bus.FAULTS)
