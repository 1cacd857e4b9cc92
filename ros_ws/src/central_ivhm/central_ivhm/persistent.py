"""Persistent fault estimation: moving-horizon estimation with an arrival cost and the damage
constraints (the faults do not heal during an ascent), a bound-constrained least squares
per update. ROS-free. Equations, choices, measurements: docs/persistent_estimation.md.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import block_diag, solve_triangular
from scipy.optimize import lsq_linear

from central_ivhm.change import after_change
from central_ivhm.estimator import (AlertLevels, EstimatorConfig,
                                    RecedingHorizonEstimator, Update, WindowFit)
from ivhm_common import bus

@dataclass(frozen=True)
class BoundedEstimate:
    """The solution of one arrival-cost problem (FAULTS order, percent)."""

    estimate: np.ndarray    # the constrained MAP estimate
    covariance: np.ndarray  # the unconstrained posterior covariance (percent^2)
    sigma: np.ndarray       # sqrt of its diagonal
    active: np.ndarray      # bool: the estimate is at its lower bound


def solve_arrival(A: np.ndarray, b: np.ndarray, prior_mean: np.ndarray,
                  prior_covariance: np.ndarray, lower: np.ndarray) -> BoundedEstimate:
    """min ||A f - b||^2 + (f - m)^T P0^-1 (f - m) subject to f >= lower.

    A (m, n), b (m,): a whitened system (unit white noise); prior_mean m (n,) and
    prior_covariance P0 (n, n, positive definite); lower (n,) bounds (-inf: none). With
    f = D x, D = diag(P0)^1/2 and the Cholesky factor L of D^-1 P0 D^-1, the problem is the
    least squares of [A D; L^-1] x = [b; L^-1 D^-1 m] with x >= lower / D, whose columns are
    of order one whatever the units. Its R factor gives the unconstrained posterior
    covariance D (R^T R)^-1 D.
    """
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    m, P0 = np.asarray(prior_mean, dtype=float), np.asarray(prior_covariance, dtype=float)
    lower = np.asarray(lower, dtype=float)
    n = m.shape[0]
    if A.shape[1:] != (n,) or b.shape != A.shape[:1] or P0.shape != (n, n) \
            or lower.shape != (n,):
        raise ValueError(f'shapes do not fit: A {A.shape}, b {b.shape}, prior {m.shape}, '
                         f'{P0.shape}, lower {lower.shape}')
    d = np.sqrt(np.diag(P0))
    L = np.linalg.cholesky(P0 / np.outer(d, d))
    M = np.vstack([A * d, solve_triangular(L, np.eye(n), lower=True)])
    rhs = np.concatenate([b, solve_triangular(L, m / d, lower=True)])
    x_lower = lower / d
    # BVLS wants a strictly feasible box: a bound of -inf is none.
    solution = lsq_linear(M, rhs, bounds=(x_lower, np.full(n, np.inf)), method='bvls')
    x = np.maximum(solution.x, x_lower)
    R_factor = np.linalg.qr(M, mode='r')
    R_inv = solve_triangular(R_factor, np.eye(n))
    covariance = (d[:, None] * R_inv) @ (R_inv.T * d)
    return BoundedEstimate(estimate=d * x, covariance=covariance,
                           sigma=d * np.sqrt(np.sum(R_inv ** 2, axis=1)),
                           active=solution.active_mask < 0)


@dataclass(frozen=True)
class PersistentConfig:
    """Settings of the persistent modes (central-node parameters, with ``mode``)."""

    #: Monotone mode: an estimate may fall below the previous one by at most this many
    #: standard deviations of the one-step prediction, sqrt(sigma_prev^2 + Q dt).
    monotone_tolerance_sigma: float = 1.0
    #: A window whose whitened fit residual chi^2 / dof exceeds this saw the fault vector
    #: change (docs/persistent_estimation.md): the chain of posteriors starts again.
    consistency_ratio: float = 2.0

    def __post_init__(self):
        if not (math.isfinite(self.monotone_tolerance_sigma)
                and self.monotone_tolerance_sigma >= 0.0):
            raise ValueError(f'monotone_tolerance_sigma must be finite and >= 0, '
                             f'not {self.monotone_tolerance_sigma}')
        if not self.consistency_ratio > 1.0:
            raise ValueError(f'consistency_ratio must be > 1, not {self.consistency_ratio}')


class PersistentEstimator(RecedingHorizonEstimator):
    """The receding-horizon schedule and window GLS of the base class (its observability and
    held_from), with the estimate and sigma of the arrival-cost problem (module docstring)."""

    def __init__(self, config: EstimatorConfig = EstimatorConfig(),
                 persistent: PersistentConfig = PersistentConfig(), monotone: bool = False,
                 alert_levels: AlertLevels | None = None):
        super().__init__(config, alert_levels)
        self.persistent = persistent
        self.monotone = monotone
        self._q_rate = np.square(config.fault_sigma_prior) / config.hold_random_walk_s
        #: (window end, estimate, covariance) of the updates since the last window that saw
        #: the faults change, oldest first: enough to reach back one window before the
        #: current one.
        self._posteriors: deque[tuple[float, np.ndarray, np.ndarray]] = deque(
            maxlen=config.window_samples + 1)
        #: The latest posterior of a window that saw one constant fault vector: damage does
        #: not heal, so it bounds the faults from below across a change too (monotone).
        self._latest_consistent: tuple[float, np.ndarray, np.ndarray] | None = None

    def monotone_tolerance(self, previous_sigma: np.ndarray, dt_s: float) -> np.ndarray:
        """How far (percent) the monotone mode lets an estimate fall below the previous
        one, ``dt_s`` earlier with ``previous_sigma``: c standard deviations of the one-step
        prediction, sqrt(sigma^2 + Q dt)."""
        return self.persistent.monotone_tolerance_sigma * np.sqrt(
            np.square(previous_sigma) + self._q_rate * dt_s)

    def _update(self, kind: str, fit: WindowFit | None = None) -> Update:
        window = super()._update(kind, fit)
        fit = self.last_fit
        system = fit.system
        changed = () if fit.decision is None else fit.decision.changed
        # The arrival cost of the faults before any change in the window: the last
        # posterior whose data all precede this window.
        before = [p for p in self._posteriors if p[0] < system.stamps[0]]
        if before:
            t_prior, mean, covariance = before[-1]
            prior = covariance + np.diag(self._q_rate * (window.t - t_prior))
        else:
            mean, prior = np.zeros(len(self._R)), np.diag(self._R)
        lower = np.zeros(len(self._R))
        if self.monotone and self._latest_consistent is not None:
            t_previous, previous, previous_covariance = self._latest_consistent
            lower = np.maximum(lower, previous - self.monotone_tolerance(
                np.sqrt(np.diag(previous_covariance)), window.t - t_previous))
        # A change's own parameters: the paper prior; damage does not heal in the
        # monotone mode, so there a change only grows a fault.
        c = len(changed)
        mean = np.concatenate([mean, np.zeros(c)])
        prior = block_diag(prior, np.diag(self._R[list(changed)]))
        lower = np.concatenate([lower, np.full(c, 0.0 if self.monotone else -np.inf)])
        A, b = system.whitened()
        result = solve_arrival(A, b, mean, prior, lower)
        T = after_change(changed, len(self._R))
        estimate = np.maximum(T @ result.estimate, 0.0)
        # Widened by the noise level the window's fit measured, as the window GLS's.
        covariance = T @ result.covariance @ T.T * window.noise_ratio
        if changed:
            # The chain restarts at the onset: what came before describes another vehicle.
            onset = fit.decision.onset_s
            self._posteriors = deque((p for p in self._posteriors if p[0] >= onset),
                                     maxlen=self._posteriors.maxlen)
        if window.fit_ratio <= self.persistent.consistency_ratio:
            self._posteriors.append((window.t, estimate, covariance))
            self._latest_consistent = self._posteriors[-1]
        else:
            self._posteriors.clear()
        # Everything else (window, observability, held_from, condition numbers, the
        # change) is the window GLS's.
        return replace(window, estimate=dict(zip(bus.FAULTS, estimate.tolist())),
                       sigma=dict(zip(bus.FAULTS, np.sqrt(np.diag(covariance)).tolist())))
