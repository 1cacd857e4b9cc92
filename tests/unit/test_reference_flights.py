"""Whole noisy flights estimated as the recorded reference says: a speed-up of the
simulator, the monitors or the estimator that does not change the algorithm leaves every
update as it was (to floating-point reordering; decisions and alert levels exactly).
After a deliberate change of the algorithm, rewrite the reference with
``.venv/bin/python tests/unit/test_reference_flights.py --write`` and say why in the commit.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from ascent_sim.scenario import parse_scenario
from ivhm_offline.flight import run_offline
from ivhm_cli.results.summary import update_record

REFERENCE = Path(__file__).with_name('reference') / 'flight_updates.json'
#: One flight per path of the estimator: constant faults at twice the stated noise (no
#: change accepted), a thrust step (a change isolated at once), a tactical drag step (an
#: ambiguous alarm before the isolation).
FLIGHTS: dict[str, dict] = {
    'healthy_noise_2x': {'faults': {}, 'noise': {'seed': 4, 'grade': 'navigation', 'scale': 2.0}},
    'thrust_step': {'faults': {'thrust_loss': {'value': 1.82, 'onset': 106.9}},
                    'noise': {'seed': 1, 'grade': 'navigation'}},
    'drag_step_tactical': {'faults': {'drag_increase': {'value': 2.5, 'onset': 50.37}},
                           'noise': {'seed': 2, 'grade': 'tactical'}},
}
#: Floating-point reordering (a vectorised sum, normal equations for an SVD) and another
#: CPU's last bits (its SIMD paths of numpy's functions) move the numbers by a few ulps of
#: the largest terms they come from (docs/vehicle_model.md, "Bit for bit on one machine");
#: a condition number amplifies them by itself (up to 1e9).
RELATIVE, ABSOLUTE = 1e-6, 1e-8
CONDITION_RELATIVE = 1e-4
CONDITION_FIELDS = ('.condition_number', '.condition_number_raw')


def flight_records(name: str) -> list[dict]:
    scenario = parse_scenario({'name': name, **FLIGHTS[name]}, name)
    return [update_record(u, scenario) for u in run_offline(scenario).updates]


def _differences(expected, actual, where: str):
    numbers = (int, float)
    if type(expected) is not type(actual) and not (
            isinstance(expected, numbers) and isinstance(actual, numbers)):
        yield f'{where}: {expected!r}, now {actual!r}'
    elif isinstance(expected, dict):
        if set(expected) != set(actual):
            yield f'{where}: keys {sorted(set(expected) ^ set(actual))}'
        for key in expected.keys() & actual.keys():
            yield from _differences(expected[key], actual[key], f'{where}.{key}')
    elif isinstance(expected, list):
        if len(expected) != len(actual):
            yield f'{where}: {len(expected)} items, now {len(actual)}'
        for i, (e, a) in enumerate(zip(expected, actual)):
            yield from _differences(e, a, f'{where}[{i}]')
    elif isinstance(expected, float) and not isinstance(actual, bool):
        relative = CONDITION_RELATIVE if where.endswith(CONDITION_FIELDS) else RELATIVE
        if not (math.isnan(expected) and math.isnan(actual)) and not math.isclose(
                expected, actual, rel_tol=relative, abs_tol=ABSOLUTE):
            yield f'{where}: {expected!r}, now {actual!r}'
    elif expected != actual:
        yield f'{where}: {expected!r}, now {actual!r}'


def test_differences_name_a_changed_type_and_length_without_raising():
    expected = {'updates': [{'t': 10.0, 'seen_until': 5.0}, {'t': 20.0, 'seen_until': None}]}
    actual = {'updates': [{'t': 10.0, 'seen_until': None}]}
    assert list(_differences(expected, actual, 'flight')) == [
        'flight.updates: 2 items, now 1', 'flight.updates[0].seen_until: 5.0, now None']


@pytest.mark.parametrize('name', sorted(FLIGHTS))
def test_flight_equals_reference(name):
    expected = json.loads(REFERENCE.read_text())[name]
    actual = json.loads(json.dumps(flight_records(name)))
    assert len(expected) > 30
    differences = list(_differences(expected, actual, name))
    assert not differences, '\n'.join(differences[:20])


if __name__ == '__main__' and sys.argv[1:] == ['--write']:
    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps({name: flight_records(name) for name in sorted(FLIGHTS)},
                                    indent=1) + '\n')
    print(f'wrote {REFERENCE}')
