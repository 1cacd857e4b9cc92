"""Fault onsets inside a window: the change model f(t) = f_before + E delta for t >= tau,
the generalised likelihood ratio of a change over every tau of the window, the choice
between no change, a change in one fault, a change in all and a step of a sensor offset
in one residual channel (a change no fault explains), and the isolation decision.
ROS-free. Design, thresholds and measurements: docs/estimator.md.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import chi2

from central_ivhm.gls import WindowModel, WindowSystem
from central_ivhm.whitening import Whitening
from ivhm_common import bus


#: Relative ridge of the all-faults change solve (see scan_changes).
RIDGE = 1e-9
#: The time shapes of a change (change_weights): a step at the break, a ramp from the
#: break still rising at the window's end (a fault that develops, measured as its value
#: now), a ramp that rose from before the window and ended at the break, and a ramp
#: between two breaks inside the window. The scan profiles the first three over one
#: break; the last joins the breaks of the two ramps.
SHAPES: tuple[str, ...] = bus.CHANGE_SHAPES
SCANNED_SHAPES: tuple[str, ...] = SHAPES[:3]


def single_change_probability(false_alarm_per_flight: float, tests_per_flight: int,
                              onsets_per_window: int, n_faults: int) -> float:
    """alpha of one fault's change at one candidate onset in one test: the Bonferroni
    share of the flight's false-alarm budget."""
    return false_alarm_per_flight / (tests_per_flight * onsets_per_window * n_faults)


@dataclass(frozen=True)
class ChangeThresholds:
    """The decision thresholds of the change test (statistics in chi^2 units)."""

    single: float     # a change in one fault, over no change
    several: float    # a change in every fault, over the best single-fault change
    isolation: float  # the best single fault over another single fault
    #: and the share of the single-fault statistic the all-faults change must add: what
    #: the residual model's own error (a smoothed differentiator's lag on a ramp) can.
    several_share: float = 1e-3
    #: A step of a sensor offset in one residual channel, over no change (inf: offsets
    #: are not tested).
    offset: float = math.inf

    @staticmethod
    def design(false_alarm_per_flight: float, tests_per_flight: int, onsets_per_window: int,
               n_faults: int, misisolation: float, n_offsets: int = 0,
               offset_false_alarm_per_flight: float | None = None) -> ChangeThresholds:
        """Thresholds for at most ``false_alarm_per_flight`` changes accepted on a vehicle
        whose faults are constant (Bonferroni over the tests of a flight, the candidate
        onsets of a window and the hypotheses), at most ``misisolation`` probability
        that one fault is named when another explains the window as well, and at most
        ``offset_false_alarm_per_flight`` sensor-offset steps accepted on a vehicle the
        model explains (over the tests, the onsets and the ``n_offsets`` channels)."""
        per_test = false_alarm_per_flight / (tests_per_flight * onsets_per_window)
        offset = math.inf
        if n_offsets:
            offset = float(chi2.isf(single_change_probability(
                false_alarm_per_flight if offset_false_alarm_per_flight is None
                else offset_false_alarm_per_flight, tests_per_flight, onsets_per_window,
                n_offsets), 1))
        return ChangeThresholds(
            single=float(chi2.isf(single_change_probability(
                false_alarm_per_flight, tests_per_flight, onsets_per_window, n_faults), 1)),
            several=float(chi2.isf(per_test, n_faults - 1)),
            isolation=float(chi2.isf(misisolation / max(n_faults - 1, 1), 1)),
            offset=offset)


@dataclass(frozen=True)
class ChangeScan:
    """The GLR of a change at each candidate onset of one window, per hypothesis.

    Sample k of the window is the first after the change (k = 1 .. N - 1). ``statistic``
    holds, per hypothesis (:func:`hypotheses`), the chi^2 reduction over no change divided
    by the noise ratio, the noise level in units of the stated one (at least 1) that the
    best-fitting change model measures: one scale for every hypothesis, so that they
    compare as in an F-test."""

    reduction: np.ndarray       # (hypotheses, N) chi^2 reduction; 0 at k = 0
    noise_ratio: float
    chi2_no_change: float
    dof: int
    #: (N, faults) percent^2 at unit noise level: the posterior variance of a step of each
    #: fault alone from sample k on (inf where the samples after k do not see it).
    step_variance: np.ndarray
    #: (channels, N) chi^2 reduction of a step of a sensor offset in each residual channel
    #: with the faults constant; (0, N) when offsets are not scanned.
    offset_reduction: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def statistic(self) -> np.ndarray:
        return self.reduction / self.noise_ratio

    @property
    def offset_statistic(self) -> np.ndarray:
        return self.offset_reduction / self.noise_ratio

    def best(self, hypothesis: int) -> int:
        """The maximum-likelihood first sample after the change of a hypothesis."""
        return int(np.argmax(self.statistic[hypothesis]))


def onset_times(stamps: np.ndarray) -> np.ndarray:
    """tau of each candidate first sample k after a change: midway from sample k - 1 to k
    (NaN at k = 0, where no change is seen)."""
    return np.concatenate([[np.nan], 0.5 * (stamps[:-1] + stamps[1:])])


def change_weights(stamps: np.ndarray, first: int, shape: str,
                   end: int | None = None) -> np.ndarray:
    """w(t) of a change of ``shape`` whose break is before sample ``first``: 'step' 0
    before, 1 from the break; 'ramp' 0 at the break rising linearly to 1 at the window's
    last sample; 'ramp_end' rising linearly from 0 at the window's first sample to 1 at
    the break, then 1; 'ramp_between' 0 to the break, rising linearly to 1 at the second
    break (before sample ``end``), then 1."""
    if shape != 'ramp_between':
        return _coefficients(stamps, shape, first) @ _basis(stamps, first)
    tau = onset_times(stamps)
    return np.clip((stamps - tau[first]) / (tau[end] - tau[first]), 0.0, 1.0)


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
                 whitening: Whitening, n_channels: int, offsets: bool = False) -> ChangeScan:
    """The GLR of a change of each shape in each fault, and in all faults at once, at every
    sample of the window, against the no-change MAP ``estimate`` of ``system`` (linearised
    there). Rows: per shape of SHAPES, one per fault, then all faults. With ``offsets``,
    also that of a step of a constant offset in each residual channel, the faults
    constant (:func:`offset_columns`; only its change is new, the whitening's bias
    marginalisation absorbing an offset over the whole window).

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

    def moments(terms: np.ndarray, orders: int) -> np.ndarray:
        """Per k, the sums over the samples i >= k of s^p X_i (p < orders), then those
        over i < k: (2 orders, N, ...)."""
        weighted = powers.T[:orders].reshape((orders, N) + (1,) * (terms.ndim - 1)) * terms
        after = np.cumsum(weighted[:, ::-1], axis=1)[:, ::-1]
        return np.concatenate([after, after[:, :1] - after])

    # The terms of each sum the statistics need, per sample.
    Zt = np.transpose(Zs, (0, 2, 1))
    ge = moments((Zt @ e_b.reshape(*per_sample, 1))[:, :, 0], 2)              # (4, N, n)
    gj = moments(Zt @ J_b.reshape(*per_sample, n), 2)                         # (4, N, n, n)
    gg = moments(Zt @ Zs, 3)                                                  # (6, N, n, n)
    qz = moments(np.transpose(Q.reshape(*per_sample, -1), (0, 2, 1)) @ Zs, 2)  # (4, N, b, n)
    C = np.linalg.inv(J.T @ J + np.diag(1.0 / np.asarray(prior_variance, dtype=float)))
    chi2_0 = float(e @ e)
    dof = m - n
    # Per shape the weights' coefficients on each side of k (alpha, beta | gamma, eta), and
    # those of the weights squared (alpha^2, 2 alpha beta, beta^2 | gamma^2, ...).
    c = np.array([_coefficients(stamps, shape) for shape in SCANNED_SHAPES])  # (shapes, 4, N)
    square = np.stack([c[:, 0] ** 2, 2 * c[:, 0] * c[:, 1], c[:, 1] ** 2,
                       c[:, 2] ** 2, 2 * c[:, 2] * c[:, 3], c[:, 3] ** 2], axis=1)

    def weighted(coefficients: np.ndarray, sums: np.ndarray) -> np.ndarray:
        """Sum of w_i X_i per shape and k."""
        return np.einsum('sjk,jk...->sk...', coefficients, sums)

    ge_w, gj_w, qz_w = weighted(c, ge), weighted(c, gj), weighted(c, qz)
    gg_w = weighted(square, gg) - np.transpose(qz_w, (0, 1, 3, 2)) @ (
        (d * (2.0 - d))[:, None] * qz_w)
    schur = gg_w - gj_w @ C @ np.transpose(gj_w, (0, 1, 3, 2))           # (shapes, N, n, n)
    tiny = np.finfo(float).eps * np.maximum(
        np.abs(np.diagonal(gg_w, axis1=2, axis2=3)).max(axis=1), np.finfo(float).tiny)
    diagonal = np.diagonal(schur[:, 1:], axis1=2, axis2=3)                 # (shapes, N-1, n)
    floor = tiny[:, None, :]
    reduction = np.zeros((len(SCANNED_SHAPES), n + 1, N))
    reduction[:, :n, 1:] = np.transpose(np.where(
        diagonal > floor, ge_w[:, 1:] ** 2 / np.maximum(diagonal, floor), 0.0), (0, 2, 1))
    # All faults at once: u^T W^-1 u, scaled to unit diagonal so that faults of any units
    # solve alike; the ridge keeps onsets where W is singular (the window's edges) at no
    # reduction rather than an ill-posed one.
    scale = np.sqrt(np.maximum(diagonal, floor))
    normalised = schur[:, 1:] / scale[..., :, None] / scale[..., None, :]
    u = ge_w[:, 1:] / scale
    reduction[:, n, 1:] = np.sum(u * np.linalg.solve(
        normalised + RIDGE * np.eye(n), u[..., None])[..., 0], axis=2)
    reduction = np.clip(reduction.reshape(-1, N), 0.0, chi2_0)
    params = np.array([len(changed) for changed, _ in hypotheses(n)])[:, None]
    noise_ratio = noise_level((chi2_0 - reduction) / np.maximum(dof - params, 1))
    offset = np.zeros((0, N))
    if offsets:
        offset = _scan_offsets(whitening, e_b, J_b, C, n_channels, N, moments)
        offset = np.clip(offset, 0.0, chi2_0)
        noise_ratio = noise_level(np.concatenate([
            ((chi2_0 - reduction) / np.maximum(dof - params, 1)).ravel(),
            ((chi2_0 - offset) / max(dof - 1, 1)).ravel()]))
    step = np.full((N, n), np.inf)
    with np.errstate(divide='ignore'):
        step[1:] = np.where(diagonal[0] > floor[0], 1.0 / diagonal[0], np.inf)
    return ChangeScan(reduction, noise_ratio, chi2_0, dof, step, offset)


def offset_columns(n_samples: int, n_channels: int) -> np.ndarray:
    """(m, channels): a unit constant offset in each residual channel, rows sample-major."""
    return np.tile(np.eye(n_channels), (n_samples, 1))


def _scan_offsets(whitening: Whitening, e_b: np.ndarray, J_b: np.ndarray, C: np.ndarray,
                  n_channels: int, N: int, moments: Callable) -> np.ndarray:
    """(channels, N): the chi^2 reduction of a step of an offset in each channel from each
    sample on, the faults constant (their columns J_b and prior in C, as the scan's); the
    step column's sensor-noise whitening that of the whole-window offset cut at the step,
    its bias marginalisation exact."""
    Zo = whitening.unproject(whitening(offset_columns(N, n_channels))).reshape(
        N, n_channels, n_channels)                                  # (N, rows, offsets)
    Q, d = whitening.bias_basis, whitening.bias_shrink
    rows = (N, n_channels)
    ge = moments(np.einsum('kri,kr->ki', Zo, e_b.reshape(rows)), 1)[0]          # (N, c)
    gj = moments(np.einsum('kri,krj->kij', Zo, J_b.reshape(*rows, -1)), 1)[0]   # (N, c, n)
    gg = moments(np.einsum('kri,kri->ki', Zo, Zo), 1)[0]                        # (N, c)
    qz = moments(np.einsum('krb,kri->kbi', Q.reshape(*rows, -1), Zo), 1)[0]     # (N, b, c)
    W = (gg - np.einsum('b,kbi->ki', d * (2.0 - d), qz ** 2)
         - np.einsum('kij,jl,kil->ki', gj, C, gj))
    tiny = np.finfo(float).eps * np.maximum(np.abs(gg).max(axis=0), np.finfo(float).tiny)
    reduction = np.zeros((N, n_channels))
    reduction[1:] = np.where(W[1:] > tiny, ge[1:] ** 2 / np.maximum(W[1:], tiny), 0.0)
    return reduction.T


def noise_level(chi2_per_dof: np.ndarray) -> float:
    """The noise level, over the stated one, of the best of several fits of one window:
    at least 1 (a cautious noise model is not made bolder)."""
    return max(1.0, float(np.min(chi2_per_dof)))


@dataclass(frozen=True)
class Hypothesis:
    """A change to fit: the faults that changed, the shape, its break(s) (sample index)."""

    changed: tuple[int, ...]
    shape: str
    first: int
    end: int | None
    #: A step of a sensor offset in this residual channel (index) instead, the faults
    #: constant (``changed`` empty, ``shape`` 'step').
    offset: int | None = None


#: Break refinement: the steps (samples) of the neighbours tried, largest first.
REFINE_STEPS: tuple[int, ...] = (4, 2, 1)


def _refine(hypothesis: Hypothesis, fitted: dict, refit: Callable, n_samples: int) -> None:
    """Hill-climb the breaks of ``hypothesis`` over exact refits (added to ``fitted``)."""
    best = hypothesis
    for step in REFINE_STEPS:
        improved = True
        while improved:
            improved = False
            for first, end in ((best.first + d, best.end) for d in (-step, step)) if \
                    best.end is None else ((best.first + d, best.end + e) for d, e in
                                           ((-step, 0), (step, 0), (0, -step), (0, step))):
                if not (1 <= first < n_samples and (end is None or first < end < n_samples)):
                    continue
                h = replace(best, first=first, end=end)
                if h not in fitted:
                    fitted[h] = refit(h)
                if fitted[h][0] > fitted[best][0]:
                    best, improved = h, True


@dataclass(frozen=True)
class ChangeDecision:
    """The change a window's data accept: which faults changed, from which sample, and the
    faults an alarm may name (the ambiguity group, best first)."""

    changed: tuple[int, ...]     # fault indices whose change is fitted
    shape: str                   # one of SHAPES
    first: int                   # the first sample after the (first) break
    end: int | None              # 'ramp_between': the first sample after the second
    onset_s: float               # tau: between the last sample before and the first after
    onset_sigma_s: float
    statistic: float             # the accepted hypothesis's statistic (chi^2 units)
    isolation: tuple[int, ...]   # one fault, or those it cannot be told from; () for all
    end_s: float | None = None   # 'ramp_between': tau of the second break
    #: A sensor-offset step in this residual channel (index) is the accepted hypothesis
    #: (``changed`` empty): an unmodeled anomaly when ``anomaly``, else a window that
    #: cannot tell the offset from the best fault change, which names no fault.
    offset: int | None = None
    anomaly: bool = False

    def in_window(self, stamps: np.ndarray) -> Hypothesis | None:
        """This change as a hypothesis of a window of ``stamps`` (its breaks at the same
        times), None when a break is not inside it."""
        def sample(tau: float) -> int:
            return int(np.searchsorted(stamps, tau))
        first = sample(self.onset_s)
        end = None if self.end_s is None else sample(self.end_s)
        if not (1 <= first < len(stamps) and (end is None or first < end < len(stamps))):
            return None
        return Hypothesis(self.changed, self.shape, first, end, self.offset)


def hypotheses(n: int) -> tuple[tuple[tuple[int, ...], str], ...]:
    """The change hypotheses of a scan's rows, (changed faults, shape): per scanned shape,
    each fault alone, then all at once."""
    return tuple((changed, shape) for shape in SCANNED_SHAPES
                 for changed in tuple((f,) for f in range(n)) + (tuple(range(n)),))


def decide(scan: ChangeScan, thresholds: ChangeThresholds, stamps: np.ndarray,
           refit: Callable[[Hypothesis], tuple[float, float, float]],
           previous: Sequence[Hypothesis] = ()) -> ChangeDecision | None:
    """The hypothesis the window's data accept, None for no change.

    The scan, linearised where the no-change fit is, finds each hypothesis's break and
    whether any change is worth fitting (a ramp's start and a ramp's end that follows it
    make one more, a ramp between them); ``refit(hypothesis)`` then gives each
    hypothesis's exact chi^2 reduction (the change model fitted, which the no-change
    linearisation misjudges once a change is large), its chi^2 per degree of freedom and
    the z-score of the first changed fault's value after the change (of the offset, for
    an offset step; at unit noise level); the statistics are the reductions over the
    noise level of the best fit. A change in one fault (of its best shape) is accepted
    when the largest single-fault statistic passes ``thresholds.single``; a change in all
    faults instead when its statistic exceeds that by ``thresholds.several`` and by
    ``thresholds.several_share`` of it (the extra parameters must pay for themselves
    beyond what the model's own error could). A single-fault change names its fault
    alone unless another fault's change comes within ``thresholds.isolation`` of it,
    unless the best fault's fit finds it significantly off nominal after the change and
    the rival's fit does not find its own (a rival whose window is nearly all after the
    change, with the other fault explaining the rest, names nothing new).

    A sensor-offset step (scanned with ``offsets``) competes alike: it is an unmodeled
    anomaly when it passes ``thresholds.offset``, beats every single-fault change by
    ``thresholds.isolation`` and the all-faults change does not beat it by
    ``thresholds.several``; when it comes within those margins of the fault change that
    would be accepted (or passes its threshold without beating the faults), the window
    cannot tell a sensor offset from a fault: the offset step is fitted and no fault is
    named (nor an anomaly raised) until the shapes separate.

    ``previous``: hypotheses the last windows accepted, as candidates too (their breaks
    in this window's samples); the breaks of the best single-fault, all-faults and
    offset candidates are then refined by exact refits at neighbouring samples."""
    statistic, offsets = scan.statistic, scan.offset_statistic
    rows = hypotheses(len(statistic) // len(SCANNED_SHAPES) - 1)
    n = len(rows) // len(SCANNED_SHAPES) - 1
    if not (max(statistic[h].max() for h, (c, _) in enumerate(rows) if len(c) == 1)
            >= thresholds.single or (len(offsets) and offsets.max() >= thresholds.offset)):
        return None
    candidates = [Hypothesis(changed, shape, scan.best(h), None)
                  for h, (changed, shape) in enumerate(rows)]
    for changed in {c for c, _ in rows}:
        start = scan.best(rows.index((changed, 'ramp')))
        end = scan.best(rows.index((changed, 'ramp_end')))
        if start < end:
            candidates.append(Hypothesis(changed, 'ramp_between', start, end))
    candidates += [Hypothesis((), 'step', int(np.argmax(row)), None, channel)
                   for channel, row in enumerate(offsets)]
    candidates += [h for h in previous if h not in candidates]
    fitted = {h: refit(h) for h in candidates}

    def best_fit(changed: tuple[int, ...], offset: bool = False) -> Hypothesis:
        return max((h for h in fitted if h.changed == changed
                    and (h.offset is not None) == offset), key=lambda h: fitted[h][0])

    N = len(stamps)
    for changed in (max(((f,) for f in range(n)), key=lambda c: fitted[best_fit(c)][0]),
                    tuple(range(n))):
        best = best_fit(changed)
        # A ramp best fitted as still rising may have ended inside the window after the
        # break of the ramp_end profile (which rises from the window's first sample): its
        # end is tried at quarters of the rest of the window from the ramp's own break,
        # and the best of those refined as well.
        if best.shape == 'ramp':
            ends = [Hypothesis(changed, 'ramp_between', best.first, end) for end in
                    sorted({best.first + k * (N - best.first) // 4 for k in (1, 2, 3)})
                    if best.first < end < N]
            for h in ends:
                if h not in fitted:
                    fitted[h] = refit(h)
            if ends:
                _refine(max(ends, key=lambda h: fitted[h][0]), fitted, refit, N)
        _refine(best_fit(changed), fitted, refit, N)
    if len(offsets):
        _refine(best_fit((), offset=True), fitted, refit, N)
    candidates = list(fitted)
    reduction, chi2_per_dof, z_after = np.array([fitted[h] for h in candidates]).T
    level = noise_level(chi2_per_dof)
    exact, z_after = reduction / level, z_after / math.sqrt(level)

    def best_of(changed: tuple[int, ...]) -> int:
        return max((i for i, h in enumerate(candidates)
                    if h.changed == changed and h.offset is None), key=lambda i: exact[i])

    per_fault = [best_of((f,)) for f in range(n)]
    several = best_of(tuple(range(n)))
    single = exact[per_fault]
    best = int(np.argmax(single))
    offset_fits = [i for i, h in enumerate(candidates) if h.offset is not None]
    offset = max(offset_fits, key=lambda i: exact[i]) if offset_fits else None
    by_offset = -math.inf if offset is None else exact[offset]
    faults_pass = single[best] >= thresholds.single
    if not (faults_pass or by_offset >= thresholds.offset):
        return None
    gain = exact[several] - single[best]
    several_wins = (faults_pass and gain >= thresholds.several
                    and gain >= thresholds.several_share * single[best])
    # The offset has one parameter like a single fault's change: it must beat the best by
    # the isolation margin, and the all-faults change must not pay for its extra ones.
    offset_stands = (by_offset >= thresholds.offset
                     and by_offset - single[best] >= thresholds.isolation
                     and exact[several] - by_offset < thresholds.several)
    anomaly = False
    if offset_stands:
        chosen, isolation, anomaly = offset, (), True
    elif several_wins and exact[several] - by_offset >= thresholds.several:
        chosen, isolation = several, ()
    elif faults_pass and not several_wins and single[best] - by_offset >= thresholds.isolation:
        chosen = per_fault[best]
        # A rival counts unless the best fault is off nominal after the change while the
        # rival's own fault is not: then it only shifts the window's faults in time.
        best_stands = z_after[per_fault[best]] ** 2 >= thresholds.single
        rivals = [f for f in np.argsort(-single) if f != best
                  and single[best] - single[f] < thresholds.isolation
                  and (z_after[per_fault[f]] ** 2 >= thresholds.single or not best_stands)]
        isolation = (best, *map(int, rivals))
    else:
        # An offset step explains the window as well as the fault change would.
        chosen, isolation = offset, ()
    hypothesis = candidates[chosen]
    tau = onset_times(stamps)
    end_s = None if hypothesis.end is None else float(tau[hypothesis.end])
    # The profile likelihood's 1-sigma interval of the (first) break: the breaks within
    # one chi^2 unit of the best, among the exact refits of this hypothesis at other
    # breaks (the refinement's neighbours) and on the scan's profile of its shape.
    inside = [tau[h.first] for i, h in enumerate(candidates)
              if (h.changed, h.shape, h.end, h.offset) == (
                  hypothesis.changed, hypothesis.shape, hypothesis.end, hypothesis.offset)
              and exact[i] >= exact[chosen] - 1.0]
    scanned = 'ramp' if hypothesis.shape == 'ramp_between' else hypothesis.shape
    profile = (offsets[hypothesis.offset] if hypothesis.offset is not None
               else statistic[rows.index((hypothesis.changed, scanned))])
    inside += list(tau[np.flatnonzero(profile >= profile.max() - 1.0)])
    dt = float(np.median(np.diff(stamps)))
    sigma = max(0.5 * (max(inside) - min(inside)), dt / math.sqrt(12.0))
    return ChangeDecision(hypothesis.changed, hypothesis.shape, hypothesis.first,
                          hypothesis.end, float(tau[hypothesis.first]), float(sigma),
                          float(exact[chosen]), isolation, end_s, hypothesis.offset, anomaly)


def change_model(model: WindowModel, first: int, changed: tuple[int, ...],
                 shape: str = 'step', end: int | None = None) -> WindowModel:
    """The window's model with a change of ``shape`` in the ``changed`` faults from sample
    ``first`` on: parameters (f_before, delta), f(t) = f_before + E delta w(t)
    (:func:`change_weights`), f_after = f_before + E delta; second order like the model
    itself, the change columns whitened exactly (the model's own whitening)."""
    m, n = model.S.shape
    w = np.repeat(change_weights(model.stamps, first, shape, end), m // len(model.stamps))
    c = list(changed)
    # The raw columns of the changed faults: S's, then H's (fault, changed fault) pairs.
    raw = model.raw.reshape(m, n + n * n)
    columns = np.hstack([raw[:, c], raw[:, n:].reshape(m, n, n)[:, :, c].reshape(m, -1)])
    # The delta-delta term carries w^2: for a step the same columns.
    step = np.array_equal(w, w ** 2)
    weighted = columns * w[:, None]
    if not step:
        weighted = np.hstack([weighted, columns[:, len(c):] * (w ** 2)[:, None]])
    white = model.whitening(weighted)
    G = white[:, :len(c)]
    K = white[:, len(c):len(c) + n * len(c)].reshape(m, n, len(c))   # w f_before^T H E delta
    K2 = K if step else white[:, len(c) + n * len(c):].reshape(m, n, len(c))
    KE = K2[:, c, :]                                         # (m, changed, changed)
    H = np.concatenate([np.concatenate([model.H, K], axis=2),
                        np.concatenate([np.transpose(K, (0, 2, 1)), KE], axis=2)], axis=1)
    return WindowModel(model.stamps, model.Y, np.hstack([model.S, G]), H)


def after_change(changed: tuple[int, ...], n: int) -> np.ndarray:
    """T with f_after = T (f_before, delta): (n, n + len(changed))."""
    return np.hstack([np.eye(n), np.eye(n)[:, list(changed)]])


def offset_model(model: WindowModel, first: int, channel: int) -> WindowModel:
    """The window's model with a step of a sensor offset in residual channel ``channel``
    from sample ``first`` on, the faults constant: parameters (f, offset), the offset in
    the channel's residual unit, its column whitened exactly (the model's own whitening)."""
    m, n = model.S.shape
    channels = m // len(model.stamps)
    step = np.repeat(change_weights(model.stamps, first, 'step'), channels)
    G = model.whitening((offset_columns(len(model.stamps), channels)[:, channel] * step)[:, None])
    H = np.zeros((m, n + 1, n + 1))
    H[:, :n, :n] = model.H
    return WindowModel(model.stamps, model.Y, np.hstack([model.S, G]), H)
