"""Whitening of a window's residual rows: the noise variance of each channel (the
paper's floor or the measured sensor-noise model with its lag correlations and
marginalised biases) and the model-error floor, and the operator V^-1/2. ROS-free.
Derivations: docs/estimator.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import cholesky_banded
from scipy.linalg.lapack import dtbtrs

from central_ivhm.noise_model import ResidualNoise
from ivhm_common import bus

V_MODELS: tuple[str, ...] = ('channel_scaled', 'scaled_identity')
#: Least power spectrum (relative to the variance) the truncated autocorrelation of a
#: channel's white part may imply: the measured lags' sampling error must not turn the
#: whitening overconfident at low frequency, where the fault signatures live.
SPECTRUM_FLOOR = 0.02
#: Step by which the correlations of a window's covariance are shrunk until it is positive
#: definite (_shrink_to_definite).
CORRELATION_SHRINK_STEP = 0.1


def noise_variance(v_model: str, residual_noise_fraction: float) -> np.ndarray:
    """Residual noise variance of each channel (residual unit^2, RESIDUAL_CHANNELS order)."""
    if not residual_noise_fraction > 0.0:
        raise ValueError(f'residual_noise_fraction must be > 0, not {residual_noise_fraction}')
    scale = np.array([bus.RESIDUAL_SCALE[c] for c in bus.RESIDUAL_CHANNELS])
    if v_model == 'channel_scaled':
        sigma = residual_noise_fraction * scale
    elif v_model == 'scaled_identity':
        sigma = np.full(len(scale), residual_noise_fraction * scale.max())
    else:
        raise ValueError(f'v_model must be one of {V_MODELS}, not {v_model!r}')
    return sigma ** 2


def window_noise_variance(residuals: np.ndarray, noise: np.ndarray,
                          model_error_fraction) -> np.ndarray:
    """The diagonal of V for one window, per channel (channels,): the noise variance plus
    the model-error floor N (eps_c rms_c)^2, rms_c the window's rms residual of channel c.

    residuals: (N, channels), the window's residual vectors; noise: (channels,) noise
    variances (``noise_variance``); model_error_fraction: eps_c per channel. The floor
    treats the window's linearisation error as one fully correlated draw (docs/estimator.md).
    """
    residuals = np.asarray(residuals, dtype=float)
    n = residuals.shape[0]
    rms = np.sqrt(np.mean(np.square(residuals), axis=0))
    return np.asarray(noise, dtype=float) + n * np.square(
        np.asarray(model_error_fraction, dtype=float) * rms)


@lru_cache(maxsize=8)
def stable_lags(noise: ResidualNoise) -> np.ndarray:
    """The model's lag correlations (on its time grid), shrunk where needed so that the
    spectral density matrix they imply with the lag-0 correlation of the same grid point
    keeps its least eigenvalue >= SPECTRUM_FLOOR at every frequency (computed once per
    model: every flight's estimator shares it)."""
    lags = noise.lag_correlation                                        # (g, lags, c, d)
    r0 = noise.cross_correlation                                        # (g, c, d)
    phases = np.exp(-1j * np.outer(np.linspace(0.0, math.pi, 129),
                                   np.arange(1, lags.shape[1] + 1)))
    off = np.einsum('wl,glcd->gwcd', phases, lags)
    least = np.linalg.eigvalsh(r0[:, None] + off + np.conj(np.swapaxes(off, 2, 3))
                               ).min(axis=(1, 2))
    r0_least = np.linalg.eigvalsh(r0).min(axis=1)
    # Eigenvalues are linear in the shrink factor at the worst frequency.
    shrink = np.where(least < SPECTRUM_FLOOR,
                      (r0_least - SPECTRUM_FLOOR) / (r0_least - least), 1.0)
    return lags * shrink[:, None, None, None]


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


def _solve_lower(factor: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """L^-1 columns, L lower triangular in band storage: LAPACK's triangular banded solve
    (a general banded solve would factor L again)."""
    columns = np.asarray(columns, dtype=float)
    white, info = dtbtrs(factor, columns.reshape(len(columns), -1), uplo='L')
    if info != 0:
        raise np.linalg.LinAlgError(f'singular whitening factor (LAPACK dtbtrs info {info})')
    return white.reshape(columns.shape)


@dataclass(frozen=True)
class Whitening:
    """The whitening of one window's stacked rows (sample by sample, a row per channel):
    x -> V^-1/2 x, V = C + U U^T. C is the banded sensor-noise covariance (``factor``, its
    lower banded Cholesky factor) or diagonal (``scale``, its square root); U U^T the
    marginalised biases, which leave V^-1/2 = (I - Q diag(d) Q^T) C^-1/2 with Q
    (``bias_basis``) orthonormal and d (``bias_shrink``) in [0, 1)."""

    factor: np.ndarray | None
    scale: np.ndarray | None
    bias_basis: np.ndarray     # (m, number of bias directions)
    bias_shrink: np.ndarray    # (number of bias directions,)

    def __call__(self, columns: np.ndarray) -> np.ndarray:
        """V^-1/2 columns, columns (m, k) or (m,) in residual units. C^-1/2 is lower
        triangular: rows above the first nonzero one stay zero, only those below are solved
        (a change column is zero before its onset)."""
        if self.factor is None:
            return self.project(columns / self.scale[:, None])
        nonzero = np.flatnonzero(np.any(columns.reshape(len(columns), -1), axis=1))
        first = int(nonzero[0]) if len(nonzero) else len(columns)
        white = np.zeros(columns.shape)
        white[first:] = _solve_lower(self.factor[:, first:], columns[first:])
        return self.project(white)

    def project(self, white: np.ndarray) -> np.ndarray:
        """(I - Q diag(d) Q^T) white: the bias marginalisation of C^-1/2-whitened rows."""
        Q = self.bias_basis
        return white - Q @ (self.bias_shrink * (white.T @ Q)).T

    def unproject(self, whitened: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`project`: C^-1/2-whitened rows from whitened ones."""
        Q, d = self.bias_basis, self.bias_shrink
        return whitened + Q @ (d / (1.0 - d) * (whitened.T @ Q)).T


def _noise_band(sigma: np.ndarray, cross: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """The sensor-noise covariance of a window's stacked rows in lower band storage
    (band[d, i] = C[i + d, i]), from the white sigma (N, channels), the correlation
    between channels at each sample and that at lags 1 .. (lags[k, l - 1, c, d]: channel
    c at sample k with channel d at sample k - l)."""
    n, channels = sigma.shape
    band = np.zeros((channels * (lags.shape[1] + 1), n * channels))
    for d in range(channels):   # one sample: channels c >= d
        band[:channels - d, d::channels] = (
            sigma[:, d, None] * sigma[:, d:] * cross[:, d:, d]).T
    for lag in range(1, lags.shape[1] + 1):
        terms = lags[lag:, lag - 1] * sigma[lag:, :, None] * sigma[:n - lag, None, :]
        for d in range(channels):
            row = channels * lag - d
            band[row:row + channels, d:(n - lag) * channels:channels] = terms[:, :, d].T
    return band


def whitened_window(residuals: np.ndarray, signatures: np.ndarray, stamps: np.ndarray,
                    noise: ResidualNoise | None, noise_scale: float,
                    noise_floor: np.ndarray, model_error: np.ndarray,
                    offsets: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, Whitening]:
    """One window whitened, (Y, S) stacked sample by sample with unit white noise (for
    :func:`estimate_window` with V = I), and the :class:`Whitening` that did it.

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
    Y, S = residuals.ravel(), signatures.reshape(residuals.size, -1)
    if noise is None:
        scale = np.tile(np.sqrt(np.asarray(noise_floor) + np.asarray(model_error)), n)
        whitening = Whitening(None, scale, np.zeros((len(Y), 0)), np.zeros(0))
        return Y / scale, S / scale[:, None], whitening
    sigma = noise.white_at(stamps) * noise_scale                 # (N, channels)
    cross = noise.cross_correlation_at(stamps)                   # (N, channels, channels)
    bias = noise.bias_at(stamps) * noise_scale                   # (sources, N, channels)
    if offsets is not None:
        sensed = np.moveaxis(offsets * np.asarray(noise.sensed_bias_sigma), 2, 0)
        bias = np.concatenate([bias, sensed * noise_scale])
    lags = noise.lag_correlation_at(stamps, stable_lags(noise))
    band = _noise_band(sigma, cross, lags[:, :n - 1])
    # Shrunk on the sensor noise alone, so that the bound (no model error) and the
    # estimate see the same correlations.
    band = _shrink_to_definite(band)
    band[0] += np.tile(model_error, n)
    factor = cholesky_banded(band, lower=True, check_finite=False)
    columns = np.column_stack([Y, S, bias.reshape(len(bias), -1).T])
    white = _solve_lower(factor, columns)
    # With C whitened, V = I + B B^T (B the whitened bias columns, B = Q diag(s) W^T):
    # V^-1/2 = I - Q diag(1 - 1 / sqrt(1 + s^2)) Q^T.
    data, B = white[:, :1 + S.shape[1]], white[:, 1 + S.shape[1]:]
    Q, s, _ = np.linalg.svd(B, full_matrices=False)
    whitening = Whitening(factor, None, Q, 1.0 - 1.0 / np.hypot(1.0, s))
    data = whitening.project(data)
    return data[:, 0], data[:, 1:], whitening


