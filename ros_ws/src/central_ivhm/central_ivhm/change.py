"""Fault onsets inside a window: the change model f(t) = f_before + E delta for t >= tau,
the generalised likelihood ratio of a change over every tau of the window, the choice
between no change, a change in one fault and a change in all, and the isolation
decision. ROS-free. Design, thresholds and measurements: docs/estimator.md.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from central_ivhm.gls import WindowModel, WindowSystem
from central_ivhm.whitening import Whitening
from ivhm_common import bus


#: Relative ridge of the all-faults change solve (see scan_changes).
RIDGE = 1e-9
#: The time shapes of a change (change_weights): a step at the break, a ramp from the
#: break still rising at the window's end (a fault that develops, measured as its value
#: now), or a ramp that rose from before the window and ended at the break.
SHAPES: tuple[str, ...] = bus.CHANGE_SHAPES


@dataclass(frozen=True)
class ChangeThresholds:
    """The decision thresholds of the change test (statistics in chi^2 units)."""

    single: float     # a change in one fault, over no change
    several: float    # a change in every fault, over the best single-fault change
    isolation: float  # the best single fault over another single fault

    @staticmethod
    def design(false_alarm_per_flight: float, tests_per_flight: int, onsets_per_window: int,
               n_faults: int, misisolation: float) -> ChangeThresholds:
        """Thresholds for at most ``false_alarm_per_flight`` changes accepted on a vehicle
        whose faults are constant (Bonferroni over the tests of a flight, the candidate
        onsets of a window and the hypotheses) and at most ``misisolation`` probability
        that one fault is named when another explains the window as well."""
        per_test = false_alarm_per_flight / (tests_per_flight * onsets_per_window)
        return ChangeThresholds(
            single=float(chi2.isf(per_test / n_faults, 1)),
            several=float(chi2.isf(per_test, n_faults - 1)),
            isolation=float(chi2.isf(misisolation / max(n_faults - 1, 1), 1)))


@dataclass(frozen=True)
class ChangeScan:
    """The GLR of a change at each candidate onset of one window, per hypothesis.

    Sample k of the window is the first after the change (k = 1 .. N - 1). ``statistic``
    holds, per hypothesis (:func:`hypotheses`), the chi^2 reduction over no change divided
    by the noise ratio of the change model, the measured noise level in units of the
    stated one (at least 1)."""

    reduction: np.ndarray       # (hypotheses, N) chi^2 reduction; 0 at k = 0
    noise_ratio: np.ndarray     # (hypotheses, N) chi^2 / dof of the change model, >= 1
    chi2_no_change: float
    dof: int

    @property
    def statistic(self) -> np.ndarray:
        return self.reduction / self.noise_ratio

    def best(self, hypothesis: int) -> int:
        """The maximum-likelihood first sample after the change of a hypothesis."""
        return int(np.argmax(self.statistic[hypothesis]))


def _reverse_cumsum(x: np.ndarray) -> np.ndarray:
    return np.cumsum(x[::-1], axis=0)[::-1]


def onset_times(stamps: np.ndarray) -> np.ndarray:
    """tau of each candidate first sample k after a change: midway from sample k - 1 to k
    (NaN at k = 0, where no change is seen)."""
    return np.concatenate([[np.nan], 0.5 * (stamps[:-1] + stamps[1:])])


def change_weights(stamps: np.ndarray, first: int, shape: str) -> np.ndarray:
    """w(t) of a change of ``shape`` whose break is before sample ``first``: 'step' 0
    before, 1 from the break; 'ramp' 0 at the break rising linearly to 1 at the window's
    last sample; 'ramp_end' rising linearly from 0 at the window's first sample to 1 at
    the break, then 1."""
    return _coefficients(stamps, shape, first)[None, :] @ _basis(stamps, first)


def _basis(stamps: np.ndarray, first: int) -> np.ndarray:
    """The weights' basis per sample: [i >= k], [i >= k] s_i, [i < k], [i < k] s_i with
    s = t - t_end."""
    s = stamps - stamps[-1]
    after = np.arange(len(stamps)) >= first
    return np.array([after, after * s, ~after, ~after * s], dtype=float)


def _coefficients(stamps: np.ndarray, shape: str, first: int | slice = slice(None)
                  ) -> np.ndarray:
    """(alpha, beta, gamma, eta) of each candidate onset: w_i = alpha + beta s_i for i >= k,
    gamma + eta s_i for i < k (s = t - t_end)."""
    sigma = np.atleast_1d((onset_times(stamps) - stamps[-1])[first])
    one, zero = np.ones_like(sigma), np.zeros_like(sigma)
    with np.errstate(invalid='ignore', divide='ignore'):
        if shape == 'step':
            c = (one, zero, zero, zero)
        elif shape == 'ramp':
            c = (one, -1.0 / sigma, zero, zero)
        elif shape == 'ramp_end':
            s0 = stamps[0] - stamps[-1]
            c = (one, zero, -s0 / (sigma - s0), 1.0 / (sigma - s0))
        else:
            raise ValueError(f'shape must be one of {SHAPES}, not {shape!r}')
    return np.nan_to_num(np.array(c)).squeeze()


def scan_changes(system: WindowSystem, estimate: np.ndarray, prior_variance: np.ndarray,
                 whitening: Whitening, n_channels: int) -> ChangeScan:
    """The GLR of a change of each shape in each fault, and in all faults at once, at every
    sample of the window, against the no-change MAP ``estimate`` of ``system`` (linearised
    there). Rows: per shape of SHAPES, one per fault, then all faults.

    A change column is the window's Jacobian weighted by the change's w(t)
    (:func:`change_weights`). Its bias marginalisation is exact; its sensor-noise
    whitening is that of the full column weighted alike, which differs from whitening the
    weighted column only within the whitening filter's memory after the onset (the
    chosen hypothesis is then fitted exactly, :func:`change_model`). Each profile is
    computed for every onset at once with reverse cumulative sums over the samples of
    the moments (t - t_end)^p of the terms.
    """
    J = system.S
    m, n = J.shape
    stamps = system.stamps
    N = len(stamps)
    e = system.Y + J @ estimate              # the whitened fit residual
    Z = whitening.unproject(J)               # C^-1/2 J: the columns before the bias step
    e_b = whitening.project(e)
    J_b = whitening.project(J)
    Q, d = whitening.bias_basis, whitening.bias_shrink
    per_sample = (N, n_channels)
    Zs = Z.reshape(*per_sample, n)
    t = stamps - stamps[-1]
    powers = t[:, None] ** np.arange(3)                                           # (N, 3)

    def suffix_and_prefix(terms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per k, the sums over the samples i >= k and i < k of each moment's terms."""
        after = _reverse_cumsum(terms)
        return after, after[0] - after

    # Per moment p the terms s^p X of each sum the statistics need (per sample first).
    p2, p3 = powers[:, :2], powers
    ge = suffix_and_prefix(p2[:, :, None] * np.einsum('kcf,kc->kf', Zs,
                                                      e_b.reshape(per_sample))[:, None])
    gj = suffix_and_prefix(p2[:, :, None, None] * np.einsum(
        'kcf,kcg->kfg', Zs, J_b.reshape(*per_sample, n))[:, None])
    gg = suffix_and_prefix(p3[:, :, None, None] * np.einsum('kcf,kcg->kfg', Zs, Zs)[:, None])
    qz = suffix_and_prefix(p2[:, :, None, None] * np.einsum(
        'kcb,kcf->kbf', Q.reshape(*per_sample, -1), Zs)[:, None])
    C = np.linalg.inv(J.T @ J + np.diag(1.0 / np.asarray(prior_variance, dtype=float)))
    chi2_0 = float(e @ e)
    dof = m - n
    rows = []

    def linear(sums: tuple[np.ndarray, np.ndarray], c: np.ndarray) -> np.ndarray:
        """Sum of w_i X_i per k (w linear in s on each side of k)."""
        (after, before), shape = sums, (-1,) + (1,) * (sums[0].ndim - 2)
        return sum(c[j].reshape(shape) * part[:, p] for j, (part, p) in
                   enumerate(((after, 0), (after, 1), (before, 0), (before, 1))))

    for shape in SHAPES:
        c = _coefficients(stamps, shape)                                           # (4, N)
        ge_w, gj_w, qz_w = linear(ge, c), linear(gj, c), linear(qz, c)
        after, before = gg
        square = (c[0] ** 2, 2 * c[0] * c[1], c[1] ** 2, c[2] ** 2, 2 * c[2] * c[3], c[3] ** 2)
        gg_w = sum(w[:, None, None] * part[:, p] for w, (part, p) in zip(square, (
            (after, 0), (after, 1), (after, 2), (before, 0), (before, 1), (before, 2))))
        gg_w = gg_w - np.einsum('kbf,b,kbg->kfg', qz_w, d * (2.0 - d), qz_w)
        schur = gg_w - gj_w @ C @ np.transpose(gj_w, (0, 2, 1))                    # (N, n, n)
        tiny = np.finfo(float).eps * np.maximum(np.abs(np.einsum('kff->kf', gg_w)).max(axis=0),
                                                np.finfo(float).tiny)
        diagonal = np.einsum('kff->kf', schur[1:])
        reduction = np.zeros((n + 1, N))
        reduction[:n, 1:] = np.where(diagonal > tiny, ge_w[1:] ** 2
                                     / np.maximum(diagonal, tiny), 0.0).T
        # All faults at once: u^T W^-1 u, scaled to unit diagonal so that faults of any
        # units solve alike; the ridge keeps onsets where W is singular (the window's
        # edges) at no reduction rather than an ill-posed one.
        scale = np.sqrt(np.maximum(diagonal, tiny))
        normalised = schur[1:] / scale[:, :, None] / scale[:, None, :]
        u = ge_w[1:] / scale
        reduction[n, 1:] = np.einsum('kf,kf->k', u, np.linalg.solve(
            normalised + RIDGE * np.eye(n), u[:, :, None])[:, :, 0])
        rows.append(reduction)
    reduction = np.clip(np.concatenate(rows), 0.0, chi2_0)
    params = np.array([len(changed) for changed, _ in hypotheses(n)])[:, None]
    noise_ratio = np.maximum(1.0, (chi2_0 - reduction) / np.maximum(dof - params, 1))
    return ChangeScan(reduction, noise_ratio, chi2_0, dof)


@dataclass(frozen=True)
class ChangeDecision:
    """The change a window's data accept: which faults changed, from which sample, and the
    faults an alarm may name (the ambiguity group, best first)."""

    changed: tuple[int, ...]     # fault indices whose change is fitted
    shape: str                   # one of SHAPES
    first: int                   # the first sample after the change
    onset_s: float               # tau: between the last sample before and the first after
    onset_sigma_s: float
    statistic: float             # the accepted hypothesis's statistic (chi^2 units)
    isolation: tuple[int, ...]   # one fault, or those it cannot be told from; () for all


def hypotheses(n: int) -> tuple[tuple[tuple[int, ...], str], ...]:
    """The change hypotheses of a scan's rows, (changed faults, shape): per shape, each
    fault alone, then all at once."""
    return tuple((changed, shape) for shape in SHAPES
                 for changed in tuple((f,) for f in range(n)) + (tuple(range(n)),))


def decide(scan: ChangeScan, thresholds: ChangeThresholds, stamps: np.ndarray,
           refit: Callable[[tuple[int, ...], int, str], tuple[float, float]]
           ) -> ChangeDecision | None:
    """The hypothesis the window's data accept, None for no change.

    The scan, linearised where the no-change fit is, finds each hypothesis's onset and
    whether any change is worth fitting; ``refit(changed, first, shape)`` then gives each
    hypothesis's exact statistic at its onset (the change model fitted, which the
    no-change linearisation misjudges once a change is large) and the z-score of the
    first changed fault's value after the change. A change in one fault (of the better
    shape) is accepted when the largest single-fault statistic passes
    ``thresholds.single``; a change in all faults instead when its statistic exceeds that
    by ``thresholds.several`` (the extra parameters must pay for themselves). A
    single-fault change names its fault alone unless another fault's change comes within
    ``thresholds.isolation`` of it and that rival's own fit finds its fault significantly
    off nominal after the change (a rival whose window is nearly all after the change,
    with the other fault explaining the rest, names nothing new)."""
    statistic = scan.statistic
    candidates = hypotheses(len(scan.noise_ratio) // len(SHAPES) - 1)
    n = len(candidates) // len(SHAPES) - 1
    singles = [h for h, (changed, _) in enumerate(candidates) if len(changed) == 1]
    if not statistic[singles].max() >= thresholds.single:
        return None
    firsts = [scan.best(h) for h in range(len(candidates))]
    exact, z_after = np.array([refit(changed, first, shape)
                               for (changed, shape), first in zip(candidates, firsts)]).T
    # Per fault its better shape; the all-faults hypothesis of the better shape.
    per_fault = np.array([max((h for h in singles if candidates[h][0] == (f,)),
                              key=lambda h: exact[h]) for f in range(n)])
    several = max((h for h in range(len(candidates)) if len(candidates[h][0]) == n),
                  key=lambda h: exact[h])
    single = exact[per_fault]
    best = int(np.argmax(single))
    if not single[best] >= thresholds.single:
        return None
    if exact[several] - single[best] >= thresholds.several:
        hypothesis, isolation = several, ()
    else:
        hypothesis = int(per_fault[best])
        rivals = [f for f in np.argsort(-single) if f != best
                  and single[best] - single[f] < thresholds.isolation
                  and z_after[per_fault[f]] ** 2 >= thresholds.single]
        isolation = (best, *map(int, rivals))
    profile = statistic[hypothesis]
    first = firsts[hypothesis]
    # The profile likelihood's 1-sigma interval: the onsets within one chi^2 unit of the
    # best (k >= 1: the reduction at k = 0 is none).
    onsets = onset_times(stamps)[np.flatnonzero(profile >= profile[first] - 1.0)]
    dt = float(np.median(np.diff(stamps)))
    changed, shape = candidates[hypothesis]
    return ChangeDecision(changed, shape, first, float(onset_times(stamps)[first]),
                          float(max(0.5 * (onsets.max() - onsets.min()), dt / math.sqrt(12.0))),
                          float(exact[hypothesis]), isolation)


def change_model(model: WindowModel, first: int, changed: tuple[int, ...],
                 shape: str = 'step') -> WindowModel:
    """The window's model with a change of ``shape`` in the ``changed`` faults from sample
    ``first`` on: parameters (f_before, delta), f(t) = f_before + E delta w(t)
    (:func:`change_weights`), f_after = f_before + E delta; second order like the model
    itself, the change columns whitened exactly (the model's own whitening)."""
    m, n = model.S.shape
    w = np.repeat(change_weights(model.stamps, first, shape), m // len(model.stamps))
    white = model.whitening(model.raw * w[:, None])
    E = np.eye(n)[:, list(changed)]
    G = white[:, :n] @ E
    K = white[:, n:].reshape(m, n, n) @ E                   # (m, n, c): w f_before^T H E delta
    # The delta-delta term carries w^2: for a step the same columns.
    K2 = K if np.array_equal(w, w ** 2) else (
        model.whitening(model.raw[:, n:] * (w ** 2)[:, None]).reshape(m, n, n) @ E)
    KE = np.einsum('fc,mfd->mcd', E, K2)                     # (m, c, c)
    H = np.concatenate([np.concatenate([model.H, K], axis=2),
                        np.concatenate([np.transpose(K, (0, 2, 1)), KE], axis=2)], axis=1)
    return WindowModel(model.stamps, model.Y, np.hstack([model.S, G]), H)


def after_change(changed: tuple[int, ...], n: int) -> np.ndarray:
    """T with f_after = T (f_before, delta): (n, n + len(changed))."""
    return np.hstack([np.eye(n), np.eye(n)[:, list(changed)]])
