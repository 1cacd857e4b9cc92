"""The unmodeled-anomaly decision: is a window's whitened fit residual explained by the
estimator's fault model and its noise model? A smooth residual significant both against the
stated noise and against the window's own noise level is an anomaly; once alarmed it is held
to the end of the flight. ROS-free. The test and its design: docs/estimator.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from scipy import special

from ivhm_common import bus

#: Legendre polynomials in time per channel (degrees 0 to SMOOTH_TERMS - 1): a 25 s
#: window's unexplained residual of a physical anomaly is a level, a drift, a step.
SMOOTH_TERMS = 4
#: The per-flight false-alarm probability of the anomaly alarm on a vehicle the model
#: explains, over the tests of a flight (the estimator's EstimatorConfig.tests_per_flight).
FALSE_ALARM_PER_FLIGHT = 1e-3
#: The share of the chi^2 a window's model explains that its own error may leave as a
#: smooth residual (docs/estimator.md: the change model's several_share, the same cause).
MODEL_ERROR_SHARE = 1e-3
#: ERROR instead of WARN when both tail probabilities are below the WARN threshold times
#: this factor.
ERROR_FACTOR = 1e-6
#: log10 of the tail probability is reported no lower than this: scipy's tails underflow
#: to 0 far out, and the value must stay finite for the records.
LOG10_P_FLOOR = -300.0


@dataclass(frozen=True)
class AnomalyTest:
    """The anomaly decision of one window."""

    level: str                   # OK, WARN or ERROR (bus.ALERT_LEVELS)
    channels: tuple[str, ...]    # residual channels not explained (empty when OK)
    smooth_chi2: float           # chi^2 of the smooth part, against the stated noise
    smooth_dof: int
    f_statistic: float           # smooth part per dof over the rest per dof
    log10_p: float               # log10 of the larger of the two tail probabilities


@lru_cache(maxsize=8)
def smooth_basis(n_samples: int, terms: int = SMOOTH_TERMS) -> np.ndarray:
    """(n_samples, terms): the Legendre polynomials of degree < ``terms`` at the samples
    (equally spaced over the window), orthonormal over them."""
    x = np.linspace(-1.0, 1.0, n_samples)
    basis, _ = np.linalg.qr(np.polynomial.legendre.legvander(x, terms - 1))
    basis.setflags(write=False)   # shared by every window of the size (cached)
    return basis


def _log_tail(smooth: float, rest: float, smooth_dof: int, rest_dof: int
              ) -> tuple[float, float]:
    """The F statistic of a smooth part ``smooth`` over a rest ``rest`` (sums of squares of
    unit-variance components), and ln of the larger of its chi^2 and F tail probabilities."""
    f_stat = (smooth / smooth_dof) / max(rest / rest_dof, np.finfo(float).tiny)
    # scipy.stats' chi2.logsf and f.logsf are the logs of these, at many times the cost.
    with np.errstate(divide='ignore'):
        return f_stat, max(float(np.log(special.chdtrc(smooth_dof, smooth))),
                           float(np.log(special.fdtrc(smooth_dof, rest_dof, f_stat))))


def judge_window(fit: np.ndarray, n_fitted: int = len(bus.FAULTS),
                channels: tuple[str, ...] = bus.RESIDUAL_CHANNELS,
                terms: int = SMOOTH_TERMS,
                false_alarm_per_flight: float = FALSE_ALARM_PER_FLIGHT, *,
                tests_per_flight: int, explained_chi2: float = 0.0) -> AnomalyTest:
    """The anomaly decision on one window's whitened fit residual ``fit`` (N * channels,
    sample-major) after ``n_fitted`` fitted parameters. A channel is named when its own
    pair of tests (``terms`` smooth dof) passes at the window's threshold shared by the
    channels; when the anomaly is spread over several channels that none passes alone,
    the one with the smallest tail probability is named. ``explained_chi2``: what the
    fitted model explained of the window (the chi^2 of its residual at no fault less that
    of ``fit``); MODEL_ERROR_SHARE of it is the residual model's own error (a smoothed
    differentiator's lag on a fault ramp) and is not counted in the smooth part."""
    c = len(channels)
    e = np.asarray(fit, dtype=float).reshape(-1, c)
    n = e.shape[0]
    if n <= terms + n_fitted:
        return AnomalyTest('OK', (), 0.0, 0, math.nan, 0.0)
    coefficients = smooth_basis(n, terms).T @ e              # (terms, channels)
    smooth_c = np.sum(coefficients ** 2, axis=0)
    rest_c = np.sum(e ** 2, axis=0) - smooth_c
    allowance = MODEL_ERROR_SHARE * max(explained_chi2, 0.0)
    smooth_c = smooth_c * max(0.0, 1.0 - allowance / max(smooth_c.sum(), np.finfo(float).tiny))
    smooth_dof, rest_dof = terms * c, n * c - terms * c - n_fitted
    smooth, rest = float(smooth_c.sum()), float(rest_c.sum())
    f_stat, log_p = _log_tail(smooth, rest, smooth_dof, rest_dof)
    log_alpha = math.log(false_alarm_per_flight / tests_per_flight)
    result = dict(smooth_chi2=smooth, smooth_dof=smooth_dof, f_statistic=f_stat,
                  log10_p=max(log_p / math.log(10.0), LOG10_P_FLOOR))
    if log_p >= log_alpha:
        return AnomalyTest('OK', (), **result)
    level = 'ERROR' if log_p < log_alpha + math.log(ERROR_FACTOR) else 'WARN'
    per_channel = [_log_tail(float(smooth_c[k]), float(rest_c[k]), terms, n - terms - 1)[1]
                   for k in range(c)]
    named = tuple(ch for ch, lp in zip(channels, per_channel) if lp < log_alpha - math.log(c))
    if not named:
        named = (channels[int(np.argmin(per_channel))],)
    return AnomalyTest(level, named, **result)


def judge_offset(statistic: float, channel: str, alpha: float) -> AnomalyTest:
    """The anomaly decision of a window whose accepted hypothesis is a step of a sensor
    offset in ``channel`` (change.decide), its chi^2 reduction ``statistic`` (1 dof)
    tested at ``alpha``: WARN, or ERROR below alpha x ERROR_FACTOR."""
    # chi^2(1) tail 2 Phi(-sqrt(x)), in logs so that it does not underflow.
    log_p = math.log(2.0) + float(special.log_ndtr(-math.sqrt(max(statistic, 0.0))))
    level = 'ERROR' if log_p < math.log(alpha * ERROR_FACTOR) else 'WARN'
    return AnomalyTest(level if log_p < math.log(alpha) else 'OK',
                       (channel,) if log_p < math.log(alpha) else (), statistic, 1, math.nan,
                       max(log_p / math.log(10.0), LOG10_P_FLOOR))


class AnomalyLatch:
    """Holds the first alarmed anomaly of a flight: every later window is at least WARN,
    naming the channels of the first alarm when it finds none itself."""

    def __init__(self):
        #: Window end (s) of the first anomaly alarm; None before one.
        self.since_s: float | None = None
        self._channels: tuple[str, ...] = ()

    def judge(self, t_s: float, window: AnomalyTest) -> AnomalyTest:
        """The decision at the update of ``t_s`` from its window's own ``window``."""
        if window.level != 'OK':
            if self.since_s is None:
                self.since_s, self._channels = t_s, window.channels
            return window
        if self.since_s is None:
            return window
        return replace(window, level='WARN', channels=self._channels)
