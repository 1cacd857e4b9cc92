"""Central fault estimation: the receding-horizon GLS estimate, eq. (3.24)-(3.27). ROS-free.

One window of N samples: Y = S f + e, e ~ N(0, V), prior f ~ N(0, R), R = diag(F^2);
f_hat = -(R^-1 + S^T V^-1 S)^-1 S^T V^-1 Y, solved by an SVD of the whitened, prior-scaled
signatures; with the health monitors' curvatures the residual model is second order in
f, solved by Gauss-Newton iterations of that linear solve. V per channel: the sensor
noise (a measured model of the bus's sensor grade, :mod:`central_ivhm.noise_model`: a
coloured white part whitened by its Cholesky factor, sensor biases as nuisance
parameters; or the paper's noise floor on a noise-free bus) plus a model-error floor.
Per update: the estimate, its posterior sigma, observability, the carry-forward (hold) of
faults a window cannot see, the Cramer-Rao bound of the window from the sensor noise
alone, and the window's fit. Derivations and measurements: docs/estimator.md.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cholesky_banded, solve_banded

from central_ivhm.anomaly import FALSE_ALARM_PER_FLIGHT as ANOMALY_FALSE_ALARM_PER_FLIGHT
from central_ivhm.anomaly import AnomalyLatch, judge_window
from central_ivhm.noise_model import NOISE_FREE, ResidualNoise, load_noise_model
from ivhm_common import bus

N_CHANNELS = len(bus.RESIDUAL_CHANNELS)
N_FAULTS = len(bus.FAULTS)
#: Expected fault intensities F (percent), eq. (3.27): the prior sigma of each fault.
FAULT_SIGMA_PRIOR: tuple[float, ...] = (20.0, 3.16, 10.0, 0.71)
V_MODELS: tuple[str, ...] = ('channel_scaled', 'scaled_identity')
#: The relative error of the second-order residual model per channel (RESIDUAL_CHANNELS
#: order), measured on the paper flight (docs/estimator.md) and rounded up.
MODEL_ERROR_FRACTION: tuple[float, ...] = (5e-5, 5e-5, 3e-5, 2e-5)
#: Posterior / prior sigma above which a fault is not observable in a window.
OBSERVABILITY_RATIO = 0.2
#: Gauss-Newton iterations of the second-order window model: at most this many, until a
#: step moves no fault by more than GAUSS_NEWTON_TOLERANCE posterior sigmas.
GAUSS_NEWTON_MAX_ITERATIONS = 20
GAUSS_NEWTON_TOLERANCE = 1e-6
#: The condition number reported for a matrix that is singular to working precision:
#: 1 / machine epsilon, finite so that summaries stay valid JSON.
COND_SINGULAR = 1.0 / np.finfo(float).eps
#: Least power spectrum (relative to the variance) the truncated autocorrelation of a
#: channel's white part may imply: the measured lags' sampling error must not turn the
#: whitening overconfident at low frequency, where the fault signatures live.
SPECTRUM_FLOOR = 0.02
#: Step by which the correlations of a window's covariance are shrunk until it is positive
#: definite (_banded_cholesky).
CORRELATION_SHRINK_STEP = 0.1


def noise_variance(v_model: str, residual_noise_fraction: float) -> np.ndarray:
    """Residual noise variance of each channel (residual unit^2, RESIDUAL_CHANNELS order)."""
    if not residual_noise_fraction > 0.0:
        raise ValueError(f'residual_noise_fraction must be > 0, not {residual_noise_fraction}')
    scale = np.array([bus.RESIDUAL_SCALE[c] for c in bus.RESIDUAL_CHANNELS])
    if v_model == 'channel_scaled':
        sigma = residual_noise_fraction * scale
    elif v_model == 'scaled_identity':
        sigma = np.full(N_CHANNELS, residual_noise_fraction * scale.max())
    else:
        raise ValueError(f'v_model must be one of {V_MODELS}, not {v_model!r}')
    return sigma ** 2


def window_noise_variance(residuals: np.ndarray, noise: np.ndarray,
                          model_error_fraction) -> np.ndarray:
    """The diagonal of V for one window, per channel (N_CHANNELS,): the noise variance plus
    the model-error floor N (eps_c rms_c)^2, rms_c the window's rms residual of channel c.

    residuals: (N, N_CHANNELS), the window's residual vectors; noise: (N_CHANNELS,) noise
    variances (``noise_variance``); model_error_fraction: eps_c per channel. The floor
    treats the window's linearisation error as one fully correlated draw (docs/estimator.md).
    """
    residuals = np.asarray(residuals, dtype=float)
    n = residuals.shape[0]
    rms = np.sqrt(np.mean(np.square(residuals), axis=0))
    return np.asarray(noise, dtype=float) + n * np.square(
        np.asarray(model_error_fraction, dtype=float) * rms)


def _condition_number(singular_values: np.ndarray) -> float:
    """sigma_max / sigma_min from singular values in descending order; COND_SINGULAR for a
    matrix that is singular to working precision."""
    if singular_values[-1] <= singular_values[0] * np.finfo(float).eps:
        return COND_SINGULAR
    return float(singular_values[0] / singular_values[-1])


@dataclass(frozen=True)
class WindowEstimate:
    """The GLS estimate of one window (arrays in FAULTS order, percent)."""

    estimate: np.ndarray           # MAP estimate; the prior mean 0 where not observable
    map_estimate: np.ndarray       # MAP estimate of every fault, observable or not
    sigma: np.ndarray              # posterior 1-sigma
    covariance: np.ndarray         # posterior covariance P (percent^2)
    information_ratio: np.ndarray  # prior variance / posterior variance (>= 1)
    observable: np.ndarray         # bool: sigma <= observability_ratio * prior sigma
    condition_number: float        # cond(A), A = V^-1/2 S R^1/2
    condition_number_raw: float    # cond(S)


def estimate_window(Y: np.ndarray, S: np.ndarray, V: np.ndarray, R: np.ndarray,
                    observability_ratio: float = OBSERVABILITY_RATIO) -> WindowEstimate:
    """The MAP estimate of eq. (3.25) for one window.

    Y: stacked residuals (m,); S: signatures (m, n), residual unit per percent; V: noise
    variances (m,), the diagonal of V; R: prior variances (n,), percent^2, the diagonal of R.
    """
    Y, S, V, R = (np.asarray(x, dtype=float) for x in (Y, S, V, R))
    m, n = S.shape
    if Y.shape != (m,) or V.shape != (m,) or R.shape != (n,):
        raise ValueError(f'shapes do not fit: Y {Y.shape}, S {S.shape}, V {V.shape}, R {R.shape}')
    if not (np.isfinite(Y).all() and np.isfinite(S).all()):
        raise ValueError('non-finite residual or signature')
    if not (np.all(V > 0.0) and np.all(R > 0.0) and np.isfinite(V).all() and np.isfinite(R).all()):
        raise ValueError('variances must be finite and > 0')
    v_half, r_half = np.sqrt(V), np.sqrt(R)
    A = S / v_half[:, None] * r_half
    b = -Y / v_half
    if m < n:  # zero rows carry no information but give the SVD a square W
        A = np.vstack([A, np.zeros((n - m, n))])
        b = np.concatenate([b, np.zeros(n - m)])
    U, a, Wt = np.linalg.svd(A, full_matrices=False)
    h = np.hypot(1.0, a)  # sqrt(1 + a^2) without overflow
    g = Wt.T @ (a / h / h * (U.T @ b))
    W_post = Wt.T / h  # W_post W_post^T = (I + A^T A)^-1
    covariance = (r_half[:, None] * W_post) @ (W_post.T * r_half)
    sigma = r_half * np.sqrt(np.sum(W_post ** 2, axis=1))
    observable = sigma <= observability_ratio * r_half
    return WindowEstimate(
        estimate=np.where(observable, r_half * g, 0.0),
        map_estimate=r_half * g,
        sigma=sigma,
        covariance=covariance,
        information_ratio=(r_half / sigma) ** 2,
        observable=observable,
        condition_number=_condition_number(a),
        condition_number_raw=_condition_number(np.linalg.svd(S, compute_uv=False)),
    )


def _stable_lags(noise: ResidualNoise) -> np.ndarray:
    """The model's lag correlations, shrunk where needed so that the spectral density
    matrix they imply with the flight-mean lag-0 correlation keeps its least eigenvalue
    >= SPECTRUM_FLOOR at every frequency."""
    lags = noise.lag_correlation
    r0 = noise.cross_correlation.mean(axis=0)
    phases = np.exp(-1j * np.outer(np.linspace(0.0, math.pi, 129), np.arange(1, len(lags) + 1)))
    off = np.einsum('wl,lcd->wcd', phases, lags)
    least = np.linalg.eigvalsh(r0 + off + np.conj(np.transpose(off, (0, 2, 1)))).min()
    r0_least = np.linalg.eigvalsh(r0).min()
    if least < SPECTRUM_FLOOR:   # eigenvalues are linear in the shrink factor at the worst
        lags = lags * (r0_least - SPECTRUM_FLOOR) / (r0_least - least)
    return lags


def _shrink_to_definite(band: np.ndarray) -> np.ndarray:
    """A covariance in lower band storage with its off-diagonal bands shrunk towards none
    in steps of CORRELATION_SHRINK_STEP until it is positive definite: the measured
    correlations, each from its own sample, need not make one positive definite matrix."""
    for keep in np.arange(1.0, -CORRELATION_SHRINK_STEP / 2, -CORRELATION_SHRINK_STEP):
        shrunk = np.vstack([band[:1], keep * band[1:]])
        try:
            cholesky_banded(shrunk, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
        return shrunk
    raise np.linalg.LinAlgError('noise variances not positive')


def whitened_window(residuals: np.ndarray, signatures: np.ndarray, stamps: np.ndarray,
                    noise: ResidualNoise | None, noise_scale: float,
                    noise_floor: np.ndarray, model_error: np.ndarray,
                    offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One window whitened, (Y, S) stacked sample by sample with unit white noise: for
    :func:`estimate_window` with V = I.

    residuals (N, channels), signatures (N, channels, k) (any columns to whiten alike),
    stamps (N,) s. The covariance is the sensor noise plus ``model_error`` (channels,), a
    variance per sample: with ``noise`` None the diagonal ``noise_floor`` (channels,); else the
    measured white part (sigma at the stamps times ``noise_scale``, correlated between
    channels at one sample and over a few lags: a banded matrix, whitened by its banded
    Cholesky factor) plus the biases' responses U (one column per bias source, in sigmas),
    V = C + U U^T: a bias is a nuisance parameter with a unit prior, marginalised. The
    responses of the bus.SENSED_OFFSETS sensors' biases are ``offsets`` (N, channels,
    len(SENSED_OFFSETS), residual per unit offset) times the noise model's bias sigmas.
    """
    n = len(stamps)
    Y, S = residuals.ravel(), signatures.reshape(n * N_CHANNELS, -1)
    if noise is None:
        scale = np.tile(np.sqrt(np.asarray(noise_floor) + np.asarray(model_error)), n)
        return Y / scale, S / scale[:, None]
    sigma = noise.white_at(stamps) * noise_scale                 # (N, channels)
    cross = noise.cross_correlation_at(stamps)                   # (N, channels, channels)
    bias = noise.bias_at(stamps) * noise_scale                   # (sources, N, channels)
    if offsets is not None:
        sensed = np.moveaxis(offsets * np.asarray(noise.sensed_bias_sigma), 2, 0)
        bias = np.concatenate([bias, sensed * noise_scale])
    lags = _stable_lags(noise)[:n - 1]
    m = n * N_CHANNELS
    # Lower band storage of the covariance of Y: band[d, i] = C[i + d, i].
    band = np.zeros((N_CHANNELS * (len(lags) + 1), m))
    for c in range(N_CHANNELS):
        for e in range(c, N_CHANNELS):   # one sample: channels e >= c
            band[e - c, c::N_CHANNELS] = sigma[:, c] * sigma[:, e] * cross[:, e, c]
    for lag in range(1, len(lags) + 1):   # channel c at sample k + lag, d at sample k
        for c in range(N_CHANNELS):
            for d in range(N_CHANNELS):
                offset = N_CHANNELS * lag + c - d
                band[offset, d:(n - lag) * N_CHANNELS:N_CHANNELS] = (
                    lags[lag - 1, c, d] * sigma[lag:, c] * sigma[:n - lag, d])
    # Shrunk on the sensor noise alone, so that the bound (no model error) and the
    # estimate see the same correlations.
    band = _shrink_to_definite(band)
    band[0] += np.tile(model_error, n)
    factor = cholesky_banded(band, lower=True, check_finite=False)
    columns = np.column_stack([Y, S, bias.reshape(len(bias), -1).T])
    white = solve_banded((band.shape[0] - 1, 0), factor, columns, check_finite=False)
    # With C whitened, V = I + B B^T (B the whitened bias columns, B = Q diag(s) W^T):
    # V^-1/2 = I - Q diag(1 - 1 / sqrt(1 + s^2)) Q^T.
    data, B = white[:, :1 + S.shape[1]], white[:, 1 + S.shape[1]:]
    Q, s, _ = np.linalg.svd(B, full_matrices=False)
    data = data - Q @ ((1.0 - 1.0 / np.hypot(1.0, s))[:, None] * (Q.T @ data))
    return data[:, 0], data[:, 1:]


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the receding-horizon estimator (the central node's parameters)."""

    window_samples: int = 250          # N: 25 s at 0.1 s, as in the paper
    update_period_s: float = 10.0      # the paper's "staircase" step
    fault_sigma_prior: tuple[float, ...] = FAULT_SIGMA_PRIOR  # F, percent
    v_model: str = 'channel_scaled'
    residual_noise_fraction: float = 1e-5  # residual noise sigma / channel full scale
    #: Per channel (RESIDUAL_CHANNELS order): the relative linearisation error of the model,
    #: |r(f) - r(0) - S f| / |r(f) - r(0)|; the model-error floor of V (docs/estimator.md).
    model_error_fraction: tuple[float, ...] = MODEL_ERROR_FRACTION
    #: Posterior / prior sigma above which a fault is not observable in the window.
    observability_ratio: float = OBSERVABILITY_RATIO
    #: The sensor grade of the bus (a grade of the noise calibration, or NOISE_FREE for a
    #: noise-free bus: then V's noise part is the noise floor above) and the multiplier of
    #: its sigmas.
    noise_grade: str = NOISE_FREE
    noise_scale: float = 1.0
    #: A held (carried-forward) fault's variance grows by its prior variance F^2 in this time
    #: (s): a random walk of rate F^2 / hold_random_walk_s. math.inf: no growth.
    hold_random_walk_s: float = 300.0
    #: The unmodeled-anomaly test (central_ivhm.anomaly): its per-flight false-alarm
    #: probability, and whether an alarmed anomaly is held to the end of the flight.
    anomaly_false_alarm_per_flight: float = ANOMALY_FALSE_ALARM_PER_FLIGHT
    anomaly_hold: bool = True

    def __post_init__(self):
        if self.window_samples < 1:
            raise ValueError(f'window_samples must be >= 1, not {self.window_samples}')
        if not self.update_period_s > 0.0:
            raise ValueError(f'update_period_s must be > 0, not {self.update_period_s}')
        if len(self.fault_sigma_prior) != N_FAULTS or not all(
                math.isfinite(F) and F > 0.0 for F in self.fault_sigma_prior):
            raise ValueError(f'fault_sigma_prior must be {N_FAULTS} finite values > 0 (percent),'
                             f' not {self.fault_sigma_prior}')
        if not 0.0 < self.observability_ratio <= 1.0:
            raise ValueError(
                f'observability_ratio must be in (0, 1], not {self.observability_ratio}')
        if len(self.model_error_fraction) != N_CHANNELS or not all(
                math.isfinite(e) and e >= 0.0 for e in self.model_error_fraction):
            raise ValueError(f'model_error_fraction must be {N_CHANNELS} finite values >= 0,'
                             f' not {self.model_error_fraction}')
        if not self.hold_random_walk_s > 0.0:
            raise ValueError(f'hold_random_walk_s must be > 0, not {self.hold_random_walk_s}')
        if not 0.0 < self.anomaly_false_alarm_per_flight < 1.0:
            raise ValueError(f'anomaly_false_alarm_per_flight must be in (0, 1), not '
                             f'{self.anomaly_false_alarm_per_flight}')
        noise_variance(self.v_model, self.residual_noise_fraction)  # validates both
        if not (math.isfinite(self.noise_scale) and self.noise_scale > 0.0):
            raise ValueError(f'noise_scale must be finite and > 0, not {self.noise_scale}')
        load_noise_model(self.noise_grade)  # validates the grade


@dataclass(frozen=True)
class WindowSystem:
    """One window's linear system Y + S f = e (N_CHANNELS rows per sample, sample by
    sample): the window's model linearised about a fault vector (WindowModel.linearised)."""

    stamps: np.ndarray   # (N,) s, the samples' stamps
    Y: np.ndarray        # (N * N_CHANNELS,) stacked residuals
    S: np.ndarray        # (N * N_CHANNELS, N_FAULTS) signatures, residual unit per percent
    V: np.ndarray        # (N * N_CHANNELS,) noise variances, the diagonal of V
    about: np.ndarray    # (N_FAULTS,) percent, the fault vector it is linearised about

    def whitened(self, rows: np.ndarray | slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """A = V^-1/2 S and b = -V^-1/2 Y of the given rows: A f = b + unit white noise."""
        v_half = np.sqrt(self.V[rows])
        return self.S[rows] / v_half[:, None], -self.Y[rows] / v_half


@dataclass(frozen=True)
class WindowModel:
    """One window's whitened residual model, second order in the faults f (percent):
    y(f) = Y + S f + 1/2 f^T H f with unit white noise; S the signatures at f = 0."""

    stamps: np.ndarray   # (N,) s
    Y: np.ndarray        # (m,) the whitened residuals, m = N * N_CHANNELS
    S: np.ndarray        # (m, N_FAULTS)
    H: np.ndarray        # (m, N_FAULTS, N_FAULTS), symmetric in the faults

    def linearised(self, about: np.ndarray) -> WindowSystem:
        """The system y(f) ~ Y' + J f near f = ``about``: J = S + H about (the Jacobian there)."""
        about = np.asarray(about, dtype=float)
        bend = self.H @ about                                  # (m, N_FAULTS)
        jacobian = self.S + bend
        y = self.Y + self.S @ about + 0.5 * bend @ about
        return WindowSystem(self.stamps, y - jacobian @ about, jacobian, np.ones(len(y)),
                            about)


def estimate_model(model: WindowModel, R: np.ndarray,
                   observability_ratio: float = OBSERVABILITY_RATIO
                   ) -> tuple[WindowEstimate, WindowSystem]:
    """The MAP estimate of a second-order window model by Gauss-Newton (from f = 0), and
    the system of its last linearisation. Without curvature, one linear solve."""
    about = np.zeros(model.S.shape[1])
    curved = bool(model.H.any())
    for iteration in range(1, GAUSS_NEWTON_MAX_ITERATIONS + 1):
        system = model.linearised(about)
        result = estimate_window(system.Y, system.S, system.V, R, observability_ratio)
        step = result.map_estimate - about
        if (not curved or iteration == GAUSS_NEWTON_MAX_ITERATIONS
                or np.all(np.abs(step) <= GAUSS_NEWTON_TOLERANCE * result.sigma)):
            break
        about = result.map_estimate
    return result, system


@dataclass(frozen=True)
class Update:
    """One receding-horizon estimate (dicts keyed by fault name, percent)."""

    t: float                          # s, end of the window: stamp of its last sample
    window: tuple[float, float]       # s, stamps of the first and the last sample
    estimate: dict[str, float]
    sigma: dict[str, float]
    observable: dict[str, bool]
    condition_number: float           # cond(A), the whitened, prior-scaled signatures
    condition_number_raw: float       # cond(S)
    n_samples: int
    #: Per fault: None when the estimate and sigma come from this window's data; else the
    #: window end (s) of the update whose estimate is carried forward (``observable`` is
    #: then False and sigma is that update's, grown by the hold random walk). Missing key:
    #: None.
    held_from: dict[str, float | None] = field(default_factory=dict)
    #: Per fault: the Cramer-Rao bound (percent) of this window, the posterior sigma from
    #: the sensor noise alone (no model-error floor, no hold): what no estimator can beat.
    crlb: dict[str, float] = field(default_factory=dict)
    #: The window's whitened fit residual per degree of freedom, chi^2 / dof: about 1
    #: (below where the noise model is cautious) when the window saw one constant fault
    #: vector; far above when the faults changed within it (an onset, a ramp), where the
    #: estimate mixes before and after.
    fit_ratio: float = math.nan
    #: The unmodeled-anomaly decision on the window's fit residual (central_ivhm.anomaly):
    #: its level (OK, WARN, ERROR), the residual channels not explained, log10 of the
    #: window's tail probability, and the update time (s) of the flight's first anomaly
    #: alarm (held since; None: none so far).
    anomaly_level: str = 'OK'
    anomaly_channels: tuple[str, ...] = ()
    anomaly_log10_p: float = 0.0
    anomaly_since: float | None = None


class RecedingHorizonEstimator:
    """Fed one sample at a time; every ``update_period_s`` it estimates the faults from the
    ``window_samples`` most recent samples, and carries forward the last estimate of a fault
    the window cannot observe (docs/estimator.md: the schedule and the hold)."""

    def __init__(self, config: EstimatorConfig = EstimatorConfig()):
        self.config = config
        self._samples: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray,
                                   np.ndarray | None]] = deque(
            maxlen=config.window_samples)
        self._noise_floor = noise_variance(config.v_model, config.residual_noise_fraction)
        self._noise_model = load_noise_model(config.noise_grade)
        self._R = np.square(config.fault_sigma_prior)
        self._next_update_s: float | None = None
        #: Per fault index: (window end, estimate, sigma) of its last observable update.
        self._last_observed: dict[int, tuple[float, float, float]] = {}
        self._anomaly = AnomalyLatch()
        #: The last update's window model as its estimate linearised it (whitened).
        self.last_system: WindowSystem | None = None

    def add(self, stamp_s: float, residual, signature, curvature=None,
            signature_step_pct: float | None = None, offsets=None) -> Update | None:
        """Add the sample at ``stamp_s`` (s, increasing): residual r (4,), signature block
        s (4 x 4; rows RESIDUAL_CHANNELS, columns FAULTS), and optionally the curvature
        h (4 x 4 x 4: channel, fault, fault) of the health monitors' copies at
        ``signature_step_pct`` d (then the residual model is second order: with s the
        forward differences over the copies, r(f) = r + (s - d h_jj / 2) f + f^T h f / 2)
        and the offset sensitivities (4 x len(bus.SENSED_OFFSETS); without them a noise
        model's sensed biases are left out). Returns an Update when one is due."""
        r = np.asarray(residual, dtype=float).reshape(N_CHANNELS)
        s = np.asarray(signature, dtype=float).reshape(N_CHANNELS, N_FAULTS)
        h = np.zeros((N_CHANNELS, N_FAULTS, N_FAULTS))
        if curvature is not None:
            if signature_step_pct is None:
                raise ValueError('a curvature needs the signature step it was taken at')
            h = np.asarray(curvature, dtype=float).reshape(N_CHANNELS, N_FAULTS, N_FAULTS)
            s = s - 0.5 * signature_step_pct * np.diagonal(h, axis1=1, axis2=2)
        o = (None if offsets is None else
             np.asarray(offsets, dtype=float).reshape(N_CHANNELS, len(bus.SENSED_OFFSETS)))
        if not (math.isfinite(stamp_s) and np.isfinite(r).all() and np.isfinite(s).all()
                and np.isfinite(h).all() and (o is None or np.isfinite(o).all())):
            raise ValueError(f'non-finite sample at stamp {stamp_s}')
        if self._samples and stamp_s <= self._samples[-1][0]:
            raise ValueError(f'stamp {stamp_s} s does not follow {self._samples[-1][0]} s')
        self._samples.append((stamp_s, r, s, h, o))
        if len(self._samples) < self.config.window_samples:
            return None
        if self._next_update_s is None:
            self._next_update_s = stamp_s
        if stamp_s < self._next_update_s - bus.STAMP_TOLERANCE_S:
            return None
        period = self.config.update_period_s
        self._next_update_s += period * (
            math.floor((stamp_s - self._next_update_s + bus.STAMP_TOLERANCE_S) / period) + 1)
        return self._update()

    def window_model(self, model_error: bool = True) -> WindowModel:
        """The current window's residual model, whitened (unit white noise): the hook
        through which another estimator (:mod:`central_ivhm.persistent`) reuses the
        window's noise model. ``model_error`` False: the sensor noise alone (the bound)."""
        stamps = np.array([sample[0] for sample in self._samples])
        residuals = np.array([sample[1] for sample in self._samples])
        n = len(stamps)
        columns = np.concatenate([
            np.array([sample[2] for sample in self._samples]),
            np.array([sample[3] for sample in self._samples]).reshape(
                n, N_CHANNELS, N_FAULTS * N_FAULTS)], axis=2)
        floor = (window_noise_variance(residuals, 0.0, self.config.model_error_fraction)
                 if model_error else np.zeros(N_CHANNELS))
        offsets = [sample[4] for sample in self._samples]
        Y, K = whitened_window(residuals, columns, stamps, self._noise_model,
                               self.config.noise_scale, self._noise_floor, floor,
                               None if any(o is None for o in offsets) else np.array(offsets))
        return WindowModel(stamps, Y, K[:, :N_FAULTS],
                           K[:, N_FAULTS:].reshape(len(Y), N_FAULTS, N_FAULTS))

    def _update(self) -> Update:
        model = self.window_model()
        stamps = model.stamps.tolist()
        result, system = estimate_model(model, self._R, self.config.observability_ratio)
        self.last_system = system
        fit = system.Y + system.S @ result.map_estimate
        anomaly = judge_window(
            fit, false_alarm_per_flight=self.config.anomaly_false_alarm_per_flight)
        if self.config.anomaly_hold:
            anomaly = self._anomaly.judge(stamps[-1], anomaly)
        bound_system = self.window_model(model_error=False).linearised(system.about)
        bound = estimate_window(bound_system.Y, bound_system.S, bound_system.V, self._R,
                                self.config.observability_ratio)
        t = stamps[-1]
        estimate, sigma = result.estimate.tolist(), result.sigma.tolist()
        held_from: list[float | None] = [None] * N_FAULTS
        for j in range(N_FAULTS):
            if result.observable[j]:
                self._last_observed[j] = (t, estimate[j], sigma[j])
            elif j in self._last_observed:
                t_held, estimate[j], sigma_held = self._last_observed[j]
                held_from[j] = t_held
                sigma[j] = math.sqrt(sigma_held ** 2 + self._R[j] * (t - t_held)
                                     / self.config.hold_random_walk_s)
        return Update(
            t=t,
            window=(stamps[0], t),
            estimate=dict(zip(bus.FAULTS, estimate)),
            sigma=dict(zip(bus.FAULTS, sigma)),
            observable=dict(zip(bus.FAULTS, result.observable.tolist())),
            condition_number=result.condition_number,
            condition_number_raw=result.condition_number_raw,
            n_samples=len(stamps),
            held_from=dict(zip(bus.FAULTS, held_from)),
            crlb=dict(zip(bus.FAULTS, bound.sigma.tolist())),
            fit_ratio=float(fit @ fit) / max(len(fit) - N_FAULTS, 1),
            anomaly_level=anomaly.level,
            anomaly_channels=anomaly.channels,
            anomaly_log10_p=anomaly.log10_p,
            anomaly_since=self._anomaly.since_s,
        )
