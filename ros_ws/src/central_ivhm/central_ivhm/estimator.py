"""Central fault estimation: the receding-horizon GLS estimate, eq. (3.24)-(3.27). ROS-free.

Model of one window of N samples (paper 4.3): Y = S f + e, e ~ N(0, V), prior
f ~ N(0, R), R = diag(F^2). Y (4N) stacks the residual vectors r (channels in
``bus.RESIDUAL_CHANNELS`` order) sample by sample, S (4N x 4) the signature blocks (columns
in ``bus.FAULTS`` order, residual unit per percent). The MAP (GLS) estimate and its
posterior covariance, in percent and percent^2, are

    f_hat = -(R^-1 + S^T V^-1 S)^-1 S^T V^-1 Y,    P = (R^-1 + S^T V^-1 S)^-1,

with the minus sign because the residual of the fault-assuming model, Y + S f, vanishes at
the true fault.

Numerics: the channels differ by three orders of magnitude in their units and the paper's
raw S has cond 3.8e4, so S^T V^-1 S is never formed, let alone inverted. With the
whitened, prior-scaled A = V^-1/2 S R^1/2 and g = R^-1/2 f, the estimate is the
least-squares solution of [A; I] g = [-V^-1/2 Y; 0]. One thin SVD A = U diag(a) W^T solves
it in closed form: g = W diag(a / (1 + a^2)) U^T (-V^-1/2 Y) and
P = R^1/2 W diag(1 / (1 + a^2)) W^T R^1/2. Both filter factors are bounded (by 1/2 and 1),
so a direction the data do not see (a = 0) falls back to the prior, finite, never NaN/Inf.
Reported: cond(A), the matrix the solve sees, and cond(S), the paper's raw figure.

Noise model V, diagonal and the same for every sample of the window (``v_model``):

- ``'channel_scaled'`` (default): sigma_c = residual_noise_fraction * bus.RESIDUAL_SCALE[c]
  (the paper's Fig. 3 full scales). Each channel's information then counts in proportion
  to its paper scale, instead of the ft/s^2 channel outweighing the rad/s and rad/s^2
  channels by about six orders of magnitude (three in units, squared).
- ``'scaled_identity'``: the paper's own choice, one sigma for every channel:
  residual_noise_fraction times the largest scale (velocity_rate), so that both models
  agree on the dominant channel. Kept as the baseline.

The paper's data are noise-free; its "noise" is the linearisation error of S, so V is a
tuning parameter (paper 4.3). For a fault seen in one channel with signature s (per
percent), a window holds the information x = N (s / sigma_c)^2 F^2: the prior shrinks the
estimate by the fraction 1 / (1 + x), and the fault is observable (ratio 0.5) when x >= 3.
The default fraction 1e-5 was chosen on the noise-free paper
flight (see the README's estimate table): with 1e-3 the prior visibly shrinks the gimbal
estimate in the quiet second stage (the gimbal barely moves, its signature is ~1e-8 rad/s
per percent); with 1e-5 thrust, gimbal and pitch are estimated within 1 % through both
stages until the gimbal falls idle after the guidance's terminal freeze, while drag (its
signature decays with the density above ~250 kft) is flagged not observable. With N = 250
and this fraction, drag seen in velocity_rate is shrunk by less than 5 % while its
signature exceeds 1.3e-6 ft/s^2 per percent.

Observability: per fault the information ratio is prior variance / posterior variance. A
fault whose posterior sigma exceeds ``observability_ratio`` times its prior sigma is not
observable in the window: its published estimate is the prior mean 0 and its sigma the
posterior one (close to the prior), and it is flagged ``observable = False``.

Receding horizon: the window is the N most recent samples, whatever their stamps. A gap
(samples that never arrived) does not shrink the window: it spans more time, with fewer
samples per second of that span, and ``Update.window`` reports the actual first and last
stamps. The first update is at the sample that fills the window, the next ones every
``update_period_s`` of stamps on the grid of the first one; a gap across a grid time moves
that update to the first sample after it.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ascent_sim import bus

N_CHANNELS = len(bus.RESIDUAL_CHANNELS)
N_FAULTS = len(bus.FAULTS)
#: Expected fault intensities F (percent), eq. (3.27): the prior sigma of each fault.
FAULT_SIGMA_PRIOR: tuple[float, ...] = (20.0, 3.16, 10.0, 0.71)
V_MODELS: tuple[str, ...] = ('channel_scaled', 'scaled_identity')
#: The condition number reported for a matrix that is singular to working precision:
#: 1 / machine epsilon, finite so that summaries stay valid JSON.
COND_SINGULAR = 1.0 / np.finfo(float).eps
#: Stamps this close (s) count as equal on the update grid, which float sums of periods
#: can miss by rounding (0.2 + 0.1 > 0.3).
_STAMP_TOLERANCE_S = 1e-6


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
    sigma: np.ndarray              # posterior 1-sigma
    covariance: np.ndarray         # posterior covariance P (percent^2)
    information_ratio: np.ndarray  # prior variance / posterior variance (>= 1)
    observable: np.ndarray         # bool: sigma <= observability_ratio * prior sigma
    condition_number: float        # cond(A), A = V^-1/2 S R^1/2
    condition_number_raw: float    # cond(S)


def estimate_window(Y: np.ndarray, S: np.ndarray, V: np.ndarray, R: np.ndarray,
                    observability_ratio: float = 0.5) -> WindowEstimate:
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
        sigma=sigma,
        covariance=covariance,
        information_ratio=(r_half / sigma) ** 2,
        observable=observable,
        condition_number=_condition_number(a),
        condition_number_raw=_condition_number(np.linalg.svd(S, compute_uv=False)),
    )


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the receding-horizon estimator (the central node's parameters)."""

    window_samples: int = 250          # N: 25 s at 0.1 s, as in the paper
    update_period_s: float = 10.0      # the paper's "staircase" step
    fault_sigma_prior: tuple[float, ...] = FAULT_SIGMA_PRIOR  # F, percent
    v_model: str = 'channel_scaled'
    residual_noise_fraction: float = 1e-5  # residual noise sigma / channel full scale
    observability_ratio: float = 0.5   # posterior / prior sigma above which: not observable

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
        noise_variance(self.v_model, self.residual_noise_fraction)  # validates both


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


class RecedingHorizonEstimator:
    """Fed one sample at a time; every ``update_period_s`` it estimates the faults from the
    ``window_samples`` most recent samples (see the module docstring for the schedule)."""

    def __init__(self, config: EstimatorConfig = EstimatorConfig()):
        self.config = config
        self._samples: deque[tuple[float, np.ndarray, np.ndarray]] = deque(
            maxlen=config.window_samples)
        self._V = np.tile(noise_variance(config.v_model, config.residual_noise_fraction),
                          config.window_samples)
        self._R = np.square(config.fault_sigma_prior)
        self._next_update_s: float | None = None

    def add(self, stamp_s: float, residual, signature) -> Update | None:
        """Add the sample at ``stamp_s`` (s, increasing): residual r (4,), signature block
        s (4 x 4; rows RESIDUAL_CHANNELS, columns FAULTS). Returns an Update when one is due."""
        r = np.asarray(residual, dtype=float).reshape(N_CHANNELS)
        s = np.asarray(signature, dtype=float).reshape(N_CHANNELS, N_FAULTS)
        if not (math.isfinite(stamp_s) and np.isfinite(r).all() and np.isfinite(s).all()):
            raise ValueError(f'non-finite sample at stamp {stamp_s}')
        if self._samples and stamp_s <= self._samples[-1][0]:
            raise ValueError(f'stamp {stamp_s} s does not follow {self._samples[-1][0]} s')
        self._samples.append((stamp_s, r, s))
        if len(self._samples) < self.config.window_samples:
            return None
        if self._next_update_s is None:
            self._next_update_s = stamp_s
        if stamp_s < self._next_update_s - _STAMP_TOLERANCE_S:
            return None
        period = self.config.update_period_s
        self._next_update_s += period * (
            math.floor((stamp_s - self._next_update_s + _STAMP_TOLERANCE_S) / period) + 1)
        return self._update()

    def _update(self) -> Update:
        stamps = [sample[0] for sample in self._samples]
        result = estimate_window(
            np.concatenate([sample[1] for sample in self._samples]),
            np.concatenate([sample[2] for sample in self._samples]),
            self._V, self._R, self.config.observability_ratio)
        return Update(
            t=stamps[-1],
            window=(stamps[0], stamps[-1]),
            estimate=dict(zip(bus.FAULTS, result.estimate.tolist())),
            sigma=dict(zip(bus.FAULTS, result.sigma.tolist())),
            observable=dict(zip(bus.FAULTS, result.observable.tolist())),
            condition_number=result.condition_number,
            condition_number_raw=result.condition_number_raw,
            n_samples=len(stamps),
        )
