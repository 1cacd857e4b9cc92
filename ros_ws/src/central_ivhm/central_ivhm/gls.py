"""The generalised least squares of one window, eq. (3.24)-(3.27): the MAP estimate of a
linear window system with a Gaussian prior, and the Gauss-Newton solution of a window
model second order in its parameters. ROS-free. Derivations: docs/estimator.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from central_ivhm.whitening import Whitening

#: Posterior / prior sigma above which a fault is not observable in a window.
OBSERVABILITY_RATIO = 0.2
#: Gauss-Newton iterations of the second-order window model: at most this many, until a
#: step moves no parameter by more than GAUSS_NEWTON_TOLERANCE posterior sigmas.
GAUSS_NEWTON_MAX_ITERATIONS = 20
GAUSS_NEWTON_TOLERANCE = 1e-6
#: The condition number reported for a matrix that is singular to working precision:
#: 1 / machine epsilon, finite so that summaries stay valid JSON.
COND_SINGULAR = 1.0 / np.finfo(float).eps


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
                    observability_ratio: float = OBSERVABILITY_RATIO,
                    raw_condition: bool = True) -> WindowEstimate:
    """The MAP estimate of eq. (3.25) for one window.

    Y: stacked residuals (m,); S: signatures (m, n), residual unit per percent; V: noise
    variances (m,), the diagonal of V; R: prior variances (n,), percent^2, the diagonal of R.
    ``raw_condition`` False: cond(S) is not computed (NaN).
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
        condition_number_raw=(_condition_number(np.linalg.svd(S, compute_uv=False))
                              if raw_condition else math.nan),
    )


@dataclass(frozen=True)
class WindowSystem:
    """One window's linear system Y + S f = e (the residual channels of each sample, sample
    by sample; f the faults, or the parameters of a change model, percent): the window's
    model linearised about a parameter vector (WindowModel.linearised)."""

    stamps: np.ndarray   # (N,) s, the samples' stamps
    Y: np.ndarray        # (m,) stacked residuals
    S: np.ndarray        # (m, n) signatures, residual unit per percent
    V: np.ndarray        # (m,) noise variances, the diagonal of V
    about: np.ndarray    # (n,) percent, the parameter vector it is linearised about

    def whitened(self, rows: np.ndarray | slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """A = V^-1/2 S and b = -V^-1/2 Y of the given rows: A f = b + unit white noise."""
        v_half = np.sqrt(self.V[rows])
        return self.S[rows] / v_half[:, None], -self.Y[rows] / v_half


@dataclass(frozen=True)
class WindowModel:
    """One window's whitened residual model, second order in its parameters f (the
    faults, or those of a change model; percent): y(f) = Y + S f + 1/2 f^T H f with unit
    white noise; S the signatures at f = 0."""

    stamps: np.ndarray   # (N,) s
    Y: np.ndarray        # (m,) the whitened residuals, m = N * channels
    S: np.ndarray        # (m, n)
    H: np.ndarray        # (m, n, n), symmetric in the parameters
    #: The whitening that made Y, S and H, and the raw (not whitened) columns of S and H
    #: flattened, (m, n + n * n): what another model of the same window (a change inside
    #: it) is whitened from. None for a model built otherwise.
    whitening: Whitening | None = None
    raw: np.ndarray | None = None

    def linearised(self, about: np.ndarray) -> WindowSystem:
        """The system y(f) ~ Y' + J f near f = ``about``: J = S + H about (the Jacobian there)."""
        about = np.asarray(about, dtype=float)
        bend = self.H @ about                                  # (m, n)
        jacobian = self.S + bend
        y = self.Y + self.S @ about + 0.5 * bend @ about
        return WindowSystem(self.stamps, y - jacobian @ about, jacobian, np.ones(len(y)),
                            about)


def estimate_model(model: WindowModel, R: np.ndarray,
                   observability_ratio: float = OBSERVABILITY_RATIO,
                   start: np.ndarray | None = None, raw_condition: bool = True,
                   condition: bool = True) -> tuple[WindowEstimate, WindowSystem]:
    """The MAP estimate of a second-order window model by Gauss-Newton (from ``start``,
    default f = 0), and the system of its last linearisation. Without curvature, one
    linear solve. ``raw_condition`` as for :func:`estimate_window`.

    The iterations solve the normal equations, which the prior keeps well conditioned;
    with ``condition`` the estimate is then computed by :func:`estimate_window` (its
    condition numbers too) where they stopped, else it is their last solution (the
    condition numbers NaN)."""
    R = np.asarray(R, dtype=float)
    about = np.zeros(model.S.shape[1]) if start is None else np.asarray(start, dtype=float)
    curved = bool(model.H.any())
    system = model.linearised(about)
    if curved or not condition:
        inverse_prior = np.diag(1.0 / R)
        for iteration in range(1, GAUSS_NEWTON_MAX_ITERATIONS + 1):
            covariance = np.linalg.inv(system.S.T @ system.S + inverse_prior)
            solution = -covariance @ (system.S.T @ system.Y)
            sigma = np.sqrt(np.diag(covariance))
            if (not curved or iteration == GAUSS_NEWTON_MAX_ITERATIONS
                    or np.all(np.abs(solution - about) <= GAUSS_NEWTON_TOLERANCE * sigma)):
                break
            about = solution
            system = model.linearised(about)
    if condition:
        return (estimate_window(system.Y, system.S, system.V, R, observability_ratio,
                                raw_condition), system)
    observable = sigma <= observability_ratio * np.sqrt(R)
    return (WindowEstimate(np.where(observable, solution, 0.0), solution, sigma, covariance,
                           R / sigma ** 2, observable, math.nan, math.nan), system)
