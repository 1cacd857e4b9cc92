"""Anomalies outside the estimator's model (issue 22): the scenario block, how each enters
the physics (against closed-form values), and the anomaly decision on a window's whitened
fit residual (white noise of any level is no anomaly; a smooth unexplained residual is)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from ascent_model import vehicle
from ascent_sim.scenario import FaultProfile, ScenarioError, parse_scenario
from ascent_sim.simulator import simulate
from central_ivhm.alerts import update_alerts
from central_ivhm import anomaly
from central_ivhm.anomaly import AnomalyLatch, smooth_basis
from central_ivhm.estimator import EstimatorConfig, Update
from ivhm_offline.flight import run_offline
from ivhm_bag.live import AlertChanges
from ivhm_common import bus

G0_FT_S2 = 32.174      # restated: 1 milli-g = 0.032174 ft/s^2
DEG = math.pi / 180.0


# ------------------------------------------------------------------ scenario block
def test_anomaly_profiles_load_with_either_sign():
    s = parse_scenario({'anomalies': {'thrust_misalignment': -0.5,
                                      'accelerometer_bias': {'value': 2.0, 'onset': 60.0},
                                      'center_of_pressure_shift': {'value': 3.0, 'onset': 40.0,
                                                                   'ramp': 10.0}}})
    assert s.anomaly('thrust_misalignment') == FaultProfile(-0.5)
    assert s.anomaly('accelerometer_bias') == FaultProfile(2.0, 60.0, 0.0)
    assert s.anomaly('center_of_pressure_shift').at(45.0) == pytest.approx(1.5)
    assert parse_scenario({}).anomaly('accelerometer_bias') == FaultProfile(0.0)
    assert s.faults == {}     # anomalies are not faults: the estimator's vector is untouched


@pytest.mark.parametrize('block, needles', [
    ({'thrust_misalign': 1.0}, ['anomalies', 'thrust_misalign']),
    ({'thrust_misalignment': 'big'}, ['anomalies.thrust_misalignment', 'number']),
    ({'thrust_misalignment': 5.0}, ['anomalies.thrust_misalignment', '<= 2', 'deg']),
    ({'accelerometer_bias': {'value': 1.0, 'onset': -3.0}}, ['anomalies.accelerometer_bias.onset']),
    ({'center_of_pressure_shift': {'onset': 3.0}}, ['anomalies.center_of_pressure_shift.value']),
    ({'center_of_pressure_shift': float('nan')}, ['anomalies.center_of_pressure_shift']),
])
def test_bad_anomaly_is_one_line_naming_the_field(block, needles):
    with pytest.raises(ScenarioError) as caught:
        parse_scenario({'anomalies': block}, 'x.yaml')
    message = str(caught.value)
    assert '\n' not in message
    for needle in needles:
        assert needle in message, f'{needle!r} not in {message!r}'


def test_anomaly_onset_beyond_duration_is_refused():
    with pytest.raises(ScenarioError, match='anomalies.accelerometer_bias.onset'):
        parse_scenario({'duration': 50.0,
                        'anomalies': {'accelerometer_bias': {'value': 1.0, 'onset': 80.0}}})


# ------------------------------------------------------------------ physics
def test_zero_anomalies_fly_bit_identical():
    plain = simulate(parse_scenario({'duration': 30.0}))
    zero = simulate(parse_scenario({'duration': 30.0, 'anomalies': dict.fromkeys(
        ('thrust_misalignment', 'accelerometer_bias', 'center_of_pressure_shift'), 0.0)}))
    for a, b in ((plain.state, zero.state), (plain.accel, zero.accel), (plain.servo, zero.servo)):
        np.testing.assert_array_equal(a, b)


def _accelerations(eps_rad: float = 0.0, cp_shift_ft: float = 0.0, delta: float = 0.01):
    p = vehicle.STAGE_1.params
    mass = vehicle.mass_at(50.0)
    return vehicle._flight_accelerations(p, mass, 30_000.0, 1200.0, 1.2, delta, 0.0, 0.0,
                                         1.23, 5.0e6, delta, 1.0, eps_rad, cp_shift_ft), mass


def _pitch_terms(mass: float, delta: float) -> tuple[float, float, float, float]:
    """Restated from eq. (3.5)-(3.6): m_b/m l_h, a11, a22 and the coupling (slug ft^2)."""
    mp = vehicle.mass_properties(vehicle.STAGE_1, mass)
    mu = mp.body_mass * mp.engine_mass / mass
    a11 = mp.body_inertia + mu * mp.hinge_arm ** 2
    a22 = mp.engine_inertia + mu * mp.engine_arm ** 2
    coupling = mu * mp.hinge_arm * mp.engine_arm * math.cos(delta)
    return mp.body_mass / mass * mp.hinge_arm, a11, a22, coupling


def test_misalignment_pitching_moment_is_the_lever_arm_times_the_side_force():
    delta, eps, thrust = 0.01, 0.3 * DEG, 5.0e6
    (nominal, mass), (tilted, _) = _accelerations(delta=delta), _accelerations(eps, delta=delta)
    arm, a11, a22, coupling = _pitch_terms(mass, delta)
    # The body feels -(m_b/m) l_h T [sin(delta + eps) - sin(delta)]; the bell the inertial
    # reaction of the side force T sin(eps), -(m_e/m) l_e T sin(eps).
    mp = vehicle.mass_properties(vehicle.STAGE_1, mass)
    d_b1 = -arm * thrust * (math.sin(delta + eps) - math.sin(delta))
    d_b2 = -(mp.engine_mass / mass) * mp.engine_arm * thrust * math.sin(eps)
    det = a11 * a22 - coupling ** 2
    expected = (d_b1 * a22 - coupling * d_b2) / det
    assert tilted[2] - nominal[2] == pytest.approx(expected, rel=1e-9)
    assert tilted[2] < nominal[2]                  # tilted like +delta: nose-down moment
    assert d_b1 == pytest.approx(-arm * thrust * eps, rel=1e-2)   # the small-angle lever arm


def test_misalignment_turns_the_thrust_in_the_translational_equations():
    eps = 0.3 * DEG
    (nominal, mass), (tilted, _) = _accelerations(), _accelerations(eps)
    # The thrust's angle from the velocity grows by eps: dgamma/dt by T [sin(x+eps)-sin x]/(m v).
    x = 1.23 - 1.2 + 0.01
    assert tilted[1] - nominal[1] == pytest.approx(
        5.0e6 * (math.sin(x + eps) - math.sin(x)) / (mass * 1200.0), rel=1e-9)
    assert tilted[0] - nominal[0] == pytest.approx(
        5.0e6 * (math.cos(x + eps) - math.cos(x)) / mass, rel=1e-9)


def test_cp_shift_adds_lift_times_the_shift_to_the_pitching_moment():
    shift, delta = 2.0, 0.01
    (nominal, mass), (shifted, _) = _accelerations(delta=delta), _accelerations(cp_shift_ft=shift,
                                                                                 delta=delta)
    alpha = 1.23 - 1.2
    lift, drag = vehicle.aerodynamics(vehicle.STAGE_1, 30_000.0, 1200.0, alpha)
    _, a11, a22, coupling = _pitch_terms(mass, delta)
    d_b1 = shift * (lift * math.cos(alpha) + drag * math.sin(alpha))
    assert shifted[2] - nominal[2] == pytest.approx(d_b1 * a22 / (a11 * a22 - coupling ** 2),
                                                    rel=1e-9)
    assert shifted[2] > nominal[2]          # forward: less stable, nose-up at positive alpha
    assert shifted[:2] == nominal[:2]       # the forces are the same


@pytest.mark.parametrize('noise', [None, {'seed': 4, 'grade': 'tactical'}])
def test_accelerometer_bias_is_exactly_the_bias_in_the_sensed_channel(noise):
    base = {'duration': 20.0, **({'noise': noise} if noise else {})}
    plain = simulate(parse_scenario(base))
    biased = simulate(parse_scenario({**base, 'anomalies': {
        'accelerometer_bias': {'value': 2.5, 'onset': 10.0}}}))
    after = plain.t >= 10.0 - 1e-9
    difference = biased.accel - plain.accel
    np.testing.assert_allclose(difference[after, 0], 2.5e-3 * G0_FT_S2, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(difference[~after], 0.0)
    np.testing.assert_array_equal(difference[:, 1:], 0.0)
    np.testing.assert_array_equal(biased.state, plain.state)   # the vehicle flies the same


# ------------------------------------------------------------------ decision
N, C = 250, len(bus.RESIDUAL_CHANNELS)
#: The tests of a design flight the estimator shares the false-alarm probability over.
TESTS_PER_FLIGHT = EstimatorConfig().tests_per_flight
#: alpha of one window's test.
WINDOW_ALPHA = anomaly.FALSE_ALARM_PER_FLIGHT / TESTS_PER_FLIGHT


def judge_window(fit: np.ndarray) -> anomaly.AnomalyTest:
    """The estimator's anomaly decision of a window of the default configuration."""
    return anomaly.judge_window(fit, tests_per_flight=TESTS_PER_FLIGHT)


def white(seed: int, scale: float = 1.0) -> np.ndarray:
    return scale * np.random.default_rng(seed).standard_normal((N, C))


@pytest.mark.parametrize('scale', [0.01, 1.0, 1.5, 2.0, 10.0])
def test_white_residual_of_any_level_is_no_anomaly(scale):
    # 200 windows per level: at the design's WINDOW_ALPHA (5e-6), P(any) = 0.1 %.
    assert 200 * WINDOW_ALPHA < 2e-3
    levels = [judge_window(white(seed, scale).ravel()).level for seed in range(200)]
    assert levels.count('OK') == 200


def test_false_alarm_rate_of_white_windows_is_at_most_the_design():
    # One window test per flight-budget share: WINDOW_ALPHA. The p-value is checked
    # instead of the alarm: the fraction of windows below 1e-2 must be <= about 1e-2.
    p = np.array([10.0 ** judge_window(white(1000 + s).ravel()).log10_p for s in range(400)])
    assert np.mean(p < 1e-2) <= 0.03     # binomial(400, 0.01): 99.9 % below 12 of 400


def test_smooth_residual_is_an_anomaly_naming_its_channel():
    e = white(7)
    t = np.linspace(-1.0, 1.0, N)
    e[:, 2] += 1.0 * t          # a drift of one sigma across the window in body_accel
    result = judge_window(e.ravel())
    assert result.level in ('WARN', 'ERROR')
    assert result.channels == ('body_accel',)
    e[:, 0] += 3.0 * (t > 0.2)  # and a step of 3 sigma in velocity_rate
    result = judge_window(e.ravel())
    assert result.level == 'ERROR' and set(result.channels) == {'velocity_rate', 'body_accel'}


def test_offset_step_levels_by_its_chi2_tail():
    alpha = 1e-7
    # chi^2(1) upper quantiles, independent of the implementation's normal-tail form.
    warn, error = chi2.isf(alpha, 1), chi2.isf(alpha * anomaly.ERROR_FACTOR, 1)
    assert anomaly.judge_offset(0.99 * warn, 'velocity_rate', alpha).level == 'OK'
    at_warn = anomaly.judge_offset(1.01 * warn, 'velocity_rate', alpha)
    assert at_warn.level == 'WARN' and at_warn.channels == ('velocity_rate',)
    assert at_warn.log10_p == pytest.approx(math.log10(chi2.sf(1.01 * warn, 1)), rel=1e-9)
    assert anomaly.judge_offset(1.01 * error, 'body_accel', alpha).level == 'ERROR'
    assert anomaly.judge_offset(1e5, 'velocity_rate', alpha).log10_p == anomaly.LOG10_P_FLOOR


def test_smooth_but_insignificant_residual_is_no_anomaly():
    # A noise-free flight's window: a smooth model error far below the stated noise.
    e = 1e-3 * white(3) + 0.05 * np.linspace(-1.0, 1.0, N)[:, None]
    assert judge_window(e.ravel()).level == 'OK'


def test_smooth_basis_is_orthonormal_legendre():
    basis = smooth_basis(N, 4)
    np.testing.assert_allclose(basis.T @ basis, np.eye(4), atol=1e-12)
    x = np.linspace(-1.0, 1.0, N)
    quadratic = 1.5 * x ** 2 - 0.5
    residual = quadratic - basis @ (basis.T @ quadratic)
    assert np.abs(residual).max() < 1e-12


def test_an_anomaly_is_held_to_the_end_of_the_flight():
    latch = AnomalyLatch()
    quiet = judge_window(white(11).ravel())
    assert latch.judge(50.0, quiet) == quiet and latch.since_s is None
    e = white(12)
    e[:, 0] += 3.0 * (np.arange(N) > 100)
    alarm = latch.judge(60.0, judge_window(e.ravel()))
    assert alarm.level == 'ERROR' and latch.since_s == 60.0
    later = latch.judge(70.0, judge_window(white(13).ravel()))
    assert (later.level, later.channels, latch.since_s) == ('WARN', alarm.channels, 60.0)


def _update(level: str, channels: tuple[str, ...]) -> Update:
    ones = dict.fromkeys(bus.FAULTS, 1.0)
    return Update(t=100.0, window=(75.1, 100.0), estimate=dict(zip(bus.FAULTS, (3.0, 6.0, 40.0, 2.0))),
                  sigma=dict.fromkeys(bus.FAULTS, 0.01), observable=dict.fromkeys(bus.FAULTS, True),
                  condition_number=1.0, condition_number_raw=1.0, n_samples=250, crlb=ones,
                  fit_ratio=41.0, anomaly_level=level, anomaly_channels=channels,
                  anomaly_log10_p=-40.0)


def test_an_anomaly_window_raises_no_named_fault_alarm():
    plain = update_alerts(_update('OK', ()))
    assert all(plain[f].level == 'ERROR' for f in bus.FAULTS)
    assert plain[bus.UNMODELED_ANOMALY].level == 'OK'
    anomalous = update_alerts(_update('ERROR', ('body_accel', 'flight_path_angle_rate')))
    assert all(anomalous[f].level == 'OK' for f in bus.FAULTS)
    assert all('not judged' in anomalous[f].message for f in bus.FAULTS)
    assert anomalous[bus.UNMODELED_ANOMALY].level == 'ERROR'
    assert anomalous[bus.UNMODELED_ANOMALY].message == (
        'UNMODELED ANOMALY: body_accel, flight_path_angle_rate not explained, fit chi^2/dof 41')
    held = update_alerts(replace(_update('WARN', ('body_accel',)), anomaly_since=80.0))
    assert held[bus.UNMODELED_ANOMALY].message == (
        'UNMODELED ANOMALY: body_accel not explained since 80.0 s, fit chi^2/dof 41')


def test_fault_update_carries_the_anomaly_alert_and_its_channels():
    levels = {**dict.fromkeys(bus.FAULTS, 'OK'), bus.UNMODELED_ANOMALY: 'WARN'}
    values = bus.encode_fault_update((0.0, 1.0), 10, 1.0, 1.0, 5.0, dict.fromkeys(bus.FAULTS, True),
                                     {}, levels, dict.fromkeys(bus.FAULTS, 0.1), ('servo_rate',))
    named = dict(zip(bus.FAULT_UPDATE_CHANNELS, values))
    assert named['alert/unmodeled_anomaly'] == 1.0 and named['unexplained/servo_rate'] == 1.0
    facts = bus.decode_fault_update(named)
    assert facts['alerts'][bus.UNMODELED_ANOMALY] == 'WARN'
    assert facts['unexplained'] == ['servo_rate']
    # A recording from before the anomaly alert reads as OK with nothing named.
    old = {k: v for k, v in named.items()
           if not k.startswith('unexplained/') and k != 'alert/unmodeled_anomaly'}
    facts = bus.decode_fault_update(old)
    assert facts['alerts'][bus.UNMODELED_ANOMALY] == 'OK' and facts['unexplained'] == []


def test_live_alert_log_names_the_channels_not_explained():
    changes = AlertChanges()
    levels = {**dict.fromkeys(bus.FAULTS, 'OK'), bus.UNMODELED_ANOMALY: 'ERROR'}
    values = bus.encode_fault_update((0.0, 55.0), 250, 1.0, 1.0, 41.0,
                                     dict.fromkeys(bus.FAULTS, True), {}, levels,
                                     dict.fromkeys(bus.FAULTS, 0.1), ('body_accel',), 55.0)
    assert changes.add(55.0, dict(zip(bus.FAULT_UPDATE_CHANNELS, values))) == [
        (bus.UNMODELED_ANOMALY, 'ERROR',
         'unmodeled_anomaly OK -> ERROR at the update of t = 55.0 s: body_accel not explained')]


# ------------------------------------------------------------------ whole flights
def _anomaly_updates(spec: dict, **options):
    return run_offline(parse_scenario({'duration': 120.0, **spec}), estimator_options=options).updates


@pytest.mark.parametrize('spec, options', [
    ({'faults': {'thrust_loss': 1.0, 'drag_increase': 4.0, 'gimbal_sluggishness': 25.0,
                 'pitch_sensor_gain': 0.5}}, {}),                       # the paper, noise-free
    ({'noise': {'seed': 8, 'scale': 2.0}}, {'noise_scale': 1.0}),      # twice the told noise
    ({'noise': {'seed': 9, 'grade': 'tactical', 'scale': 1.5}}, {'noise_scale': 1.0}),
])
def test_flights_the_model_explains_raise_no_anomaly(spec, options):
    updates = _anomaly_updates(spec, **options)
    assert [u.anomaly_level for u in updates] == ['OK'] * len(updates)
    if 'noise' in spec:   # the wrong noise level shows in the fit ratio, not as an anomaly
        scale = spec['noise']['scale']
        assert np.median([u.fit_ratio for u in updates]) > 0.8 * scale ** 2


def test_a_cp_shift_is_an_anomaly_and_no_named_fault():
    updates = _anomaly_updates({'noise': {'seed': 10},
                                'anomalies': {'center_of_pressure_shift': {'value': 0.5,
                                                                           'onset': 40.0}}})
    first = next(u for u in updates if u.anomaly_level != 'OK')
    assert 40.0 < first.t <= 60.0 and 'body_accel' in first.anomaly_channels
    assert all(u.anomaly_level != 'OK' and u.anomaly_since == first.t
               for u in updates if u.t >= first.t)
    assert all(update_alerts(u)[f].level == 'OK' for u in updates for f in bus.FAULTS)
