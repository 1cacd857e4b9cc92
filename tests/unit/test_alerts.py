"""Alert levels and the paper-style parametric messages."""
import math

import pytest

from central_ivhm.alerts import (DEFAULT_SIGNIFICANCE, DEFAULT_THRESHOLDS,
                                 FALSE_ALARM_PER_FLIGHT, TESTS_PER_FLIGHT, Thresholds,
                                 fault_alert, significance_for, update_alerts)
from central_ivhm.estimator import Update


@pytest.mark.parametrize('fault, estimate, level, message', [
    # The paper scenario's faults: WARN, in the paper's words.
    ('thrust_loss', 1.0, 'WARN', 'ENGINE THRUST 1.0 % BELOW NOMINAL'),
    ('drag_increase', 4.0, 'WARN', 'AIR DRAG 4.0 % ABOVE NOMINAL'),
    ('gimbal_sluggishness', 25.0, 'WARN', 'GIMBAL ACTUATOR SLUGGISHNESS 25.0 %'),
    ('pitch_sensor_gain', 0.5, 'WARN', 'PITCH SENSOR GAIN 0.50 % LOW'),
    # Negative estimates read the other way round.
    ('thrust_loss', -1.04, 'WARN', 'ENGINE THRUST 1.0 % ABOVE NOMINAL'),
    ('drag_increase', -3.0, 'WARN', 'AIR DRAG 3.0 % BELOW NOMINAL'),
    ('gimbal_sluggishness', -12.0, 'WARN', 'GIMBAL ACTUATOR SLUGGISHNESS -12.0 %'),
    ('pitch_sensor_gain', -0.3, 'WARN', 'PITCH SENSOR GAIN 0.30 % HIGH'),
    # ERROR from the error threshold on; the warn threshold is inclusive, below it is OK.
    ('thrust_loss', 2.0, 'ERROR', 'ENGINE THRUST 2.0 % BELOW NOMINAL'),
    ('drag_increase', -6.3, 'ERROR', 'AIR DRAG 6.3 % BELOW NOMINAL'),
    ('gimbal_sluggishness', 30.0, 'ERROR', 'GIMBAL ACTUATOR SLUGGISHNESS 30.0 %'),
    ('pitch_sensor_gain', 1.5, 'ERROR', 'PITCH SENSOR GAIN 1.50 % LOW'),
    ('pitch_sensor_gain', 0.25, 'WARN', 'PITCH SENSOR GAIN 0.25 % LOW'),
    ('pitch_sensor_gain', 0.24, 'OK', 'PITCH SENSOR GAIN WITHIN LIMITS'),
    ('thrust_loss', -0.49, 'OK', 'ENGINE THRUST WITHIN LIMITS'),
])
def test_level_and_message_of_a_significant_estimate(fault, estimate, level, message):
    alert = fault_alert(fault, estimate, 0.01, True, DEFAULT_THRESHOLDS[fault])
    assert (alert.fault, alert.level, alert.message) == (fault, level, message)


@pytest.mark.parametrize('sigma, level', [(0.6, 'ERROR'), (0.7, 'OK')])
def test_an_estimate_needs_z_sigma_to_alert(sigma, level):
    # 3 % thrust loss is above the 2 % error threshold; z = 4.54: significant at sigma
    # 0.6 (5.0 sigma), not at 0.7 (4.3 sigma).
    alert = fault_alert('thrust_loss', 3.0, sigma, True, DEFAULT_THRESHOLDS['thrust_loss'])
    assert alert.level == level


def test_significance_gives_the_per_flight_false_alarm_probability():
    # The paper's 370 s: 35 scheduled updates and the filling window's 10 change tests,
    # x 4 faults; 180 two-sided tests at z: 180 x 2 (1 - Phi(z)) = 1e-3 (Bonferroni).
    assert TESTS_PER_FLIGHT == (35 + 10) * 4
    assert DEFAULT_SIGNIFICANCE == pytest.approx(4.5426, abs=1e-4)
    per_test = math.erfc(DEFAULT_SIGNIFICANCE / math.sqrt(2.0))
    assert TESTS_PER_FLIGHT * per_test == pytest.approx(FALSE_ALARM_PER_FLIGHT, rel=1e-9)
    assert significance_for(0.05, 1) == pytest.approx(1.9600, abs=1e-4)   # the 95 % two-sided


def test_unobservable_fault_says_so_whatever_its_estimate():
    alert = fault_alert('drag_increase', 8.0, 0.01, False, DEFAULT_THRESHOLDS['drag_increase'])
    assert (alert.level, alert.message) == ('OK', 'AIR DRAG NOT OBSERVABLE IN THIS WINDOW')


def test_update_alerts_uses_each_fault_s_thresholds_and_significance():
    update = Update(
        t=35.0, window=(10.1, 35.0),
        estimate={'thrust_loss': 1.0, 'drag_increase': 0.0, 'gimbal_sluggishness': 25.0,
                  'pitch_sensor_gain': 0.5},
        sigma={'thrust_loss': 0.1, 'drag_increase': 3.1, 'gimbal_sluggishness': 1.0,
               'pitch_sensor_gain': 0.2},
        observable={'thrust_loss': True, 'drag_increase': False, 'gimbal_sluggishness': True,
                    'pitch_sensor_gain': True},
        condition_number=1e3, condition_number_raw=3.8e4, n_samples=250)
    thresholds = dict(DEFAULT_THRESHOLDS, thrust_loss=Thresholds(warn=0.2, error=0.8))
    alerts = update_alerts(update, thresholds, significance=2.0)
    assert list(alerts) == ['thrust_loss', 'drag_increase', 'gimbal_sluggishness',
                            'pitch_sensor_gain', 'unmodeled_anomaly']
    assert [(a.level, a.message) for a in alerts.values()] == [
        ('ERROR', 'ENGINE THRUST 1.0 % BELOW NOMINAL'),
        ('OK', 'AIR DRAG NOT OBSERVABLE IN THIS WINDOW'),
        ('WARN', 'GIMBAL ACTUATOR SLUGGISHNESS 25.0 %'),
        ('WARN', 'PITCH SENSOR GAIN 0.50 % LOW'),      # 2.5 sigma: enough at 2.0
        ('OK', 'NO UNMODELED ANOMALY'),
    ]


@pytest.mark.parametrize('warn, error', [(0.0, 1.0), (2.0, 1.0), (-1.0, 1.0)])
def test_thresholds_need_zero_below_warn_below_error(warn, error):
    with pytest.raises(ValueError, match='warn'):
        Thresholds(warn=warn, error=error)


@pytest.mark.parametrize('fault, estimate, sigma, level, message', [
    # A held, still significant estimate alerts as before, and says where it comes from.
    ('drag_increase', 4.0, 0.8, 'WARN',
     'AIR DRAG 4.0 % ABOVE NOMINAL (held since 150.0 s, not observable)'),
    ('gimbal_sluggishness', 31.0, 2.0, 'ERROR',
     'GIMBAL ACTUATOR SLUGGISHNESS 31.0 % (held since 150.0 s, not observable)'),
    # Its sigma grown too large for a WARN: OK, but the held figure stays in the message.
    ('drag_increase', 4.0, 1.5, 'OK',
     'AIR DRAG 4.0 % ABOVE NOMINAL (held since 150.0 s, not observable)'),
    # A small held value is within limits, and held.
    ('thrust_loss', 0.003, 0.01, 'OK',
     'ENGINE THRUST WITHIN LIMITS (held since 150.0 s, not observable)'),
])
def test_held_estimate_alerts_with_its_origin(fault, estimate, sigma, level, message):
    alert = fault_alert(fault, estimate, sigma, False, DEFAULT_THRESHOLDS[fault], held_from=150.0)
    assert (alert.level, alert.message) == (level, message)


def test_update_alerts_words_the_held_faults():
    faults = ('thrust_loss', 'drag_increase', 'gimbal_sluggishness', 'pitch_sensor_gain')
    update = Update(
        t=345.0, window=(320.1, 345.0),
        estimate=dict(zip(faults, (1.0, 4.056, 24.497, 0.495))),
        sigma=dict(zip(faults, (0.001, 0.8, 3.466, 0.04))),
        observable=dict(zip(faults, (True, False, False, True))),
        condition_number=7.8e5, condition_number_raw=6.0e8, n_samples=250,
        held_from=dict(zip(faults, (None, 185.0, 315.0, None))))
    assert [(a.level, a.message) for a in update_alerts(update).values()] == [
        ('WARN', 'ENGINE THRUST 1.0 % BELOW NOMINAL'),
        ('WARN', 'AIR DRAG 4.1 % ABOVE NOMINAL (held since 185.0 s, not observable)'),
        ('WARN', 'GIMBAL ACTUATOR SLUGGISHNESS 24.5 % (held since 315.0 s, not observable)'),
        ('WARN', 'PITCH SENSOR GAIN 0.49 % LOW'),
        ('OK', 'NO UNMODELED ANOMALY'),
    ]
