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
from scipy import stats

from ascent_sim.scenario import ScenarioError, parse_scenario
from helpers import ROOT
from ivhm_cli.campaigns import runner, statistics
from ivhm_cli.campaigns.spec import load_campaign, parse_campaign
from ivhm_cli.campaigns.statistics import (campaign_statistics, flight_facts, nees_interval,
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
    results = runner.FlightsFile(path)
    assert results.done == {0, 3}
    results.append({'index': 1})
    calls = []

    def full(fd):
        calls.append(fd)
        raise OSError(errno.ENOSPC, 'No space left on device')

    monkeypatch.setattr(runner.os, 'fsync', full)
    with pytest.raises(runner.CampaignError, match='No space left on device.*3 flights kept'):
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
    s = campaign_statistics(free + seeded)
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
    p = campaign_statistics(records)['aggregate']['pitch_sensor_gain']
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


# ----------------------------------------------------------------------------- onset figures
def _changed(update: dict, fault: str, onset_s: float, sigma_s: float, kind: str) -> dict:
    return {**update, 'kind': kind, 'change': {'hypothesis': fault, 'faults': [fault],
                                               'onset_s': onset_s, 'onset_sigma_s': sigma_s}}


def _onset_flights() -> list[dict]:
    thrust = 'thrust_loss'
    return [
        _record(0, {}, [_update(25, {}), _update(35, {'drag_increase': 'WARN'},
                                                 {'drag_increase': 3.0})]),
        # Step of 1 % at 100 s. The alarm update at 105 s (between the scheduled ones) is
        # right on thrust but also names drag; 115 s is over twice the size; 125 s right
        # and alone. The change fit says 100.5 +- 0.25 s.
        _record(1, {thrust: {'value': 1.0, 'onset': 100.0}}, [
            _update(95, {}),
            _changed(_update(105, {thrust: 'WARN', 'drag_increase': 'ERROR'},
                             {thrust: 0.9, 'drag_increase': -60.0}), thrust, 100.5, 0.25,
                     'alarm'),
            _update(115, {thrust: 'ERROR'}, {thrust: 2.5}),
            _update(125, {thrust: 'WARN'}, {thrust: 1.0})]),
        # Step of 2 % at 200 s: wrong sign first (215 s), right and alone at 225 s, whose
        # change fit says 199 +- 1 s.
        _record(2, {thrust: {'value': 2.0, 'onset': 200.0}}, [
            _update(215, {thrust: 'WARN'}, {thrust: -0.8}),
            _changed(_update(225, {thrust: 'WARN'}, {thrust: 1.5}), thrust, 199.0, 1.0,
                     'scheduled')]),
        # A pitch ramp never alarmed: a false negative (0.5 % is above WARN, 0.25 %).
        _record(3, {'pitch_sensor_gain': {'value': 0.5, 'onset': 50.0, 'ramp': 20.0}},
                [_update(t, {}) for t in (45, 55, 65, 75)]),
    ]


def test_an_ambiguity_group_holding_the_seeded_fault_is_not_a_false_isolation():
    drag, thrust = 'drag_increase', 'thrust_loss'
    seeded = {drag: {'value': 4.0, 'onset': 30.0}}
    ambiguous = {**_update(31, {drag: 'WARN', thrust: 'WARN'}, {drag: 4.0}),
                 'isolation': [drag, thrust]}
    wrong_group = {**_update(31, {drag: 'WARN', thrust: 'WARN', 'pitch_sensor_gain': 'WARN'},
                             {drag: 4.0}), 'isolation': [thrust, 'pitch_sensor_gain']}
    s = campaign_statistics([
        _record(0, seeded, [ambiguous, _update(35, {drag: 'WARN'}, {drag: 4.0})]),
        _record(1, seeded, [wrong_group, _update(35, {drag: 'WARN'}, {drag: 4.0})])])
    row = s['onsets']['step'][drag]
    # Flight 0 named {drag, thrust} together, then drag alone; flight 1 named a group
    # without the seeded fault.
    assert (row['flights'], row['ambiguous_flights'], row['false_isolation_flights']) == (2, 1, 1)
    assert row['wrongly_named'] == {**dict.fromkeys(FAULTS, 0), thrust: 1, 'pitch_sensor_gain': 1}


def test_consistency_takes_the_truth_at_seen_until_and_at_the_update_time():
    gimbal = 'gimbal_sluggishness'
    seeded = {gimbal: {'value': 40.0, 'onset': 163.9}}
    zero = dict.fromkeys(FAULTS, 0.0)
    # 165 s: the step at 163.9 s is after what the window can show (seen until 155 s);
    # 175 s: still across the onset, seen until 170 s, the step fitted.
    early = {**_update(165, {}, {gimbal: 0.3}, sigma=0.5, seeded={gimbal: 40.0}),
             'seen_until': {**dict.fromkeys(FAULTS, 164.9), gimbal: 155.0}}
    later = {**_update(175, {gimbal: 'ERROR'}, {gimbal: 39.5}, sigma=0.5,
                       seeded={gimbal: 40.0}),
             'seen_until': {**dict.fromkeys(FAULTS, 174.9), gimbal: 170.0}}
    before = _update(145, {}, {gimbal: -0.2}, sigma=0.5, seeded=zero)   # no seen_until
    s = campaign_statistics([_record(0, seeded, [before, early, later])])
    row = s['consistency'][gimbal]
    # Across the onset (165 and 175 s): z = 0.3 / 0.5 against 0 at 155 s, -0.5 / 0.5 at 170 s.
    assert row['across_onset']['updates'] == 2
    assert row['across_onset']['mean_z2'] == pytest.approx((0.6 ** 2 + 1.0) / 2)
    assert row['across_onset']['max_abs_z'] == pytest.approx(1.0)
    # Against the value at the update time the 165 s window is 79.4 sigma off.
    assert row['across_onset_now']['max_abs_z'] == pytest.approx(39.7 / 0.5)
    assert row['constant'] == {'updates': 1, 'mean_z2': pytest.approx(0.16),
                               'max_abs_z': pytest.approx(0.4)}
    assert row['all']['updates'] == 3


def test_onset_figures_of_known_flights():
    s = campaign_statistics(_onset_flights())
    step = s['onsets']['step']['thrust_loss']
    assert step['flights'] == 2
    assert step['false_isolation_flights'] == 1 and step['false_isolation_rate'] == 0.5
    assert step['wrongly_named'] == {**dict.fromkeys(FAULTS, 0), 'drag_increase': 1}
    assert (step['wrong_sign_flights'], step['oversize_flights'],
            step['misdiagnosis_flights']) == (1, 1, 2)
    # First correct alarm: 105 s (5 s after its onset) and 225 s (25 s).
    assert step['correct_alarm_flights'] == 2
    assert step['correct_alarm_delay_median_s'] == 15.0
    assert step['correct_alarm_delay_p95_s'] == pytest.approx(5.0 + 0.95 * 20.0)
    # Least mean delays from the first windows after the onsets (125 s, 225 s; sigma 0.1 %
    # over 25 s): |ln alpha| / I + 1 s, alpha = 1e-3 / (200 tests x 249 onsets x 4 faults),
    # I = size^2 / (2 sigma^2 25 s) = 2 and 8 per s.
    ln_alpha = abs(math.log(1e-3 / (200 * 249 * 4)))
    least = (ln_alpha / 2.0 + 1.0, ln_alpha / 8.0 + 1.0)
    assert step['least_delay_mean_s'] == pytest.approx(sum(least) / 2)
    assert step['delay_over_least'] == pytest.approx(15.0 / (sum(least) / 2))
    # Onset errors +0.5 s (z = 2) and -1 s (z = -1).
    assert step['onset_fits'] == 2
    assert step['onset_error_rms_s'] == pytest.approx(math.sqrt((0.25 + 1.0) / 2))
    assert step['onset_nees'] == pytest.approx((4.0 + 1.0) / 2)
    assert set(s['onsets']['step']) == {'thrust_loss'}
    ramp = s['onsets']['ramp']['pitch_sensor_gain']
    assert ramp['correct_alarm_flights'] == 0 and ramp['correct_alarm_delay_median_s'] is None
    assert ramp['onset_fits'] == 0 and ramp['onset_error_rms_s'] is None
    dx = s['dx']
    # Detection: any alarm at or after the onset (5 s and 15 s); isolation: the first
    # right alarm naming thrust alone (125 s and 225 s: 25 s both).
    assert dx['thrust_loss']['mean_time_to_detect_s'] == 10.0
    assert dx['thrust_loss']['mean_time_to_isolate_s'] == 25.0
    assert dx['thrust_loss']['false_negative_rate'] == 0.0
    assert dx['pitch_sensor_gain']['false_negative_rate'] == 1.0
    # Drag alarmed while not seeded in flights 0 and 1 of 4; thrust never before its onset.
    assert dx['drag_increase']['false_positive_rate'] == 0.5
    assert dx['thrust_loss']['false_positive_rate'] == 0.0
    assert step['dx']['false_positive_rate'] == 0.0
    assert s['by_grade']['noise-free']['onsets'] == s['onsets']


def test_healthy_tail_against_the_normal():
    thrust = 'thrust_loss'
    z = (3.5, 4.2, 5.0, 0.0, -4.6)
    hidden = {**_update(85, {}, {thrust: 1.0}), 'observable': {**dict.fromkeys(FAULTS, True),
                                                               thrust: False}}
    records = [_record(0, {}, [_update(10 * k, {}, {thrust: 0.1 * v}) for k, v in enumerate(z)]
                       + [hidden]),
               # a seeded flight's estimates are not healthy ones
               _record(1, {thrust: 1.0}, [_update(25, {}, {thrust: 1.0})])]
    tail = campaign_statistics(records)['healthy_tail']
    row = tail[thrust]
    assert row['tests'] == 5 and row['max_abs_z'] == pytest.approx(5.0)
    observed = [level['observed'] for level in row['levels']]
    assert [level['level'] for level in row['levels']] == [3.0, 4.0, 4.54]
    assert observed == [4, 3, 2]
    # two-sided normal tails: 2.70e-3, 6.33e-5, 5.63e-6 per test
    expected = [5 * 2.6998e-3, 5 * 6.3342e-5, 5 * 5.6254e-6]
    assert [level['expected'] for level in row['levels']] == pytest.approx(expected, rel=1e-3)
    assert tail['drag_increase']['tests'] == 6 and tail['drag_increase']['levels'][0]['observed'] == 0


def test_streaming_pass_in_index_order(tmp_path):
    records = _onset_flights()
    path = tmp_path / 'flights.jsonl'
    shuffled = [records[i] for i in (2, 0, 3, 1)]
    path.write_text(''.join(json.dumps(r) + '\n' for r in shuffled) + '{"index": 9, "upd')
    assert statistics.campaign_file_statistics(path) == campaign_statistics(records)
    assert statistics.campaign_file_statistics(path, below=2) == campaign_statistics(
        records[:2])


def test_a_module_adds_its_own_statistics(monkeypatch):
    class Seeded:
        def __init__(self):
            self.n = 0

        def add(self, record, facts):
            self.n += not facts.fault_free

        def result(self):
            return {'seeded_count': self.n}

    monkeypatch.setattr(statistics, 'STATISTICS', list(statistics.STATISTICS))
    statistics.register_statistics(Seeded)
    s = campaign_statistics(_onset_flights())
    assert s['seeded_count'] == 3 and s['by_grade']['noise-free']['seeded_count'] == 3
    assert 'onsets' in s

    class Clash(Seeded):
        def result(self):
            return {'onsets': self.n}

    statistics.register_statistics(Clash)
    with pytest.raises(ValueError, match="'onsets' given twice"):
        campaign_statistics(_onset_flights())


# ----------------------------------------------------------------------------- report data
def test_thinned_scatter_keeps_every_stride_th_point_under_its_cap():
    from ivhm_cli.campaigns.report import Thinned
    points = Thinned(cap=8)
    points.add(np.arange(100.0), -np.arange(100.0))
    x, y = points.arrays()
    np.testing.assert_array_equal(x, np.arange(0.0, 100.0, 16.0))
    np.testing.assert_array_equal(y, -x)


def test_qq_points_are_the_sample_quantiles():
    from ivhm_cli.campaigns.report import Quantiles
    values = np.random.default_rng(3).standard_normal(20_000)
    q = Quantiles()
    for part in np.array_split(values, 7):
        q.add(part)
    assert q.n == len(values)
    normal, sample = q.qq()
    ordered = np.sort(values)
    tail = (sample < -3.0) | (sample > 3.0)
    # Tail points: the values themselves at their plotting positions (k - 1/2) / n.
    ks = np.searchsorted(ordered, sample[tail]) + 1
    np.testing.assert_allclose(normal[tail], stats.norm.ppf((ks - 0.5) / len(values)),
                               rtol=1e-12)
    np.testing.assert_array_equal(sample[tail], ordered[ks - 1])
    # Body points: the upper edge of each occupied bin, k = the values below it.
    body = ~tail
    below = np.searchsorted(ordered, sample[body])
    np.testing.assert_allclose(stats.norm.cdf(normal[body]), (below - 0.5) / len(values),
                               rtol=1e-9, atol=1e-12)
    assert body.sum() == np.count_nonzero(q.counts) > 500


def test_statistics_modules_are_imported_before_a_campaign(tmp_path, monkeypatch):
    (tmp_path / 'extra_campaign_figures.py').write_text(
        'from ivhm_cli.campaigns.statistics import register_statistics\n'
        '@register_statistics\n'
        'class Flights:\n'
        '    def __init__(self): self.n = 0\n'
        '    def add(self, record, facts): self.n += 1\n'
        '    def result(self): return {"extra_flights": self.n}\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(statistics, 'STATISTICS', list(statistics.STATISTICS))
    monkeypatch.setattr(statistics, 'STATISTICS_MODULES', ('extra_campaign_figures',))
    assert campaign_statistics(_onset_flights())['extra_flights'] == 4


def test_qq_of_values_in_one_bin_is_one_point():
    from ivhm_cli.campaigns.report import Quantiles
    q = Quantiles()
    q.add(np.zeros(5))   # a noise-free flight's f_hat / sigma
    normal, sample = q.qq()
    np.testing.assert_allclose(normal, [stats.norm.ppf(0.9)])
    np.testing.assert_allclose(sample, [0.01])


def test_batch_size_from_the_flights_measured():
    assert runner.batch_size([]) == 1
    assert runner.batch_size([runner.TASK_CPU_S / 3] * 5) == 3
    assert runner.batch_size([runner.TASK_CPU_S * 2]) == 1
    assert runner.batch_size([1e-4]) == runner.MAX_BATCH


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
    s = campaign_statistics(records)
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
