"""The change model of a window: the GLR scan over the onset against closed-form refits,
the hypothesis and isolation decisions (a sensor-offset step against the faults' changes
too), the threshold design, the noise level, and the estimator's alarm updates between the
receding-horizon updates."""
import math

import numpy as np
import pytest
from scipy.stats import chi2

from ascent_sim.scenario import parse_scenario
from central_ivhm.alerts import update_levels
from central_ivhm.change import (ChangeThresholds, Hypothesis, change_model, change_weights,
                                 decide, hypotheses, offset_model, onset_times, scan_changes)
from central_ivhm.estimator import EstimatorConfig, RecedingHorizonEstimator
from central_ivhm.gls import WindowModel, estimate_model
from central_ivhm.whitening import Whitening
from ivhm_common import bus
from ivhm_offline.flight import run_offline

N_SAMPLES, N_CHANNELS, N_FAULTS = 120, 4, 4
STAMPS = np.arange(1, N_SAMPLES + 1) / 10.0
PRIOR = np.square([20.0, 3.16, 10.0, 0.71])
THRESHOLDS = ChangeThresholds.design(1e-3, 400, N_SAMPLES - 1, N_FAULTS, 1e-3)


def window(fault_of_sample, seed=0, noise=1.0, signatures=None):
    """A whitened window (unit stated noise, diagonal, no biases) of random well-conditioned
    signatures and residual -s f(t) + noise * N(0, 1)."""
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(N_SAMPLES, N_CHANNELS, N_FAULTS)) if signatures is None else signatures
    f = np.array([fault_of_sample(k) for k in range(N_SAMPLES)])
    Y = -np.einsum('kcf,kf->kc', S, f) + noise * rng.normal(size=(N_SAMPLES, N_CHANNELS))
    m = N_SAMPLES * N_CHANNELS
    raw = np.hstack([S.reshape(m, N_FAULTS), np.zeros((m, N_FAULTS * N_FAULTS))])
    whitening = Whitening(None, np.ones(m), np.zeros((m, 0)), np.zeros(0))
    return WindowModel(STAMPS, Y.ravel(), S.reshape(m, N_FAULTS),
                       np.zeros((m, N_FAULTS, N_FAULTS)), whitening, raw)


def exact_reduction(model, first, changed, shape='step'):
    """The GLR: the penalised chi^2 (the faults' prior, the change free) of the no-change
    fit minus that of the change model, by lstsq; the change columns built here from the
    weights, independent of change_model."""
    w = np.repeat(change_weights(STAMPS, first, shape), N_CHANNELS)
    change = model.S[:, list(changed)] * w[:, None]

    def objective(A):
        prior_rows = np.hstack([np.diag(1.0 / np.sqrt(PRIOR)),
                                np.zeros((N_FAULTS, A.shape[1] - N_FAULTS))])
        M = np.vstack([A, prior_rows])
        b = np.concatenate([-model.Y, np.zeros(N_FAULTS)])
        x = np.linalg.lstsq(M, b, rcond=None)[0]
        return np.sum(np.square(M @ x - b))
    return objective(model.S) - objective(np.hstack([model.S, change]))


def scan_of(model):
    result, system = estimate_model(model, PRIOR)
    return scan_changes(system, result.map_estimate, PRIOR, model.whitening, N_CHANNELS)


def test_change_weights_of_each_shape():
    tau = onset_times(STAMPS)
    assert tau[0] != tau[0] and tau[30] == pytest.approx(3.05)   # NaN at k = 0
    step = change_weights(STAMPS, 30, 'step')
    assert step[:30].sum() == 0.0 and np.all(step[30:] == 1.0)
    ramp = change_weights(STAMPS, 30, 'ramp')
    np.testing.assert_allclose(ramp[30:], (STAMPS[30:] - 3.05) / (STAMPS[-1] - 3.05))
    assert ramp[:30].sum() == 0.0
    end = change_weights(STAMPS, 30, 'ramp_end')
    np.testing.assert_allclose(end[:30], (STAMPS[:30] - STAMPS[0]) / (3.05 - STAMPS[0]),
                               atol=1e-12)
    assert np.all(end[30:] == 1.0)
    between = change_weights(STAMPS, 30, 'ramp_between', 70)
    assert between[29] == 0.0 and between[70] == 1.0
    assert between[50] == pytest.approx((STAMPS[50] - 3.05) / (7.05 - 3.05))


def test_threshold_design_is_bonferroni_over_the_tests_of_a_flight():
    per_test = 1e-3 / (400 * (N_SAMPLES - 1))
    assert THRESHOLDS.single == pytest.approx(chi2.isf(per_test / N_FAULTS, 1))
    assert THRESHOLDS.several == pytest.approx(chi2.isf(per_test, N_FAULTS - 1))
    assert THRESHOLDS.isolation == pytest.approx(chi2.isf(1e-3 / (N_FAULTS - 1), 1))
    assert 30.0 < THRESHOLDS.single < 40.0


@pytest.mark.parametrize('fault, first', [(0, 60), (1, 20), (3, 100)])
def test_scan_of_a_step_equals_the_exact_refit_and_finds_the_onset(fault, first):
    size = np.zeros(N_FAULTS)
    size[fault] = 3.0
    model = window(lambda k: size if k >= first else np.zeros(N_FAULTS), seed=fault)
    scan = scan_of(model)
    row = hypotheses(N_FAULTS).index(((fault,), 'step'))
    # With a diagonal whitening and no biases the scan's columns are exact.
    for k in (first - 7, first, first + 11):
        assert scan.reduction[row, k] == pytest.approx(
            exact_reduction(model, k, (fault,)), rel=1e-8)
    assert scan.best(row) == first
    several = hypotheses(N_FAULTS).index((tuple(range(N_FAULTS)), 'step'))
    assert scan.reduction[several, first] == pytest.approx(
        exact_reduction(model, first, tuple(range(N_FAULTS))), rel=1e-8)


def refit_of(model):
    def refit(h: Hypothesis):
        after, system = estimate_model(change_model(model, h.first, h.changed, h.shape, h.end),
                                       np.concatenate([PRIOR, PRIOR[list(h.changed)]]))
        e = system.Y + system.S @ after.map_estimate
        T = np.hstack([np.eye(N_FAULTS), np.eye(N_FAULTS)[:, list(h.changed)]])[h.changed[0]]
        chi2_0 = model.Y + model.S @ estimate_model(model, PRIOR)[0].map_estimate
        return (chi2_0 @ chi2_0 - e @ e, e @ e / (len(e) - N_FAULTS - len(h.changed)),
                T @ after.map_estimate / math.sqrt(T @ after.covariance @ T))
    return refit


def test_decision_names_the_fault_that_stepped_and_its_onset():
    size = np.array([0.0, 0.0, 1.0, 0.0])
    model = window(lambda k: size if k >= 45 else np.zeros(N_FAULTS), seed=7)
    decision = decide(scan_of(model), THRESHOLDS, STAMPS, refit_of(model))
    assert decision.changed == (2,) and decision.isolation == (2,)
    assert decision.shape == 'step' and decision.first == 45
    assert decision.onset_s == pytest.approx(4.55)
    assert 0.5 / math.sqrt(12) * 0.1 <= decision.onset_sigma_s <= 0.5


def test_two_faults_with_the_same_signature_are_an_ambiguity_group():
    rng = np.random.default_rng(3)
    S = rng.normal(size=(N_SAMPLES, N_CHANNELS, N_FAULTS))
    S[:, :, 1] = 2.0 * S[:, :, 0]          # drag seen exactly as twice the thrust loss
    size = np.array([1.0, 0.0, 0.0, 0.0])
    model = window(lambda k: size if k >= 60 else np.zeros(N_FAULTS), seed=4, signatures=S)
    decision = decide(scan_of(model), THRESHOLDS, STAMPS, refit_of(model))
    assert decision.changed in ((0,), (1,))
    assert set(decision.isolation) == {0, 1}


def test_a_ramp_is_fitted_as_a_ramp_with_its_value_now():
    def fault(k):
        return np.array([0.0, max(0.0, (STAMPS[k] - 5.05) / 4.0), 0.0, 0.0])
    model = window(fault, seed=9, noise=0.01)
    decision = decide(scan_of(model), THRESHOLDS, STAMPS, refit_of(model))
    assert decision.changed == (1,) and decision.shape == 'ramp'
    assert decision.onset_s == pytest.approx(5.05, abs=0.1)
    after, _ = estimate_model(change_model(model, decision.first, (1,), 'ramp'),
                              np.concatenate([PRIOR, PRIOR[[1]]]))
    T = np.array([0.0, 1.0, 0.0, 0.0, 1.0])        # f_after = f_before + delta
    # The window states unit noise; its data carry 0.01: the error is a hundredth of sigma.
    sigma = math.sqrt(T @ after.covariance @ T)
    assert T @ after.map_estimate == pytest.approx(fault(-1)[1], abs=0.05 * sigma)


def test_a_ramp_that_ended_near_the_window_end_is_fitted_between_its_breaks():
    """A flight of campaigns/onsets.yaml (tactical, a 0.88 % thrust ramp over 252.4 to
    266.6 s): in the 269 s test the ramp_end profile (rising from the window's first
    sample) puts its break before the ramp's start, and fitted as still rising the window
    was an unmodeled anomaly (chi^2/dof 6.7). The ends tried from the ramp's own break find
    where it ended; no anomaly is raised."""
    scenario = parse_scenario({'name': 'onsets-000097', 'faults': {'thrust_loss': {
        'value': 0.8788877719673841, 'onset': 252.36060813618712, 'ramp': 14.240496725014939}},
        'noise': {'seed': 791511250, 'grade': 'tactical'}}, 'test')
    updates = run_offline(scenario, duration_s=276.0).updates
    assert [u.t for u in updates if u.anomaly_level != 'OK'] == []
    last = updates[-1]
    assert last.t == pytest.approx(275.0) and last.change_shape == 'ramp_between'
    assert last.onset_s == pytest.approx(252.36, abs=0.3)
    assert last.estimate['thrust_loss'] == pytest.approx(0.879, abs=3 * last.sigma['thrust_loss'])


@pytest.mark.parametrize('noise', [1.0, 2.0])
def test_constant_faults_accept_no_change_whatever_the_noise_level(noise):
    # 200 windows with constant faults, at the stated noise level and at twice it: the
    # statistic is measured against the fit's own noise level, so neither accepts one.
    faults = np.array([1.0, 4.0, 25.0, 0.5])
    largest = []
    for seed in range(200):
        model = window(lambda k: faults, seed=seed, noise=noise)
        scan = scan_of(model)
        largest.append(scan.statistic.max())
        assert decide(scan, THRESHOLDS, STAMPS, refit_of(model)) is None
    # And the statistic is the chi^2 it is designed as: the largest of ~ (N - 1) x 12
    # correlated chi^2_1 and chi^2_4 per window has a median well above its chi^2_1 median.
    assert chi2.ppf(0.5, 1) < np.median(largest) < THRESHOLDS.single


def synthetic_updates(seed, n_samples, faults_at, velocity_rate_offset_at=lambda t: 0.0):
    """The updates of an estimator of 10 s windows, updates every 5 s and change tests
    every second, fed signatures drawn afresh every sample, the faults ``faults_at(t)``
    and an offset added to velocity_rate's residual (in its noise sigmas), noise 1e-3 of
    each channel's full scale."""
    rng = np.random.default_rng(seed)
    config = EstimatorConfig(window_samples=100, update_period_s=5.0,
                             model_error_fraction=(0.0,) * 4, residual_noise_fraction=1e-3,
                             design_flight_s=30.0, change_test_period_s=1.0)
    scales = np.array([bus.RESIDUAL_SCALE[c] for c in bus.RESIDUAL_CHANNELS])
    estimator = RecedingHorizonEstimator(config)
    updates = []
    for k in range(1, n_samples + 1):
        t = k / 10.0
        s = rng.normal(size=(4, 4)) * scales[:, None]
        r = -s @ faults_at(t) + 1e-3 * scales * rng.normal(size=4)
        r[0] += 1e-3 * scales[0] * velocity_rate_offset_at(t)
        update = estimator.add(t, r, s)
        if update is not None:
            updates.append(update)
    return updates


def test_estimator_raises_an_alarm_update_at_once_and_keeps_its_schedule():
    # Pitch gain steps by 0.5 % at 13.05 s: an alarm update follows the onset within a
    # second, with the value after the change, and the scheduled updates stay on their grid.
    updates = synthetic_updates(
        11, 300, lambda t: np.array([1.0, 0.0, 0.0, 0.5 if t > 13.05 else 0.0]))
    scheduled = [u.t for u in updates if u.kind == 'scheduled']
    assert scheduled == pytest.approx([10.0, 15.0, 20.0, 25.0, 30.0])
    alarms = [u for u in updates if u.kind == 'alarm']
    # The thrust loss there from the start is alarmed by the filling window, at once.
    assert alarms[0].t == pytest.approx(5.0) and alarms[0].change == 'none'
    assert update_levels(alarms[0])[bus.THRUST_LOSS] != 'OK'
    after = [u for u in alarms if u.t > 13.05]
    assert after and after[0].t <= 14.1
    first = after[0]
    assert first.changed == (bus.PITCH_SENSOR_GAIN,) and first.isolation == first.changed
    assert first.onset_s == pytest.approx(13.05, abs=3 * first.onset_sigma_s + 1e-9)
    assert first.estimate[bus.PITCH_SENSOR_GAIN] == pytest.approx(
        0.5, abs=4 * first.sigma[bus.PITCH_SENSOR_GAIN])
    assert first.estimate[bus.THRUST_LOSS] == pytest.approx(1.0, abs=4 * first.sigma[bus.THRUST_LOSS])
    # The windows across the onset report the value after it; the one after, no change.
    at_15 = next(u for u in updates if u.t == pytest.approx(15.0))
    assert at_15.change == bus.PITCH_SENSOR_GAIN
    assert updates[-1].change == 'none'


def test_the_filling_window_alarms_a_fault_there_from_the_start_and_nothing_on_a_healthy_one():
    # Thrust loss 1 % from the first sample: no change to accept, yet the first test of
    # the filling window (50 samples, 5.0 s) names it; then nothing until the schedule.
    updates = synthetic_updates(12, 100, lambda t: np.array([1.0, 0.0, 0.0, 0.0]))
    assert [(round(u.t, 6), u.kind) for u in updates] == [(5.0, 'alarm'), (10.0, 'scheduled')]
    levels = update_levels(updates[0])
    assert levels[bus.THRUST_LOSS] in ('WARN', 'ERROR')
    assert {f: l for f, l in levels.items() if l != 'OK'}.keys() == {bus.THRUST_LOSS}
    assert updates[0].estimate[bus.THRUST_LOSS] == pytest.approx(
        1.0, abs=4 * updates[0].sigma[bus.THRUST_LOSS])
    healthy = synthetic_updates(12, 100, lambda t: np.zeros(4))
    assert [(round(u.t, 6), u.kind) for u in healthy] == [(10.0, 'scheduled')]


def test_filling_tests_counts_the_change_tests_before_the_first_update(monkeypatch):
    # The alerts' Bonferroni count takes config.filling_tests: it must be what is run.
    fits = []
    fit = RecedingHorizonEstimator._fit
    monkeypatch.setattr(RecedingHorizonEstimator, '_fit',
                        lambda self: fits.append(len(self._samples)) or fit(self))
    updates = synthetic_updates(13, 100, lambda t: np.zeros(4))
    assert fits[:-1] == [50, 60, 70, 80, 90] and fits[-1] == 100 and len(updates) == 1
    config = EstimatorConfig(window_samples=100, change_test_period_s=1.0)
    assert config.filling_tests == 5
    assert EstimatorConfig().filling_tests == 10          # 5, 7, ..., 23 s before the 25 s update
    assert EstimatorConfig(change_detection=False).filling_tests == 0


def test_whitening_unproject_inverts_project():
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.normal(size=(40, 3)))
    whitening = Whitening(None, np.ones(40), Q, np.array([0.2, 0.5, 0.9]))
    x = rng.normal(size=(40, 5))
    np.testing.assert_allclose(whitening.unproject(whitening.project(x)), x, rtol=1e-12)
    np.testing.assert_allclose(whitening.project(x[:, 0]), whitening.project(x)[:, 0])


# A sensor offset against the faults: a window whose velocity_rate signatures have the
# time shapes of the physics (thrust loss ~ 1 / mass, drag ~ dynamic pressure, which
# rises through the window), a constant velocity_rate bias marginalised (a nuisance with
# a unit prior, as the whitening does for the sensors' biases), and a step in one of them.
OFFSET_THRESHOLDS = ChangeThresholds.design(1e-3, 400, N_SAMPLES - 1, N_FAULTS, 1e-3,
                                            N_CHANNELS, 1e-3)
OFFSET_PRIOR = 1e6


def shaped_window(fault_of_sample, offset_of_sample, seed):
    rng = np.random.default_rng(seed)
    t = STAMPS - STAMPS[0]
    S = rng.normal(size=(N_SAMPLES, N_CHANNELS, N_FAULTS))
    S[:, 0, 0] = 1.0 / (1.0 - 0.02 * t)                 # thrust: 1 / mass
    S[:, 2, 0] = 0.5 / (1.0 - 0.02 * t)                 # and the pitching moment it gives
    S[:, 0, 1] = 0.2 * (1.0 + 0.3 * t) ** 2             # drag: the dynamic pressure
    S[:, 1:, 1] = 0.0
    S[:, 0, 2:] = 0.0                                   # gimbal, pitch gain: elsewhere
    f = np.array([fault_of_sample(k) for k in range(N_SAMPLES)])
    Y = -np.einsum('kcf,kf->kc', S, f) + rng.normal(size=(N_SAMPLES, N_CHANNELS))
    Y[:, 0] += np.array([offset_of_sample(k) for k in range(N_SAMPLES)]) + 0.7
    m = N_SAMPLES * N_CHANNELS
    bias = np.zeros(m)
    bias[0::N_CHANNELS] = 1.0                           # one sigma of the constant bias
    norm = np.linalg.norm(bias)
    whitening = Whitening(None, np.ones(m), (bias / norm)[:, None],
                          np.array([1.0 - 1.0 / math.hypot(1.0, norm)]))
    raw = np.hstack([S.reshape(m, N_FAULTS), np.zeros((m, N_FAULTS * N_FAULTS))])
    return WindowModel(STAMPS, whitening.project(Y.ravel()),
                       whitening.project(S.reshape(m, N_FAULTS)),
                       np.zeros((m, N_FAULTS, N_FAULTS)), whitening, raw)


def offset_refit_of(model):
    faults = refit_of(model)

    def refit(h: Hypothesis):
        if h.offset is None:
            return faults(h)
        after, system = estimate_model(offset_model(model, h.first, h.offset),
                                       np.append(PRIOR, OFFSET_PRIOR))
        e = system.Y + system.S @ after.map_estimate
        chi2_0 = model.Y + model.S @ estimate_model(model, PRIOR)[0].map_estimate
        return (chi2_0 @ chi2_0 - e @ e, e @ e / (len(e) - N_FAULTS - 1),
                after.map_estimate[-1] / math.sqrt(after.covariance[-1, -1]))
    return refit


def offset_decision(model):
    result, system = estimate_model(model, PRIOR)
    scan = scan_changes(system, result.map_estimate, PRIOR, model.whitening, N_CHANNELS,
                        offsets=True)
    return scan, decide(scan, OFFSET_THRESHOLDS, STAMPS, offset_refit_of(model))


def test_offset_threshold_is_bonferroni_over_the_channels():
    per_test = 1e-3 / (400 * (N_SAMPLES - 1))
    assert OFFSET_THRESHOLDS.offset == pytest.approx(chi2.isf(per_test / N_CHANNELS, 1))
    assert THRESHOLDS.offset == math.inf


def test_scan_of_an_offset_step_equals_the_exact_refit():
    model = shaped_window(lambda k: np.zeros(N_FAULTS), lambda k: 1.5 * (k >= 50), seed=5)
    scan, _ = offset_decision(model)
    # The GLR by lstsq of the whitened system with the step column appended (the faults'
    # prior, the offset free), built here from the raw step and the bias projection.
    for k in (30, 50, 90):
        column = np.zeros(N_SAMPLES * N_CHANNELS)
        column[k * N_CHANNELS::N_CHANNELS] = 1.0
        G = model.whitening.project(column)[:, None]

        def objective(A):
            prior = np.hstack([np.diag(1 / np.sqrt(PRIOR)),
                               np.zeros((N_FAULTS, A.shape[1] - N_FAULTS))])
            M = np.vstack([A, prior])
            b = np.concatenate([-model.Y, np.zeros(N_FAULTS)])
            return np.sum(np.square(M @ np.linalg.lstsq(M, b, rcond=None)[0] - b))
        assert scan.offset_reduction[0, k] == pytest.approx(
            objective(model.S) - objective(np.hstack([model.S, G])), rel=1e-8)


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_a_velocity_rate_offset_step_is_an_anomaly_not_a_fault(seed):
    model = shaped_window(lambda k: np.zeros(N_FAULTS), lambda k: 4.0 * (k >= 50), seed)
    _, decision = offset_decision(model)
    assert decision.offset == 0 and decision.anomaly
    assert decision.changed == () and decision.isolation == ()
    assert decision.first == pytest.approx(50, abs=2)


@pytest.mark.parametrize('fault, size', [(0, 1.5), (1, 3.0)])
@pytest.mark.parametrize('seed', [1, 2, 3])
def test_a_drag_or_thrust_step_is_named_not_taken_for_an_offset(fault, size, seed):
    step = np.zeros(N_FAULTS)
    step[fault] = size
    model = shaped_window(lambda k: step * (k >= 50), lambda k: 0.0, seed)
    _, decision = offset_decision(model)
    assert decision.offset is None and not decision.anomaly
    assert decision.changed == (fault,) and decision.isolation == (fault,)


def test_an_offset_step_too_short_to_tell_from_drag_names_nothing():
    # The last 12 samples after the step: drag's rise and a constant look alike.
    model = shaped_window(lambda k: np.zeros(N_FAULTS), lambda k: 4.0 * (k >= 108), seed=4)
    _, decision = offset_decision(model)
    assert decision.offset == 0 and not decision.anomaly and decision.changed == ()


def test_estimator_raises_the_anomaly_for_a_velocity_rate_offset_step_and_names_no_fault():
    # Constant faults; velocity_rate's residual steps by 3 sigma at 13.05 s: the alarm
    # update within a second raises the anomaly naming velocity_rate, no fault alarmed
    # or changed (no constant fault with signatures drawn afresh looks like a step).
    updates = synthetic_updates(12, 200, lambda t: np.array([1.0, 0.0, 0.0, 0.5]),
                                lambda t: 3.0 * (t > 13.05))
    # (The filling window's alarm at 5.0 s names the constant faults.)
    alarms = [u for u in updates if u.kind == 'alarm' and u.t > 13.05]
    assert alarms and alarms[0].t <= 14.1
    first = alarms[0]
    assert first.anomaly_level in ('WARN', 'ERROR') and first.anomaly_channels == ('velocity_rate',)
    assert first.changed == () and first.anomaly_since == first.t
    levels = update_levels(first)
    assert all(levels[f] == 'OK' for f in bus.FAULTS)
    assert levels[bus.UNMODELED_ANOMALY] == first.anomaly_level
