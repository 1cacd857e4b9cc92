"""The persistent estimator: the bound-constrained arrival-cost solve against closed forms
and its optimality conditions, the arrival-cost chain against the moving-horizon
recursion, the damage constraints, and the mode plumbing."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from central_ivhm.estimator import (FAULT_SIGMA_PRIOR, EstimatorConfig,
                                    RecedingHorizonEstimator)
from central_ivhm.modes import (MODES, estimator_from_parameters, estimator_parameters,
                                make_estimator)
from central_ivhm.persistent import PersistentConfig, PersistentEstimator, solve_arrival
from ivhm_common import bus

F = np.array(FAULT_SIGMA_PRIOR)
NO_BOUND = np.full(4, -np.inf)


def random_problem(seed: int, m: int = 40, column_scales=(1.0, 1.0, 1.0, 1.0)):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, 4)) * np.array(column_scales)
    b = rng.normal(size=m)
    mean = rng.normal(size=4)
    root = rng.normal(size=(4, 4))
    prior = root @ root.T + 0.5 * np.eye(4)
    return A, b, mean, prior


def closed_form(A, b, mean, prior):
    """The unconstrained MAP in information form, with explicit inverses."""
    H = A.T @ A + np.linalg.inv(prior)
    P = np.linalg.inv(H)
    return P @ (A.T @ b + np.linalg.solve(prior, mean)), P


@pytest.mark.parametrize('scales', [(1.0, 1.0, 1.0, 1.0), (1e-4, 1.0, 1e2, 1e-2)])
def test_without_bounds_matches_the_closed_form(scales):
    A, b, mean, prior = random_problem(1, column_scales=scales)
    f_cf, P_cf = closed_form(A, b, mean, prior)
    result = solve_arrival(A, b, mean, prior, NO_BOUND)
    np.testing.assert_allclose(result.estimate, f_cf, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(result.covariance, P_cf, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(result.sigma, np.sqrt(np.diag(P_cf)), rtol=1e-8)
    assert not result.active.any()


def test_without_data_returns_the_prior():
    mean, prior = np.array([1.0, 2.0, 3.0, 4.0]), np.diag(F ** 2)
    result = solve_arrival(np.zeros((0, 4)), np.zeros(0), mean, prior, np.zeros(4))
    np.testing.assert_allclose(result.estimate, mean)
    np.testing.assert_allclose(result.covariance, prior)


@pytest.mark.parametrize('seed', range(5))
def test_bounded_solution_meets_the_kkt_conditions(seed):
    A, b, mean, prior = random_problem(seed)
    f_free, _ = closed_form(A, b, mean, prior)
    lower = f_free + np.array([0.5, -0.5, 0.3, -0.3])   # two bounds cut the free optimum
    result = solve_arrival(A, b, mean, prior, lower)
    f = result.estimate
    # Gradient of the cost / 2; at a bounded minimum it vanishes on the free components and
    # points into the feasible side (>= 0) on the active ones.
    gradient = A.T @ (A @ f - b) + np.linalg.solve(prior, f - mean)
    assert np.all(f >= lower - 1e-12)
    assert result.active.any()
    np.testing.assert_allclose(f[result.active], lower[result.active], atol=1e-12)
    assert np.all(gradient[result.active] >= -1e-9)
    np.testing.assert_allclose(gradient[~result.active], 0.0, atol=1e-9)
    # The covariance stays the unconstrained one: the bounds cut the Gaussian, not its width.
    np.testing.assert_allclose(result.covariance, closed_form(A, b, mean, prior)[1], rtol=1e-8)


def test_independent_faults_are_clipped_one_by_one():
    # Orthogonal columns and a diagonal prior: the problem separates, so each bounded
    # estimate is max(lower, unconstrained).
    A = np.diag([2.0, 1.0, 0.5, 3.0])
    b = np.array([-1.0, 2.0, -3.0, 0.3])
    mean, prior = np.zeros(4), np.eye(4)
    free = A.diagonal() * b / (A.diagonal() ** 2 + 1.0)
    result = solve_arrival(A, b, mean, prior, np.zeros(4))
    np.testing.assert_allclose(result.estimate, np.maximum(free, 0.0), atol=1e-14)
    assert result.active.tolist() == (free < 0).tolist()


# --- the arrival-cost chain ---------------------------------------------------------------

#: Channel scales like the paper's residuals.
SCALES = np.array([1.5, 3e-3, 1e-3, 5e-3])
SMALL = dict(window_samples=25, update_period_s=1.0,
             model_error_fraction=(0.0, 0.0, 0.0, 0.0), residual_noise_fraction=1e-2)


def small(noise: float, **settings) -> EstimatorConfig:
    """The small windows with V the noise ``_feed`` adds (``noise`` channel scales): the
    windows fit their data, so the chain carries them."""
    return EstimatorConfig(**{**SMALL, 'residual_noise_fraction': noise, **settings})


def _feed(estimator, n_samples, fault_of, seed=0, noise=0.0, signature_of=None):
    """Samples at 0.1 s with a random well-conditioned signature block per sample and the
    residual -s f(t) plus white noise of ``noise`` channel scales."""
    rng = np.random.default_rng(seed)
    updates = []
    for k in range(1, n_samples + 1):
        t = k / 10
        s = rng.normal(size=(4, 4)) * SCALES[:, None]
        if signature_of is not None:
            s = signature_of(t, s)
        r = -s @ fault_of(t) + noise * SCALES * rng.normal(size=4)
        update = estimator.add(t, r, s)
        if update is not None:
            updates.append(update)
    return updates


def test_first_updates_equal_the_window_gls_then_the_arrival_cost_adds_information():
    config = small(0.5)
    truth = np.array([1.0, 4.0, 25.0, 0.5])
    window = _feed(RecedingHorizonEstimator(config), 100, lambda t: truth, noise=0.5)
    persistent = _feed(PersistentEstimator(config), 100, lambda t: truth, noise=0.5)
    assert [u.t for u in window] == [u.t for u in persistent]
    # Until a window begins after the first update's end, there is no arrival cost:
    # updates at 2.5, 3.5, 4.5 s (windows from 0.1, 1.1, 2.1 s) are the window GLS.
    for w, p in zip(window[:3], persistent[:3]):
        assert p.estimate == pytest.approx(w.estimate, rel=1e-9)
        assert p.sigma == pytest.approx(w.sigma, rel=1e-9)
    # Later the prior of the chain adds information: every sigma below the window's.
    for w, p in zip(window[3:], persistent[3:]):
        for fault in bus.FAULTS:
            assert p.sigma[fault] < w.sigma[fault]
        assert p.observable == w.observable and p.held_from == w.held_from


def test_arrival_cost_is_the_posterior_before_the_window_grown_by_the_random_walk():
    # One fault seen (drag, channel 0), the others without signature: the window GLS of
    # the 5.5 s update is that fault's scalar GLS, with the 2.5 s posterior as its prior.
    config = small(0.3, hold_random_walk_s=20.0)

    def only_drag(t, s):
        s = np.zeros((4, 4))
        s[0, 1] = SCALES[0] * (1.0 + 0.5 * np.sin(t))
        return s

    estimator = PersistentEstimator(config)
    updates = _feed(estimator, 55, lambda t: np.array([0.0, 2.0, 0.0, 0.0]),
                    noise=0.3, signature_of=only_drag)
    first, last = updates[0], updates[3]
    assert (first.t, last.t) == pytest.approx((2.5, 5.5))
    system = estimator.last_system
    A, b = system.whitened()
    a, y = A[:, 1], b
    prior_var = first.sigma['drag_increase'] ** 2 + F[1] ** 2 * (5.5 - 2.5) / 20.0
    info = a @ a + 1.0 / prior_var
    expected = (a @ y + first.estimate['drag_increase'] / prior_var) / info
    assert last.estimate['drag_increase'] == pytest.approx(max(expected, 0.0), rel=1e-9)
    # The sigma widened by the noise level the window's fit measured (at least 1).
    assert last.noise_ratio >= 1.0
    assert last.sigma['drag_increase'] == pytest.approx(
        (info / last.noise_ratio) ** -0.5, rel=1e-9)
    # The faults without any signature keep the prior: estimate 0, sigma grown from F.
    assert last.estimate['thrust_loss'] == 0.0
    assert not last.observable['thrust_loss'] and last.held_from['thrust_loss'] is None


@pytest.mark.parametrize('mode', ['persistent', 'monotone'])
def test_no_estimate_below_zero_on_a_nominal_noisy_feed(mode):
    # No fault and noise of half the channel scales: the window GLS scatters both ways.
    config = small(0.5)
    window = _feed(RecedingHorizonEstimator(config), 400, lambda t: np.zeros(4), noise=0.5)
    constrained = _feed(make_estimator(mode, config), 400, lambda t: np.zeros(4), noise=0.5)
    assert min(u.estimate[f] for u in window for f in bus.FAULTS) < 0.0   # the premise
    assert min(u.estimate[f] for u in constrained for f in bus.FAULTS) >= 0.0
    assert any(u.estimate[f] > 0.0 for u in constrained for f in bus.FAULTS)


def test_monotone_never_falls_more_than_its_tolerance():
    # A short random walk (10 s) and noise twice the channel scales: the estimates scatter.
    # The faults ramp up over the first 2 s; the windows after it see constant faults.
    config = small(2.0, hold_random_walk_s=10.0)
    tolerance = 0.5
    updates = _feed(make_estimator('monotone', config, PersistentConfig(tolerance)), 400,
                    lambda t: np.array([1.0, 4.0, 25.0, 0.5]) * min(t / 2.0, 1.0), noise=2.0)
    # The allowed fall: c standard deviations of the one-step prediction.
    falls = [(previous.estimate[f] - u.estimate[f]) / np.sqrt(
                 previous.sigma[f] ** 2 + F[j] ** 2 * (u.t - previous.t) / 10.0)
             for previous, u in zip(updates, updates[1:]) if previous.window[0] > 2.0
             for j, f in enumerate(bus.FAULTS)]
    assert max(falls) <= tolerance + 1e-9
    assert max(falls) > 0.5 * tolerance   # the tolerance is used, not a plain ratchet


# --- the modes and their parameters -------------------------------------------------------

def test_parameters_cover_every_setting_and_build_each_mode():
    parameters = estimator_parameters()
    assert parameters['mode'] == 'window'
    assert parameters['fault_sigma_prior'] == list(FAULT_SIGMA_PRIOR)
    assert {'window_samples', 'hold_random_walk_s', 'monotone_tolerance_sigma'} <= set(parameters)
    kinds = {mode: type(estimator_from_parameters({**parameters, 'mode': mode}))
             for mode in MODES}
    assert kinds == {'window': RecedingHorizonEstimator, 'persistent': PersistentEstimator,
                     'monotone': PersistentEstimator}
    assert estimator_from_parameters({'mode': 'monotone'}).monotone


@pytest.mark.parametrize('parameters, message', [
    ({'mode': 'healing'}, 'mode must be one of window, persistent, monotone'),
    ({'window_size': 3}, "unknown estimator parameter 'window_size'"),
    ({'monotone_tolerance_sigma': -1.0}, 'monotone_tolerance_sigma must be'),
])
def test_bad_parameters_are_named(parameters, message):
    with pytest.raises(ValueError, match=message):
        estimator_from_parameters(parameters)


def test_a_change_restarts_the_chain_at_its_onset():
    # Drag steps from 0 to 3 % at 6.05 s. The window GLS fits the change in the windows
    # that hold the onset; the persistent chain restarts there, so the first updates whose
    # windows follow the onset are not pulled towards the old value. Without the change
    # model and without the consistency gate (the chain carried across the step), they are.
    def step(t):
        return np.array([1.0, 3.0 if t > 6.05 else 0.0, 25.0, 0.5])

    config = small(0.5)
    window = _feed(RecedingHorizonEstimator(config), 100, step, noise=0.5)
    persistent = _feed(PersistentEstimator(config), 100, step, noise=0.5)
    ungated = _feed(PersistentEstimator(replace(config, change_detection=False),
                                        PersistentConfig(consistency_ratio=np.inf)),
                    100, step, noise=0.5)
    drag = bus.DRAG_INCREASE
    across = [u for u in window if u.window[0] < 6.05 < u.t and u.kind == 'scheduled']
    assert across and all(u.changed == (drag,) for u in across)
    assert all(abs(u.onset_s - 6.05) <= 3 * u.onset_sigma_s + 0.05 for u in across)
    after = [i for i, u in enumerate(persistent) if u.window[0] > 6.05][:3]
    errors = [abs(persistent[i].estimate[drag] - 3.0) for i in after]
    assert all(e <= 3 * persistent[i].sigma[drag] for e, i in zip(errors, after))
    pulled = [u for u in ungated if u.window[0] > 6.05][:3]
    assert max(abs(u.estimate[drag] - 3.0) for u in pulled) > 2 * max(errors)
