"""``--estimator KEY=VALUE`` parsing: values typed as the parameter's default, the whole set
checked by building the estimator, one-line errors naming the option."""
from __future__ import annotations

import pytest

from ivhm_cli.estimator_options import EstimatorOptionError, parse_estimator_options


def test_values_take_the_type_of_the_default():
    options = parse_estimator_options([
        'mode=persistent', 'window_samples=300', 'update_period_s=5',
        'fault_sigma_prior=20, 3.16,10,0.71', 'monotone_tolerance_sigma=0'])
    assert options == {'mode': 'persistent', 'window_samples': 300, 'update_period_s': 5.0,
                       'fault_sigma_prior': [20.0, 3.16, 10.0, 0.71],
                       'monotone_tolerance_sigma': 0.0}
    assert isinstance(options['update_period_s'], float)   # a ROS double, not an integer


def test_no_options_are_the_defaults_and_a_later_pair_wins():
    assert parse_estimator_options([]) == {}
    assert parse_estimator_options(['mode=monotone', 'mode=window']) == {'mode': 'window'}


@pytest.mark.parametrize('pairs, message', [
    (['mode'], "--estimator 'mode': expected KEY=VALUE"),
    (['=3'], "--estimator '=3': expected KEY=VALUE"),
    (['modes=persistent'], '--estimator modes: unknown (known: mode, window_samples'),
    (['mode=healing'], '--estimator: mode must be one of window, persistent, monotone'),
    (['window_samples=2.5'], "--estimator window_samples: expected an integer, got '2.5'"),
    (['update_period_s=nan'], "--estimator update_period_s: expected a finite number"),
    (['fault_sigma_prior=20,3'], '--estimator: fault_sigma_prior must be 4 finite values'),
    (['observability_ratio=2'], '--estimator: observability_ratio must be in (0, 1]'),
])
def test_bad_options_are_one_line_naming_them(pairs, message):
    with pytest.raises(EstimatorOptionError) as raised:
        parse_estimator_options(pairs)
    assert str(raised.value).startswith(message)
    assert '\n' not in str(raised.value)
