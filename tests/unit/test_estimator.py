"""The GLS window estimate, its model-error floor, the receding-horizon schedule and the
carry-forward of faults a window cannot observe, against closed forms."""
import math
from fractions import Fraction

import numpy as np
import pytest

from central_ivhm.estimator import FAULT_SIGMA_PRIOR, EstimatorConfig, RecedingHorizonEstimator
from central_ivhm.gls import COND_SINGULAR, estimate_window
from central_ivhm.whitening import noise_variance, window_noise_variance

F = np.array(FAULT_SIGMA_PRIOR)
PRIOR_VARIANCE = F ** 2
#: The paper scenario: thrust loss, drag increase, gimbal sluggishness, pitch gain loss (%).
F_TRUE = np.array([1.0, 4.0, 25.0, 0.5])
#: The paper's Fig. 3 full scales of the residual channels, independent of the bus module.
PAPER_SCALES = np.array([1.5, 3e-3, 1e-3, 5e-3])
#: The noise floor alone (no model-error floor): V does not depend on the data, and the
#: closed forms of the schedule tests stay exact.
NO_MODEL_ERROR = dict(model_error_fraction=(0.0, 0.0, 0.0, 0.0))


def random_signatures(n_samples: int, seed: int) -> np.ndarray:
    """A well-conditioned (4 n_samples x 4) S, rows scaled like the residual channels."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(4 * n_samples, 4)) * np.tile(PAPER_SCALES, n_samples)[:, None]


def gls_closed_form(Y, S, V, R):
    """Eq. (3.25) literally, with an explicit inverse (fine on a well-conditioned case)."""
    M = np.diag(1.0 / R) + S.T @ (S / V[:, None])
    P = np.linalg.inv(M)
    return -np.linalg.solve(M, S.T @ (Y / V)), P


def test_matches_closed_form_gls_on_well_conditioned_window():
    S = random_signatures(25, seed=1)
    Y = np.random.default_rng(2).normal(size=100) * np.tile(PAPER_SCALES, 25)
    V = np.tile(noise_variance('channel_scaled', 0.1), 25)
    f_cf, P_cf = gls_closed_form(Y, S, V, PRIOR_VARIANCE)
    assert np.linalg.cond(P_cf) < 1e3   # the premise: the explicit inverse is accurate here

    est = estimate_window(Y, S, V, PRIOR_VARIANCE, observability_ratio=1.0)

    np.testing.assert_allclose(est.estimate, f_cf, rtol=1e-10)
    np.testing.assert_allclose(est.covariance, P_cf, rtol=1e-10, atol=1e-14 * np.abs(P_cf).max())
    np.testing.assert_allclose(est.sigma, np.sqrt(np.diag(P_cf)), rtol=1e-10)
    np.testing.assert_allclose(est.information_ratio, PRIOR_VARIANCE / np.diag(P_cf), rtol=1e-10)
    assert est.condition_number == pytest.approx(
        np.linalg.cond(S / np.sqrt(V)[:, None] * F), rel=1e-10)
    assert est.condition_number_raw == pytest.approx(np.linalg.cond(S), rel=1e-10)


def test_noise_free_window_converges_to_true_fault_as_v_vanishes():
    S = random_signatures(10, seed=3) / PAPER_SCALES.max()   # O(1) signatures, V = v I
    Y = -S @ F_TRUE
    # Leading order in v of the prior's shrinkage: f_hat - f = -v (S^T S)^-1 R^-1 f.
    shrinkage_per_v = -np.linalg.solve(S.T @ S, F_TRUE / PRIOR_VARIANCE)
    for v in (1e-2, 1e-4):
        est = estimate_window(Y, S, np.full(40, v), PRIOR_VARIANCE)
        np.testing.assert_allclose(est.estimate - F_TRUE, v * shrinkage_per_v, rtol=0.05)
    est = estimate_window(Y, S, np.full(40, 1e-14), PRIOR_VARIANCE)
    np.testing.assert_allclose(est.estimate, F_TRUE, rtol=1e-10)


def test_prior_shrinkage_of_a_single_fault_matches_scalar_closed_form():
    # Only thrust loss has a signature: s = 0.1 in 4 residuals of variance 1, F = 20, so
    # x = sum(s^2 / v) F^2 = 16: f_hat = f x / (1 + x), sigma = F / sqrt(1 + x).
    S = np.zeros((4, 4))
    S[:, 0] = 0.1
    Y = -S @ np.array([3.0, 0.0, 0.0, 0.0])
    est = estimate_window(Y, S, np.ones(4), PRIOR_VARIANCE, observability_ratio=0.5)
    assert est.estimate[0] == pytest.approx(3.0 * 16.0 / 17.0, rel=1e-12)
    assert est.sigma[0] == pytest.approx(20.0 / np.sqrt(17.0), rel=1e-12)
    assert est.information_ratio[0] == pytest.approx(17.0, rel=1e-12)
    assert est.observable.tolist() == [True, False, False, False]
    # The faults without a signature keep the prior: estimate 0, sigma F, information 1.
    assert est.estimate[1:].tolist() == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(est.sigma[1:], F[1:], rtol=1e-12)
    np.testing.assert_allclose(est.information_ratio[1:], 1.0, rtol=1e-12)
    # The default ratio 0.2 does not count it as observable: the prior pulls the estimate
    # by 1 / 17 = 5.9 % (sigma / F = 0.24), more than the 4 % it allows.
    default = estimate_window(Y, S, np.ones(4), PRIOR_VARIANCE)
    assert default.observable.tolist() == [False] * 4
    assert default.estimate.tolist() == [0.0] * 4
    assert default.sigma[0] == pytest.approx(20.0 / np.sqrt(17.0), rel=1e-12)


@pytest.mark.parametrize('x, observable', [(23.0, False), (25.0, True)])
def test_default_observability_bounds_the_prior_pull_at_4_percent(x, observable):
    # sigma / F = 1 / sqrt(1 + x) <= 0.2 iff x >= 24, i.e. the pull 1 / (1 + x) <= 4 %.
    S = np.zeros((1, 4))
    S[0, 1] = np.sqrt(x) / F[1]
    est = estimate_window(-S @ F_TRUE, S, np.ones(1), PRIOR_VARIANCE)
    assert bool(est.observable[1]) is observable
    assert est.estimate[1] == (pytest.approx(4.0 * x / (1.0 + x), rel=1e-12) if observable
                               else 0.0)


@pytest.mark.parametrize('x, observable', [(2.0, False), (3.2, True), (8.0, True)])
def test_observability_threshold_on_scalar_closed_form(x, observable):
    # One drag residual of variance 1 with s^2 F^2 = x: posterior/prior sigma 1/sqrt(1 + x),
    # observable iff that is <= 0.5, i.e. x >= 3.
    S = np.zeros((1, 4))
    S[0, 1] = np.sqrt(x) / F[1]
    Y = -S @ F_TRUE
    est = estimate_window(Y, S, np.ones(1), PRIOR_VARIANCE, observability_ratio=0.5)
    assert bool(est.observable[1]) is observable
    assert est.sigma[1] == pytest.approx(F[1] / np.sqrt(1.0 + x), rel=1e-12)
    assert est.estimate[1] == (pytest.approx(4.0 * x / (1.0 + x), rel=1e-12) if observable
                               else 0.0)


def test_all_zero_signatures_give_the_prior_and_finite_numbers():
    est = estimate_window(np.full(40, 0.3), np.zeros((40, 4)), np.full(40, 1e-6), PRIOR_VARIANCE)
    assert est.estimate.tolist() == [0.0] * 4
    np.testing.assert_allclose(est.sigma, F, rtol=1e-15)
    assert not est.observable.any()
    assert est.condition_number == est.condition_number_raw == COND_SINGULAR
    assert np.isfinite(est.covariance).all()


def _exact_gls(Y, S, V, R):
    """Eq. (3.25) in exact rational arithmetic on the float inputs: (f_hat, diag P)."""
    Yq, Vq, Rq = ([Fraction(float(x)) for x in a] for a in (Y, V, R))
    Sq = [[Fraction(float(x)) for x in row] for row in S]
    n = len(Rq)
    M = [[(1 / Rq[i] if i == j else 0) + sum(row[i] * row[j] / v for row, v in zip(Sq, Vq))
          for j in range(n)] for i in range(n)]
    rhs = [-sum(row[i] * y / v for row, y, v in zip(Sq, Yq, Vq)) for i in range(n)]
    # Gauss-Jordan on [M | rhs | I]: exact, so any non-zero pivot will do.
    aug = [M[i] + [rhs[i]] + [Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    for c in range(n):
        p = next(r for r in range(c, n) if aug[r][c] != 0)
        aug[c], aug[p] = aug[p], aug[c]
        aug[c] = [x / aug[c][c] for x in aug[c]]
        for r in range(n):
            if r != c and aug[r][c] != 0:
                aug[r] = [x - aug[r][c] * y for x, y in zip(aug[r], aug[c])]
    return (np.array([float(aug[i][n]) for i in range(n)]),
            np.array([float(aug[i][n + 1 + i]) for i in range(n)]))


def test_ill_conditioned_window_matches_exact_reference():
    # Columns 0 and 1 differ by 2^-26 (~1.5e-8): cond(S) ~ 1e8, and with a tiny V the data,
    # not the prior, decide the nearly collinear direction: cond(A) ~ 1e8 too. Normal
    # equations would square that to ~1e16 and lose every digit.
    rng = np.random.default_rng(4)
    G = rng.integers(-8, 9, size=(40, 4)).astype(float)
    S = G.copy()
    S[:, 1] = G[:, 0] + 2.0 ** -26 * G[:, 1]
    Y = -S @ F_TRUE + rng.normal(scale=1e-9, size=40)
    V, R = np.full(40, 1e-20), PRIOR_VARIANCE
    f_exact, variance_exact = _exact_gls(Y, S, V, R)

    est = estimate_window(Y, S, V, R)

    assert 1e7 < est.condition_number_raw < 1e9
    assert 1e7 < est.condition_number < 1e9
    assert np.isfinite(est.estimate).all() and np.isfinite(est.sigma).all()
    # Backward-stable SVD: forward error ~ eps cond(A) |f| ~ 1e-8 |f|.
    np.testing.assert_allclose(est.estimate, f_exact, rtol=0, atol=1e-6 * np.abs(f_exact).max())
    np.testing.assert_allclose(est.sigma ** 2, variance_exact, rtol=1e-6)
    naive, _ = gls_closed_form(Y, S, V, R)
    assert np.abs(naive - f_exact).max() > 1e-3 * np.abs(f_exact).max()  # the case is hard


def test_noise_models_follow_the_paper_scales():
    np.testing.assert_allclose(noise_variance('channel_scaled', 1e-3),
                               (1e-3 * PAPER_SCALES) ** 2, rtol=1e-15)
    np.testing.assert_allclose(noise_variance('scaled_identity', 1e-3), (1.5e-3) ** 2, rtol=1e-15)
    with pytest.raises(ValueError, match='v_model'):
        noise_variance('identity', 1e-3)
    with pytest.raises(ValueError, match='residual_noise_fraction'):
        noise_variance('channel_scaled', 0.0)


@pytest.mark.parametrize('v_model, sigma_c, observable', [
    ('channel_scaled', 1e-6, True),      # 1e-3 of the body_accel scale 1e-3 rad/s^2
    ('scaled_identity', 1.5e-3, False),  # 1e-3 of the velocity_rate scale 1.5 ft/s^2
])
def test_channel_scaling_lets_a_rad_per_s2_signature_count(v_model, sigma_c, observable):
    # Pitch gain loss seen only in body_accel, s = 1e-4 rad/s^2 per percent over 250 samples:
    # x = N (s / sigma_c)^2 F^2 and sigma = F / sqrt(1 + x).
    s = np.zeros((4, 4))
    s[2, 3] = 1e-4
    estimator = RecedingHorizonEstimator(EstimatorConfig(
        v_model=v_model, residual_noise_fraction=1e-3, **NO_MODEL_ERROR))
    updates = [estimator.add(k / 10, -s @ F_TRUE, s) for k in range(1, 251)]
    x = 250 * (1e-4 / sigma_c) ** 2 * F[3] ** 2
    assert updates[-1].sigma['pitch_sensor_gain'] == pytest.approx(F[3] / np.sqrt(1 + x),
                                                                   rel=1e-9)
    assert updates[-1].observable['pitch_sensor_gain'] is observable


def _feed(estimator, stamps, signature_of=lambda t: np.eye(4) * PAPER_SCALES[:, None]):
    """Feed samples with Y = -S f_true; returns the updates."""
    updates = []
    for t in stamps:
        s = signature_of(t)
        update = estimator.add(t, -s @ F_TRUE, s)
        if update is not None:
            updates.append(update)
    return updates


def test_receding_horizon_updates_when_full_then_every_period():
    estimator = RecedingHorizonEstimator(EstimatorConfig(**NO_MODEL_ERROR))
    updates = _feed(estimator, [k / 10 for k in range(1, 1001)])
    # The faults there from the start are alarmed by the filling window's first test.
    alarm, *updates = updates
    assert (alarm.kind, alarm.t, alarm.window, alarm.n_samples) == ('alarm', 5.0, (0.1, 5.0), 50)
    assert [u.t for u in updates] == pytest.approx([25.0 + 10 * i for i in range(8)])
    assert {u.kind for u in updates} == {'scheduled'}
    assert updates[0].window == pytest.approx((0.1, 25.0))
    assert updates[1].window == pytest.approx((10.1, 35.0))
    assert {u.n_samples for u in updates} == {250}
    for u in updates:
        assert list(u.estimate.values()) == pytest.approx(F_TRUE, rel=1e-7)


def test_update_period_of_one_sample_interval_updates_at_every_sample():
    # 0.2 + 0.1 > 0.3 in floating point: the schedule must not skip the 0.3 s sample.
    estimator = RecedingHorizonEstimator(EstimatorConfig(window_samples=2, update_period_s=0.1))
    updates = _feed(estimator, [k / 10 for k in range(1, 11)])
    assert [u.t for u in updates] == [k / 10 for k in range(2, 11)]


def test_receding_horizon_update_equals_the_batch_estimate_of_its_window():
    rng = np.random.default_rng(5)
    blocks = {k: rng.normal(size=(4, 4)) * PAPER_SCALES[:, None] for k in range(1, 31)}
    residuals = {k: rng.normal(size=4) * PAPER_SCALES for k in blocks}
    # Random residuals fit no constant fault vector: no change model for them here.
    config = EstimatorConfig(window_samples=20, update_period_s=1.0, change_detection=False)
    estimator = RecedingHorizonEstimator(config)
    updates = [u for k in blocks if (u := estimator.add(k / 10, residuals[k], blocks[k]))]
    assert [u.t for u in updates] == pytest.approx([2.0, 3.0])
    window = range(11, 31)
    # V with the model-error floor of this window's residuals, computed here.
    r = np.array([residuals[k] for k in window])
    V_c = (1e-5 * PAPER_SCALES) ** 2 + 20 * (np.array(config.model_error_fraction)
                                             * np.sqrt(np.mean(r ** 2, axis=0))) ** 2
    batch = estimate_window(r.ravel(), np.concatenate([blocks[k] for k in window]),
                            np.tile(V_c, 20), PRIOR_VARIANCE)
    assert batch.observable.all()   # nothing held: the update is this window's estimate
    assert list(updates[-1].estimate.values()) == pytest.approx(batch.estimate.tolist(), rel=1e-12)
    # The sigma is widened by the measured noise level: the whitened fit's chi^2 per dof.
    fit = (r.ravel() + np.concatenate([blocks[k] for k in window]) @ batch.estimate) / np.sqrt(
        np.tile(V_c, 20))
    noise_ratio = max(1.0, fit @ fit / (80 - 4))
    assert updates[-1].noise_ratio == pytest.approx(noise_ratio, rel=1e-9)
    assert list(updates[-1].sigma.values()) == pytest.approx(
        (batch.sigma * math.sqrt(noise_ratio)).tolist(), rel=1e-9)
    assert updates[-1].condition_number == pytest.approx(batch.condition_number, rel=1e-9)
    assert updates[-1].held_from == dict.fromkeys(updates[-1].estimate)


@pytest.mark.parametrize('last_missing, update_times', [
    (360, [25.0, 36.1, 45.0, 55.0]),   # 33.1 .. 36.0 s missing: the 35 s update at 36.1 s
    (470, [25.0, 47.1, 55.0]),         # 33.1 .. 47.0 s: 35 s and 45 s in one, at 47.1 s
])
def test_gap_widens_the_window_and_moves_only_the_update_it_covers(last_missing, update_times):
    # The late update's 250 samples reach back over the gap (to 8.2 s); the update after it
    # is back on the 10 s grid.
    stamps = [k / 10 for k in range(1, 601) if not 331 <= k <= last_missing]
    updates = [u for u in _feed(RecedingHorizonEstimator(EstimatorConfig(**NO_MODEL_ERROR)),
                                stamps) if u.kind == 'scheduled']
    assert [u.t for u in updates] == pytest.approx(update_times)
    assert updates[1].window == pytest.approx((8.2, update_times[1]))
    assert updates[1].n_samples == 250


def test_window_across_staging_stays_finite_and_drag_is_held_above_the_atmosphere():
    # Staging at 153.54 s: the signatures jump, and the drag signature is zero above the
    # atmosphere, so a window whose last recent_s (10 s) are in the second stage says nothing
    # of drag now: it holds the last estimate that saw it, flagged, its sigma grown by the
    # random walk (a window straddling staging still sees drag in its first-stage samples,
    # but drag may have changed unseen since).
    def signature_of(t):
        s = np.diag([0.5, 1e-3, 2e-4, 3e-4]) if t < 153.54 else np.diag([1.5, 0.0, 1e-4, 1e-4])
        s[0, 1] = 0.05 if t < 153.54 else 0.0   # drag decelerates too
        return s

    estimator = RecedingHorizonEstimator(EstimatorConfig(**NO_MODEL_ERROR))
    updates = _feed(estimator, [k / 10 for k in range(1, 3701)], signature_of)
    for u in updates:
        assert np.isfinite(list(u.estimate.values()) + list(u.sigma.values())).all()
        assert np.isfinite([u.condition_number, u.condition_number_raw]).all()
        if u.t - 10.0 < 153.54:   # the last 10 s reach into the first stage: drag seen now
            assert u.observable['drag_increase'] and u.held_from['drag_increase'] is None
            assert u.estimate['drag_increase'] == pytest.approx(4.0, rel=1e-6)
    last_seen = max((u for u in updates if u.t - 10.0 < 153.54), key=lambda u: u.t)
    assert last_seen.t == pytest.approx(155.0)
    second_stage = [u for u in updates if u.t > last_seen.t]
    assert len(second_stage) == 21
    for u in second_stage:
        assert u.observable['drag_increase'] is False
        assert u.held_from['drag_increase'] == last_seen.t
        assert u.estimate['drag_increase'] == last_seen.estimate['drag_increase']
        assert u.sigma['drag_increase'] == pytest.approx(math.sqrt(
            last_seen.sigma['drag_increase'] ** 2 + F[1] ** 2 * (u.t - last_seen.t) / 300.0),
            rel=1e-12)
        assert u.estimate['thrust_loss'] == pytest.approx(1.0, rel=1e-9)
        assert u.held_from['thrust_loss'] is None
        if u.window[0] > 153.54:   # no first-stage sample: the drag column is zero
            assert u.condition_number_raw == COND_SINGULAR


def _single_fault_feed(estimator, stamps, value_of, seen):
    """Samples whose only signature is drag's, 1e-3 per percent in velocity_rate while
    ``seen(t)`` (else zero), with Y = -S f, f = value_of(t); returns the updates."""
    updates = []
    for t in stamps:
        s = np.zeros((4, 4))
        s[0, 1] = 1e-3 if seen(t) else 0.0
        update = estimator.add(t, -s[:, 1] * value_of(t), s)
        if update is not None:
            updates.append(update)
    return updates


#: 10 samples per window, an update every 1 s, V = 1e-10 in velocity_rate: a window that
#: sees drag holds x = 10 (1e-3)^2 / 1e-10 F^2 ~ 1e6 of information (sigma / F 1e-3).
SMALL = dict(window_samples=10, update_period_s=1.0, residual_noise_fraction=1e-5 / 1.5,
             **NO_MODEL_ERROR)


def test_a_window_whose_signature_column_is_zero_holds_the_previous_estimate():
    # Drag seen until 5.0 s, then its column is zero: the 6 s update's window (5.1 .. 6.0)
    # is the first without it. Closed form of the held sigma: sigma_5^2 + F^2 (t - 5) / tau.
    estimator = RecedingHorizonEstimator(EstimatorConfig(**SMALL, hold_random_walk_s=50.0))
    updates = _single_fault_feed(estimator, [k / 10 for k in range(1, 121)],
                                 value_of=lambda t: 2.0, seen=lambda t: t <= 5.0 + 1e-9)
    by_t = {round(u.t, 6): u for u in updates}
    seen = by_t[5.0]
    x = 10 * 1e-6 / 1e-10 * F[1] ** 2
    assert seen.observable['drag_increase'] and seen.held_from['drag_increase'] is None
    assert seen.estimate['drag_increase'] == pytest.approx(2.0 * x / (1 + x), rel=1e-12)
    assert seen.sigma['drag_increase'] == pytest.approx(F[1] / math.sqrt(1 + x), rel=1e-9)
    for t in (6.0, 9.0, 12.0):
        u = by_t[t]
        assert u.observable['drag_increase'] is False
        assert u.held_from['drag_increase'] == 5.0
        assert u.estimate['drag_increase'] == seen.estimate['drag_increase']
        assert u.sigma['drag_increase'] == pytest.approx(math.sqrt(
            seen.sigma['drag_increase'] ** 2 + F[1] ** 2 * (t - 5.0) / 50.0), rel=1e-12)
        # The other faults were never observable: the prior, nothing held.
        assert u.estimate['thrust_loss'] == 0.0 and u.held_from['thrust_loss'] is None
        assert u.sigma['thrust_loss'] == pytest.approx(F[0], rel=1e-12)


def test_held_sigma_stays_with_an_infinite_random_walk_time():
    estimator = RecedingHorizonEstimator(EstimatorConfig(**SMALL, hold_random_walk_s=math.inf))
    updates = _single_fault_feed(estimator, [k / 10 for k in range(1, 121)],
                                 value_of=lambda t: 2.0, seen=lambda t: t <= 5.0 + 1e-9)
    assert updates[-1].held_from['drag_increase'] == 5.0
    assert updates[-1].sigma['drag_increase'] == updates[4].sigma['drag_increase']


def test_a_step_change_after_a_held_period_is_tracked_once_a_window_sees_it():
    # Drag 2 % seen until 5 s, unseen (held) 5 .. 9.5 s, in which it steps to 6 % (at 7 s);
    # seen again from 9.6 s. The 10 s window (9.1 .. 10.0) sees it in 4 of its samples,
    # the 11 s one in all: both report the new value, from their own data.
    estimator = RecedingHorizonEstimator(EstimatorConfig(**SMALL))
    updates = _single_fault_feed(
        estimator, [k / 10 for k in range(1, 151)],
        value_of=lambda t: 2.0 if t < 7.0 else 6.0,
        seen=lambda t: not 5.0 + 1e-9 < t <= 9.5 + 1e-9)
    by_t = {round(u.t, 6): u for u in updates}
    for t in (6.0, 7.0, 8.0, 9.0):
        assert by_t[t].held_from['drag_increase'] == 5.0
        assert by_t[t].estimate['drag_increase'] == by_t[5.0].estimate['drag_increase']
    for t in (10.0, 11.0, 12.0, 15.0):
        u = by_t[t]
        assert u.observable['drag_increase'] and u.held_from['drag_increase'] is None
        assert u.estimate['drag_increase'] == pytest.approx(6.0, rel=1e-5)


def test_window_noise_variance_is_noise_plus_n_times_the_relative_error_of_the_rms():
    r = np.array([[3.0, 0.0, 1.0, 0.0], [4.0, 0.0, -1.0, 2.0]])   # rms 3.54, 0, 1, 1.41
    noise = np.array([1e-4, 2e-4, 3e-4, 4e-4])
    V = window_noise_variance(r, noise, (0.1, 0.5, 0.0, 0.01))
    np.testing.assert_allclose(V, noise + 2 * np.array([0.1 ** 2 * 12.5, 0.0, 0.0,
                                                         0.01 ** 2 * 2.0]), rtol=1e-15)


def test_model_error_floor_sigma_covers_a_smooth_error_of_its_relative_size():
    # One fault in one channel; the residual carries a linearisation-like error that is
    # smooth and, worst case, parallel to the signature: e = c s with rms e = eps rms Y, so
    # the bias of f_hat is exactly -c. The white noise floor claims a sigma ~500 times too
    # small; the floor's sigma eps rms Y / rms s equals the bias (Cauchy-Schwarz bound):
    # the worst-case error is one sigma (plus the prior's pull, 0.2 % of it here).
    eps, f, N = 1e-3, 4.0, 250
    c = eps * f / (1.0 + eps)    # Y = -(f - c) s: rms e / rms Y = c / (f - c) = eps
    t = np.arange(1, N + 1) / 10.0
    s_t = 0.1 * (1.0 + 0.5 * np.sin(t / 5.0))     # smooth signature, ft/s^2 per percent
    signature = np.zeros((N, 4, 4))
    signature[:, 0, 1] = s_t
    residual = np.zeros((N, 4))
    residual[:, 0] = -f * s_t + c * s_t

    def run(model_error_fraction):
        est = RecedingHorizonEstimator(EstimatorConfig(model_error_fraction=model_error_fraction))
        return [u for k in range(N) if (u := est.add(t[k], residual[k], signature[k]))][-1]

    white = run((0.0, 0.0, 0.0, 0.0))
    floor = run((eps, 0.0, 0.0, 0.0))
    bias = white.estimate['drag_increase'] - f
    assert bias == pytest.approx(-c, rel=1e-3)
    assert abs(bias) > 100 * white.sigma["drag_increase"]   # the white V: overconfident
    # Closed form: V = sigma_n^2 + N (eps rms Y)^2, sigma^-2 = F^-2 + sum(s^2) / V.
    V = (1e-5 * 1.5) ** 2 + N * (eps * (f - c)) ** 2 * np.mean(s_t ** 2)
    sigma = 1.0 / np.sqrt(F[1] ** -2 + np.sum(s_t ** 2) / V)
    assert floor.sigma['drag_increase'] == pytest.approx(sigma, rel=1e-9)
    assert sigma == pytest.approx(c, rel=1e-3)     # eps rms Y / rms s: the bias itself
    assert abs(floor.estimate['drag_increase'] - f) <= 1.01 * floor.sigma['drag_increase']
    assert floor.observable['drag_increase']


def test_fault_below_the_model_error_floor_is_not_observable():
    # The same fault with a signature 1e-5 of a thrust signature in the same channel: the
    # window's residual is thrust's, its relative error floor (5e-5) swamps drag (x << 1).
    N = 250
    s = np.zeros((4, 4))
    s[0, 0], s[0, 1] = 0.5, 0.5e-5
    t = np.arange(1, N + 1) / 10.0
    est = RecedingHorizonEstimator(EstimatorConfig())
    for k in range(N):
        s_k = s * (1.0 + 0.5 * np.sin(t[k]))
        s_k[0, 1] = 0.5e-5 * np.cos(t[k])
        u = est.add(t[k], -s_k @ F_TRUE, s_k)
    assert u.observable['thrust_loss'] and u.estimate['thrust_loss'] == pytest.approx(1.0, abs=0.01)
    assert not u.observable['drag_increase']
    assert u.estimate['drag_increase'] == 0.0 and u.held_from['drag_increase'] is None
    # Without the floor the same window "observes" drag (over the whole window: its last
    # 10 s alone do not).
    est = RecedingHorizonEstimator(EstimatorConfig(**NO_MODEL_ERROR, recent_s=25.0))
    for k in range(N):
        s_k = s * (1.0 + 0.5 * np.sin(t[k]))
        s_k[0, 1] = 0.5e-5 * np.cos(t[k])
        u = est.add(t[k], -s_k @ F_TRUE, s_k)
    assert u.observable['drag_increase']


def test_curvature_removes_the_secant_bias_of_a_quadratic_residual():
    # One fault seen in one channel, r(f) = r + j f + h f^2 / 2 exactly (j the derivative
    # at 0, h the curvature): the signature a health monitor publishes is the forward
    # difference s = j + d h / 2 at the step d. Given h, Gauss-Newton finds the root of the
    # quadratic; without it the estimate is the secant's, -r / s.
    N, d, f_true = 250, 1.0, 4.0
    t = np.arange(1, N + 1) / 10.0
    j = PAPER_SCALES[0] * (1.0 + 0.5 * np.sin(t))
    h = 0.02 * PAPER_SCALES[0] * (1.0 + 0.5 * np.cos(t))
    r = -(j * f_true + 0.5 * h * f_true ** 2)
    # The linear model leaves a misfit a change model could take up: constant faults only.
    config = EstimatorConfig(**NO_MODEL_ERROR, fault_sigma_prior=(20.0, 1e3, 10.0, 0.71),
                             change_detection=False)
    curved, linear = RecedingHorizonEstimator(config), RecedingHorizonEstimator(config)
    for k in range(N):
        s = np.zeros((4, 4))
        s[0, 1] = j[k] + 0.5 * d * h[k]
        curvature = np.zeros((4, 4, 4))
        curvature[0, 1, 1] = h[k]
        u = curved.add(t[k], [r[k], 0.0, 0.0, 0.0], s, curvature, d)
        u_linear = linear.add(t[k], [r[k], 0.0, 0.0, 0.0], s)
    assert u.estimate['drag_increase'] == pytest.approx(f_true, rel=1e-9)
    s_all = j + 0.5 * d * h
    secant = -(s_all @ r) / (s_all @ s_all)
    assert u_linear.estimate['drag_increase'] == pytest.approx(secant, rel=1e-6)
    assert abs(secant - f_true) > 1e-3
    assert curved.last_system.about[1] == pytest.approx(f_true, rel=1e-6)


def test_a_curvature_needs_its_step():
    with pytest.raises(ValueError, match='signature step'):
        RecedingHorizonEstimator(EstimatorConfig()).add(
            0.1, np.zeros(4), np.zeros((4, 4)), np.zeros((4, 4, 4)))


def test_rejects_stamps_that_do_not_increase_and_non_finite_samples():
    estimator = RecedingHorizonEstimator(EstimatorConfig())
    estimator.add(1.0, np.zeros(4), np.zeros((4, 4)))
    with pytest.raises(ValueError, match='does not follow'):
        estimator.add(1.0, np.zeros(4), np.zeros((4, 4)))
    with pytest.raises(ValueError, match='non-finite'):
        estimator.add(1.1, [0.0, np.nan, 0.0, 0.0], np.zeros((4, 4)))


@pytest.mark.parametrize('field, value', [
    ('window_samples', 0), ('update_period_s', 0.0), ('fault_sigma_prior', (20.0, 3.16, 10.0)),
    ('fault_sigma_prior', (20.0, 0.0, 10.0, 0.71)), ('v_model', 'identity'),
    ('residual_noise_fraction', -1e-3), ('observability_ratio', 1.5),
    ('model_error_fraction', (1e-3, 2e-2, 1e-2)), ('model_error_fraction', (1e-3, -1.0, 0.0, 0.0)),
    ('hold_random_walk_s', 0.0),
])
def test_config_rejects_bad_settings(field, value):
    with pytest.raises(ValueError, match=field):
        EstimatorConfig(**{field: value})
