"""Campaign files, per-flight draws, the flight results file and the campaign statistics,
without a cluster: draws against the file's ranges and a binomial bound, statistics
against hand-made flights with known answers and closed-form intervals."""
from __future__ import annotations

import errno
import json
import math
from pathlib import Path

import numpy as np
import pytest

from ascent_sim.scenario import ScenarioError, parse_scenario
from helpers import ROOT
from ivhm_app import campaign
from ivhm_app.campaign_file import load_campaign, parse_campaign
from ivhm_app.campaign_stats import (campaign_statistics, flight_facts, nees_interval,
                                     wilson_interval)
from ivhm_common.bus import FAULTS

DRAWS = {
    'name': 'draws', 'seed': 11, 'flights': 10, 'duration': 100.0,
    'groups': [
        {'name': 'free', 'weight': 2},
        {'name': 'thrust', 'faults': {
            'thrust_loss': {'value': [0.5, 2.0], 'onset': [10.0, 40.0], 'ramp': [0.0, 5.0]},
            'pitch_sensor_gain': {'value': 0.5, 'present': 0.3}}},
    ],
}


def test_draws_reproducible_within_ranges_and_present_at_its_probability():
    c = parse_campaign(DRAWS, str(ROOT / 'campaigns' / 'draws.yaml'))
    assert c.cycle == (0, 1, 0)   # weight 2 of 3, interleaved
    drawn = [c.draw(i) for i in range(3000)]
    assert drawn[5] == c.draw(5) and drawn[5] != drawn[8]
    assert [g for g, _ in drawn[:6]] == ['free', 'thrust', 'free'] * 2
    thrust = [s['faults'] for g, s in drawn if g == 'thrust']
    assert len(thrust) == 1000
    for faults in thrust:
        t = faults['thrust_loss']
        assert 0.5 <= t['value'] <= 2.0 and 10.0 <= t['onset'] <= 40.0 and 0 <= t['ramp'] <= 5
        parse_scenario({'faults': faults, 'duration': 100.0})
    present = sum('pitch_sensor_gain' in f for f in thrust)
    # Binomial(1000, 0.3): sd 14.5; 4 sd either side.
    assert abs(present - 300) < 4 * math.sqrt(1000 * 0.3 * 0.7)
    assert all(f['pitch_sensor_gain']['value'] == 0.5 for f in thrust if 'pitch_sensor_gain' in f)
    assert all(s['faults'] == {} and s['duration'] == 100.0 and 'noise' not in s
               for g, s in drawn if g == 'free')
    # Another campaign seed draws other flights.
    assert parse_campaign({**DRAWS, 'seed': 12}, 'x.yaml').draw(1) != drawn[1]


def test_grade_list_repeats_the_groups_and_seeds_the_noise():
    c = parse_campaign({**DRAWS, 'noise': {'grade': ['navigation', 'tactical'], 'scale': 2.0}},
                       'x.yaml')
    assert [g.name for g in c.groups] == ['free/navigation', 'free/tactical',
                                          'thrust/navigation', 'thrust/tactical']
    noises = [c.draw(i)[1]['noise'] for i in range(6)]
    assert {n['grade'] for n in noises} == {'navigation', 'tactical'}
    assert all(n['scale'] == 2.0 for n in noises)
    assert len({n['seed'] for n in noises}) == 6


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'campaign.yaml'
    path.write_text(text)
    return path


BAD = {
    'malformed YAML': ('groups: [\n', 'malformed YAML'),
    'unknown top field': ('flight: 3\n', "unknown field 'flight'"),
    'zero flights': ('flights: 0\n', 'flights'),
    'negative seed': ('seed: -1\n', 'seed'),
    'unknown fault': ('faults: {thrust: 1.0}\n', "faults: unknown field 'thrust'"),
    'range upside down': ('faults: {thrust_loss: [2.0, 1.0]}\n', 'faults.thrust_loss: low 2'),
    'range of three': ('faults: {thrust_loss: [1, 2, 3]}\n', 'faults.thrust_loss'),
    'probability above 1': ('faults: {thrust_loss: {value: 1, present: 1.5}}\n', 'present'),
    'missing value': ('faults: {thrust_loss: {onset: 3}}\n', 'faults.thrust_loss.value: missing'),
    'beyond the fault model': ('faults: {thrust_loss: [0, 120]}\n', 'thrust_loss: must be <= 100'),
    'onset beyond duration': ('duration: 50\nfaults: {drag_increase: {value: 1, onset: [0, 60]}}\n',
                              'onset'),
    'unknown grade': ('noise: {grade: consumer}\n', 'noise.grade'),
    'group without name': ('groups: [{faults: {}}]\n', 'groups[0].name: missing'),
    'duplicate group': ('groups: [{name: a}, {name: a}]\n', "'a' given twice"),
    'faults beside groups': ('faults: {}\ngroups: [{name: a}]\n', 'inside groups'),
    'missing base scenario': ('scenario: nowhere.yaml\n', 'cannot read scenario file'),
}


@pytest.mark.parametrize('text,needle', BAD.values(), ids=BAD.keys())
def test_bad_campaign_file_names_the_field(tmp_path, text, needle):
    with pytest.raises(ScenarioError) as bad:
        load_campaign(write(tmp_path, text))
    assert needle in str(bad.value) and '\n' not in str(bad.value)


def test_base_scenario_relative_to_the_campaign_file(tmp_path):
    (tmp_path / 'base.yaml').write_text('name: base\nduration: 80\nfaults: {drag_increase: 3}\n')
    c = load_campaign(write(tmp_path, 'scenario: base.yaml\nfaults: {thrust_loss: 1.0}\n'))
    _, s = c.draw(0)
    assert s['duration'] == 80 and s['faults']['drag_increase'] == 3
    assert s['faults']['thrust_loss'] == {'value': 1.0, 'onset': 0.0, 'ramp': 0.0}


# ----------------------------------------------------------------------------- results file
def test_flights_file_cuts_an_unfinished_line_and_a_failed_write(tmp_path, monkeypatch):
    path = tmp_path / 'flights.jsonl'
    path.write_text('{"index": 3}\n{"index": 0}\n{"ind')
    results = campaign.FlightsFile(path)
    assert results.done == {0, 3}
    results.append({'index': 1})
    calls = []

    def full(fd):
        calls.append(fd)
        raise OSError(errno.ENOSPC, 'No space left on device')

    monkeypatch.setattr(campaign.os, 'fsync', full)
    with pytest.raises(campaign.CampaignError, match='No space left on device.*3 flights kept'):
        results.append({'index': 2, 'pad': 'x' * 10000})
    assert calls
    assert [json.loads(line)['index'] for line in path.read_text().splitlines()] == [3, 0, 1]


# ----------------------------------------------------------------------------- statistics
def _update(t: float, alerts: dict[str, str], estimate: dict[str, float] | None = None,
            sigma: float = 0.1, seeded: dict[str, float] | None = None) -> dict:
    zero = dict.fromkeys(FAULTS, 0.0)
    return {'t': t, 'window': [t - 25.0, t], 'estimate': {**zero, **(estimate or {})},
            'sigma': dict.fromkeys(FAULTS, sigma), 'seeded': {**zero, **(seeded or {})},
            'observable': dict.fromkeys(FAULTS, True),
            'alerts': {**dict.fromkeys(FAULTS, 'OK'), **alerts}}


def _record(index: int, faults: dict, updates: list[dict]) -> dict:
    return {'index': index, 'seed': index, 'scenario': {'name': f'f{index}', 'faults': faults},
            'staging_time_s': 150.0, 'updates': updates}


def test_statistics_of_known_flights():
    ok = {}
    free = [_record(0, {}, [_update(t, ok) for t in (25, 35, 45, 155)]),
            _record(1, {}, [_update(25, ok), _update(35, {'drag_increase': 'WARN'}),
                            _update(45, ok), _update(155, ok)])]
    thrust = {'thrust_loss': {'value': 1.0, 'onset': 30.0}}
    seeded = [
        # Onset 30 s: the 45 s update is the first whose window (20-45 s) holds the step,
        # the 65 s the first wholly after it; WARN at 45 s: 15 s delay.
        _record(2, thrust, [_update(25, ok),
                            _update(45, {'thrust_loss': 'WARN'}, {'thrust_loss': 0.7},
                                    seeded={'thrust_loss': 1.0}),
                            _update(65, {'thrust_loss': 'WARN'}, {'thrust_loss': 1.2},
                                    seeded={'thrust_loss': 1.0}),
                            _update(175, {'thrust_loss': 'ERROR'}, {'thrust_loss': 0.9},
                                    seeded={'thrust_loss': 1.0})]),
        _record(3, {'thrust_loss': 0.2}, [_update(t, ok, {'thrust_loss': 0.2},
                                                  seeded={'thrust_loss': 0.2}) for t in (25, 35)]),
    ]
    s = campaign_statistics(flight_facts(r) for r in free + seeded)
    assert s['flights'] == 4 and set(s['by_grade']) == {'noise-free'}
    drag, t = s['aggregate']['drag_increase'], s['aggregate']['thrust_loss']
    assert drag['false_alarm_rate_update'] == 1 / 8 and drag['false_alarm_rate_flight'] == 0.5
    assert t['false_alarm_rate_flight'] == 0.0
    assert s['by_phase']['stage1']['drag_increase']['false_alarm_rate_update'] == 1 / 6
    assert s['by_phase']['stage2']['drag_increase']['false_alarm_rate_update'] == 0.0
    assert s['false_alarms']['flights_alarmed'] == 1 and s['false_alarms']['rate_update'] == 1 / 8
    assert t['seeded_flights'] == 2 and t['missed_detection_rate'] == 0.5
    assert t['missed_detection_rate_above_warn'] == 0.0   # 0.2 % is below WARN (0.5 %)
    assert t['detection_delay_median_s'] == 15.0
    # Thrust errors of the constant-fault windows: 0.2 (65 s), -0.1 (175 s), 0 (flight 3 x2,
    # the 25 s window of flight 2, the fault-free flights x8); the 45 s window holds the step
    # and is left out.
    assert t['updates'] == 13
    assert t['rmse'] == pytest.approx(math.sqrt((0.04 + 0.01) / 13))
    assert t['nees'] == pytest.approx((4.0 + 1.0) / 13)
    # Stage 2: the 175 s window (-0.1) and the fault-free 155 s ones (0).
    assert s['by_phase']['stage2']['thrust_loss']['rmse'] == pytest.approx(math.sqrt(0.01 / 3))
    assert t['crlb'] is None and t['efficiency'] is None
    assert s['confusion']['none'] == {'flights': 2, 'thrust_loss': 0, 'drag_increase': 1,
                                      'gimbal_sluggishness': 0, 'pitch_sensor_gain': 0,
                                      'none': 1}
    assert s['confusion']['thrust_loss']['thrust_loss'] == 1
    # Flight 2's first thrust alarm (45 s) is in the window across its step; the 65 s one
    # is not. Flight 1's drag alarm is in a fault-free window.
    assert s['confusion_settled']['thrust_loss']['thrust_loss'] == 1
    assert s['confusion_settled']['none']['drag_increase'] == 1
    bins = t['by_size']
    assert sum(b['flights'] for b in bins) == 2
    assert bins[0]['detection_probability'] == 0.0 and bins[-1]['detection_probability'] == 1.0


def test_efficiency_with_a_bound():
    records = [_record(i, {}, [{**_update(25, {}, {'pitch_sensor_gain': e}),
                                'crlb': dict.fromkeys(FAULTS, 0.05)}])
               for i, e in enumerate((0.1, -0.1))]
    p = campaign_statistics(flight_facts(r) for r in records)['aggregate']['pitch_sensor_gain']
    assert p['crlb'] == pytest.approx(0.05) and p['efficiency'] == pytest.approx(0.25)


def test_intervals_closed_form():
    # chi-square(1) 2.5 % and 97.5 % points; Wilson for 0 of 10 at 95 %: z^2 / (n + z^2).
    assert nees_interval(1) == pytest.approx([9.821e-4, 5.0239], rel=1e-3)
    z2 = 1.959964 ** 2
    assert wilson_interval(0, 10) == pytest.approx([0.0, z2 / (10 + z2)], rel=1e-5)
    assert wilson_interval(0, 0) is None


def test_shipped_campaigns_load():
    files = sorted((ROOT / 'campaigns').glob('*.yaml'))
    assert files
    for path in files:
        c = load_campaign(path)
        assert c.flights >= 1 and c.groups
        np.testing.assert_equal(len(c.cycle), sum(g.weight for g in c.groups))


def test_anomaly_draws_follow_the_noise_seed_and_take_either_sign():
    spec = {'name': 'a', 'seed': 5, 'flights': 40, 'groups': [
        {'name': 'tilt', 'anomalies': {'thrust_misalignment': {'value': [-0.5, 0.5],
                                                               'onset': [30.0, 60.0]}}},
        {'name': 'plain', 'faults': {'thrust_loss': [0.0, 1.0]}}]}
    c = parse_campaign(spec, 'a.yaml')
    plain = parse_campaign({**spec, 'groups': [{'name': 'tilt'}, spec['groups'][1]]}, 'b.yaml')
    values = []
    for i in range(40):
        group, scenario = c.draw(i)
        if group == 'tilt':
            tilt = scenario['anomalies']['thrust_misalignment']
            assert -0.5 <= tilt['value'] <= 0.5 and 30.0 <= tilt['onset'] <= 60.0
            values.append(tilt['value'])
            parse_scenario(scenario)
            # The anomalies are drawn after everything else: the rest is as without them.
            assert {k: v for k, v in scenario.items() if k != 'anomalies'} == plain.draw(i)[1]
        else:
            # A group without anomalies draws exactly as a campaign without any.
            assert 'anomalies' not in scenario
            assert scenario['faults'] == plain.draw(i)[1]['faults']
    assert min(values) < 0.0 < max(values)


@pytest.mark.parametrize('anomalies, needle', [
    ({'thrust_misalignment': {'value': [0.0, 3.0]}}, 'anomalies.thrust_misalignment'),
    ({'bent_nozzle': 1.0}, 'bent_nozzle'),
    ({'accelerometer_bias': {'value': [-2000.0, 0.0]}}, 'anomalies.accelerometer_bias'),
])
def test_bad_anomaly_draw_names_the_field(anomalies, needle):
    with pytest.raises(ScenarioError, match=needle):
        parse_campaign({'groups': [{'name': 'g', 'anomalies': anomalies}]}, 'c.yaml')


def _anomaly_record(index: int, anomalies: dict, levels: list[tuple[float, str, str]],
                    noise: str = 'navigation') -> dict:
    """Updates at the given t with the anomaly level and one named fault's level."""
    record = _record(index, {}, [{**_update(t, {'drag_increase': named}),
                                  'alerts': {**_update(t, {'drag_increase': named})['alerts'],
                                             'unmodeled_anomaly': anomaly}}
                                 for t, anomaly, named in levels])
    record['scenario'].update({'anomalies': anomalies, 'noise': {'seed': 1, 'grade': noise}})
    return record


def test_anomaly_statistics_of_known_flights():
    tilt = lambda v: {'thrust_misalignment': {'value': v, 'onset': 50.0}}  # noqa: E731
    records = [
        # Detected 5 s after onset, then a named alarm as well.
        _anomaly_record(0, tilt(0.01), [(45, 'OK', 'OK'), (55, 'ERROR', 'OK'), (65, 'WARN', 'WARN')]),
        # Detected 25 s after onset: beyond the 20 s horizon.
        _anomaly_record(1, tilt(0.01), [(55, 'OK', 'OK'), (65, 'OK', 'OK'), (75, 'WARN', 'OK')]),
        # Missed, a named fault alarmed instead; the anomaly alarm before the onset is early.
        _anomaly_record(2, tilt(-0.002), [(35, 'WARN', 'OK'), (55, 'OK', 'WARN')]),
        # No anomaly: an anomaly alarm is a false alarm.
        _anomaly_record(3, {}, [(25, 'OK', 'OK'), (35, 'WARN', 'OK')]),
        _anomaly_record(4, {}, [(25, 'OK', 'OK')]),
    ]
    s = campaign_statistics(flight_facts(r) for r in records)
    nav = s['anomalies']['navigation']
    assert nav['false_alarms']['fault_free'] == {
        'flights': 2, 'flights_alarmed': 1, 'rate_flight': 0.5,
        'rate_flight_interval': wilson_interval(1, 2)}
    k = nav['kinds']['thrust_misalignment']
    assert (k['flights'], k['detected'], k['detected_within_horizon']) == (3, 2, 1)
    assert k['detection_delay_median_s'] == 15.0
    assert (k['named_fault_instead'], k['named_fault_as_well'], k['alarm_before_onset']) == (1, 1, 1)
    sizes = [(b['size'], b['flights'], b['detected_within_horizon']) for b in k['by_size']]
    assert sizes[0] == ([0.002, pytest.approx(0.002 + 0.008 / 6)], 1, 0)
    assert sizes[-1][1:] == (2, 1)
    assert k['smallest_size_detected_95'] is None     # 1 of 2 in the top bin
    # Anomaly flights are not fault-free flights of the named-fault statistics.
    assert s['false_alarms']['fault_free_flights'] == 2
