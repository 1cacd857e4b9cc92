"""Diagnosis under sensor noise, seeded Monte Carlo through the offline pipeline: no alert on
a healthy vehicle, honest sigmas (mean z^2 near 1, no |z| above 5), the paper's faults
alerted and accurate at navigation grade, and the residual noise calibration current with
the sensor model and the trajectory.
"""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ascent_model import vehicle
from ascent_sim.scenario import load_scenario
from ascent_sim.sensors import GRADES, SensorSuite
from ascent_sim.simulator import simulate
from central_ivhm.alerts import DEFAULT_SIGNIFICANCE, DEFAULT_THRESHOLDS, update_alerts
from central_ivhm.noise_model import CALIBRATION_FILE, FORMAT_VERSION, load_noise_model
from helpers import SCENARIOS
from ivhm_offline import calibration
from ivhm_offline.flight import estimate_flight, sensed_flight, subsystem_residuals
from ivhm_common import bus

#: Seeds per grade (the issue's sample sizes): navigation 20, tactical 10 flights.
SEEDS = {'navigation': 20, 'tactical': 10}
#: Observable updates of each fault per flight, at least: the last 10 s of a window see the
#: gimbal only in the windows of the lift-off and staging transients (its servo moves
#: little else).
OBSERVABLE_PER_FLIGHT = {'thrust_loss': 5, 'drag_increase': 5, 'gimbal_sluggishness': 2,
                         'pitch_sensor_gain': 5}


def within_tolerance(estimate: float, seeded: float) -> bool:
    return abs(estimate - seeded) <= 0.05 * abs(seeded) + 0.01


@pytest.fixture(scope='module')
def clean_flights():
    """The noise-free flights: the vehicle's GN&C flies on true values, so each seed re-reads
    one of them through the sensors (the same bus as simulating it, test_sensors.py)."""
    return {name: simulate(replace(load_scenario(SCENARIOS / f'{name}.yaml'), noise_seed=None))
            for name in ('paper', 'nominal')}


def _monte_carlo(flight, grade):
    return [estimate_flight(sensed_flight(flight, SensorSuite(grade, 1.0, seed)),
                            {'noise_grade': grade}).updates
            for seed in range(SEEDS[grade])]


@pytest.fixture(scope='module', params=list(SEEDS))
def healthy(request, clean_flights):
    return request.param, _monte_carlo(clean_flights['nominal'], request.param)


@pytest.fixture(scope='module', params=list(SEEDS))
def faulty(request, clean_flights):
    return request.param, _monte_carlo(clean_flights['paper'], request.param)


def test_healthy_vehicle_raises_no_alert_and_no_large_significant_estimate(healthy):
    grade, flights = healthy
    for seed, updates in enumerate(flights):
        assert len(updates) == 35
        for u in updates:
            levels = {f: a.level for f, a in update_alerts(u).items()}
            assert set(levels.values()) == {'OK'}, (grade, seed, u.t, levels)
            for f in bus.FAULTS:
                size = abs(u.estimate[f])
                assert not (size >= DEFAULT_THRESHOLDS[f].warn and size >= 3.0 * u.sigma[f]), (
                    grade, seed, u.t, f, u.estimate[f], u.sigma[f])


def _z_by_fault(flights, seeded=(1.0, 4.0, 25.0, 0.5)):
    """Per fault, z of every update where the fault is observable (estimated from the
    window, not held)."""
    return {f: np.array([(u.estimate[f] - s) / u.sigma[f] for updates in flights
                         for u in updates if u.observable[f]])
            for f, s in zip(bus.FAULTS, seeded)}


def test_paper_faults_sigma_is_honest(faulty):
    grade, flights = faulty
    for fault, z in _z_by_fault(flights).items():
        assert len(z) >= OBSERVABLE_PER_FLIGHT[fault] * SEEDS[grade], (grade, fault, len(z))
        assert 0.05 <= np.mean(z ** 2) <= 2.0, (
            grade, fault, np.mean(z ** 2), len(z))
        assert np.max(np.abs(z)) <= 5.0, (grade, fault, np.max(np.abs(z)))


def test_healthy_vehicle_sigma_is_honest(healthy):
    # No fault, no model error: the sigma is the sensor noise's alone, mean z^2 near 1
    # (what seeded flights give: docs/estimator.md, "Consistency over seeded flights").
    grade, flights = healthy
    for fault, z in _z_by_fault(flights, seeded=(0.0,) * 4).items():
        assert len(z) >= OBSERVABLE_PER_FLIGHT[fault] * SEEDS[grade], (grade, fault, len(z))
        assert 0.2 <= np.mean(z ** 2) <= 2.0, (grade, fault, np.mean(z ** 2))
        assert np.max(np.abs(z)) <= 5.0, (grade, fault, np.max(np.abs(z)))


def test_bound_never_exceeds_the_window_sigma(faulty):
    # The Cramer-Rao bound is the sigma without the model-error floor: never wider.
    _, flights = faulty
    for updates in flights:
        for u in updates:
            for f in bus.FAULTS:
                if u.observable[f]:
                    assert 0.0 < u.crlb[f] <= u.sigma[f] * (1.0 + 1e-9), (u.t, f)


def test_paper_thrust_drag_and_pitch_alerted_and_accurate_through_stage_1(faulty):
    grade, flights = faulty
    if grade != 'navigation':
        pytest.skip('accuracy and detection are navigation-grade claims')
    seeded = dict(zip(bus.FAULTS, (1.0, 4.0, 25.0, 0.5)))
    alerted = (bus.THRUST_LOSS, bus.DRAG_INCREASE, bus.PITCH_SENSOR_GAIN)
    for seed, updates in enumerate(flights):
        # The faults there from lift-off: alarmed by the filling window, before 25 s.
        assert updates[0].kind == 'alarm' and updates[0].t < 25.0, (seed, updates[0].t)
        stage_1 = [u for u in updates if u.t <= 150.0 and u.kind == 'scheduled']
        assert len(stage_1) == 13
        for u in stage_1:
            alerts = update_alerts(u)
            for f in alerted:
                assert alerts[f].level in ('WARN', 'ERROR'), (seed, u.t, f, alerts[f].message)
        for u in (u for u in updates if u.window[1] < vehicle.STAGING_TIME):
            for f, value in seeded.items():
                if u.observable[f] and u.kind == 'scheduled':
                    assert within_tolerance(u.estimate[f], value), (seed, u.t, f, u.estimate[f])
                elif u.observable[f]:   # a filling window's few seconds: to its sigma
                    assert abs(u.estimate[f] - value) <= DEFAULT_SIGNIFICANCE * u.sigma[f], (
                        seed, u.t, f, u.estimate[f], u.sigma[f])


# ----------------------------------------------------------------------------- calibration
@pytest.fixture(scope='module')
def stored():
    return json.loads(CALIBRATION_FILE.read_text())


def test_calibration_is_of_this_format_trajectory_and_sensor_figures(stored, clean_flights):
    assert stored['format_version'] == FORMAT_VERSION
    assert tuple(stored['channels']) == bus.RESIDUAL_CHANNELS
    assert set(stored['grades']) == set(GRADES)
    nominal = calibration.trajectory_fingerprint(clean_flights['nominal'])
    for key, value in nominal.items():   # regenerate: scripts/calibrate_noise.py
        assert stored['trajectory'][key] == pytest.approx(value, rel=1e-4), key
    for grade, entry in stored['grades'].items():
        assert entry['sensor_figures'] == vars(GRADES[grade])


@pytest.mark.parametrize('grade', list(GRADES))
def test_calibration_matches_the_current_models(grade, clean_flights):
    """The bias responses recomputed exactly; the white sigma and correlations from four
    fresh seeds (other than the calibration's): 4 x 3,700 samples know a sigma to ~1 %
    and a correlation to ~0.01, so 10 % and 0.06 (0.1 for a window's lag-1 correlations)
    catch a changed model, not chance."""
    flight = clean_flights['nominal']
    fresh = calibration.calibrate_grade(flight, grade, seeds=4, first_seed=7)
    model = load_noise_model(grade)
    np.testing.assert_allclose(fresh['bias_response'], model.bias_response, rtol=1e-3,
                               atol=1e-4 * np.abs(model.bias_response).max())
    t = np.array(fresh['t_s'])
    np.testing.assert_allclose(t, model.t_s, rtol=1e-4)
    # The rms sigma of each channel over 25 s windows on the binned part of the grid (after
    # FINE_UNTIL_S: there four seeds hold 40 draws a point, 1,000 a window).
    # The lag-1 correlations (where the smoothing and the differenced gyros colour the
    # noise) likewise, each window's mean (4 x 250 samples: ~0.03).
    for start in np.arange(calibration.FINE_UNTIL_S, t[-1] - 25.0, 25.0):
        w = (t >= start) & (t < start + 25.0)
        np.testing.assert_allclose(
            np.sqrt(np.mean(np.square(fresh['white_sigma'])[w], axis=0)),
            np.sqrt(np.mean(np.square(model.white_sigma[w]), axis=0)), rtol=0.10)
        np.testing.assert_allclose(np.mean(np.array(fresh['lag_correlation'])[w, 0], axis=0),
                                   model.lag_correlation[w, 0].mean(axis=0), atol=0.1)
    # Over the flight, each grid point weighted by the time it stands for.
    weights = np.gradient(t)
    np.testing.assert_allclose(np.average(fresh['lag_correlation'], axis=0, weights=weights),
                               np.average(model.lag_correlation, axis=0, weights=weights),
                               atol=0.06)
    np.testing.assert_allclose(np.mean(fresh['cross_correlation'], axis=0),
                               model.cross_correlation.mean(axis=0), atol=0.06)


def test_calibration_white_sigma_is_the_measured_residual_scatter(clean_flights):
    """Independent of the calibration code: the residual scatter of a seeded nominal
    flight over the first stage, channel by channel, against the model (20 seeds x 1,500
    samples: within 5 %)."""
    flight = clean_flights['nominal']
    t, clean = subsystem_residuals(flight)[:2]
    stage_1 = (t > 30.0) & (t < vehicle.STAGING_TIME - 5.0)
    scatter = np.array([
        subsystem_residuals(sensed_flight(flight, SensorSuite(
            'navigation', 1.0, 1000 + seed, bias_draws=(0.0,) * 5)))[1][stage_1] - clean[stage_1]
        for seed in range(20)])
    model = load_noise_model('navigation').white_at(t[stage_1])
    np.testing.assert_allclose(np.sqrt(np.mean(scatter ** 2, axis=(0, 1))),
                               np.sqrt(np.mean(model ** 2, axis=0)), rtol=0.05)
