"""Gimbal actuator residual, eq. (3.11), and its fault signatures, eq. (3.22), on the bus
samples: the exact one-step prediction error of the servo under a zero-order hold,
smoothed; zero on nominal data, defined from the second sample on. ROS-free. The
discretisation and why (not Euler, not Tustin): docs/estimator.md.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ascent_model import faults
from ivhm_common import bus, monitors

#: Smoothing-differentiator time constant tau_s (s), eq. (3.11).
SMOOTHING_TIME_CONSTANT_S = 0.05
#: The signature's columns (the faults the monitor's record signs) and that of f3.
SIGNS = monitors.GIMBAL.fault_names
SLUGGISHNESS_INDEX = SIGNS.index(bus.GIMBAL_SLUGGISHNESS)


def smoothing_filter(sample_interval_s: float,
                     tau_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(b, a), lfilter's convention: the ZOH equivalent of 1/(tau_s s + 1), where the input
    v[k] is held on (t_{k-1}, t_k]: y[k] = p y[k-1] + (1 - p) v[k], p = exp(-T/tau_s)."""
    ratio = sample_interval_s / tau_s
    return np.array([-math.expm1(-ratio)]), np.array([1.0, -math.exp(-ratio)])


class GimbalResidualModel:
    """Gimbal prediction model (3.10) with sluggishness f3 (percent) and its residual
    r_gimbal (rad/s), eq. (3.11), over consecutive bus samples.

    Sample by sample in plain floats: the node calls it once per servo sample, where array
    operations on one element cost more than the arithmetic (and scipy.signal, slow to
    import, is not needed)."""

    def __init__(self, sample_interval_s: float = bus.SAMPLE_INTERVAL_S,
                 tau_s: float = SMOOTHING_TIME_CONSTANT_S, sluggishness_pct: float = 0.0):
        if not (sample_interval_s > 0.0 and tau_s > 0.0):
            raise ValueError(f'need sample_interval_s > 0 and tau_s > 0, '
                             f'got {sample_interval_s}, {tau_s}')
        self.servo_bandwidth_per_s = faults.servo_bandwidth(sluggishness_pct)
        if not self.servo_bandwidth_per_s > 0.0:
            raise ValueError(f'sluggishness {sluggishness_pct} % leaves no servo bandwidth')
        w_t = self.servo_bandwidth_per_s * sample_interval_s
        self._hold_gain = -math.expm1(-w_t)                                # 1 - a
        self._decay = 1.0 - self._hold_gain                                # a
        self._error_gain = self.servo_bandwidth_per_s / self._hold_gain    # w_f / (1 - a)
        (b0,), (_, a1) = smoothing_filter(sample_interval_s, tau_s)
        self._smoothing_gain, self._smoothing_pole = float(b0), -float(a1)   # 1 - p, p
        self.reset()

    def reset(self) -> None:
        """Forget the previous sample and put the smoothing filter at rest (after a gap)."""
        self._previous: tuple[float, float] | None = None
        self._smoothed = 0.0

    def run(self, x_act_rad: ArrayLike, x_d_rad: ArrayLike) -> NDArray[np.float64]:
        """r_gimbal (rad/s) at the stamps of the next consecutive samples. The first sample
        after construction or reset() gives none. Raises ValueError on non-finite samples
        (before taking any); finite samples so large that the residual overflows give inf
        or nan (until reset())."""
        residuals = map(self.step, *servo_samples(x_act_rad, x_d_rad))
        return np.array([r for r in residuals if r is not None], dtype=float)

    def step(self, x_act_rad: float, x_d_rad: float) -> float | None:
        """r_gimbal (rad/s) at this sample's stamp, or None for the first sample."""
        if not (math.isfinite(x_act_rad) and math.isfinite(x_d_rad)):
            raise ValueError('non-finite servo sample')
        previous, self._previous = self._previous, (x_act_rad, x_d_rad)
        if previous is None:
            return None
        prediction_error = x_act_rad - (self._decay * previous[0] + self._hold_gain * previous[1])
        self._smoothed = (self._smoothing_gain * (self._error_gain * prediction_error)
                          + self._smoothing_pole * self._smoothed)
        return self._smoothed


class GimbalHealthMonitor:
    """The nominal gimbal model (w0) and a copy assuming d percent of sluggishness, on
    the same data: r_gimbal (rad/s) and its signature row (rad/s per percent, over
    SIGNS), eq. (3.22)."""

    def __init__(self, sample_interval_s: float = bus.SAMPLE_INTERVAL_S,
                 tau_s: float = SMOOTHING_TIME_CONSTANT_S,
                 signature_step_pct: float = faults.SIGNATURE_STEP_PCT):
        if signature_step_pct == 0.0:
            raise ValueError('signature_step_pct must be non-zero')
        self.signature_step_pct = signature_step_pct
        self.nominal = GimbalResidualModel(sample_interval_s, tau_s, 0.0)
        self.modified = GimbalResidualModel(sample_interval_s, tau_s, signature_step_pct)

    def reset(self) -> None:
        """Restart both models (after a gap in the samples)."""
        self.nominal.reset()
        self.modified.reset()

    def run(self, x_act_rad: ArrayLike,
            x_d_rad: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(residual[m], signature[m, 4]) for the next consecutive samples; m is their
        count, less one after construction or reset(). Raises ValueError on non-finite
        samples (before taking any), and, restarting, on samples so large that the residual
        overflows: the output is always finite."""
        rows = [row for row in map(self.step, *servo_samples(x_act_rad, x_d_rad))
                if row is not None]
        return (np.array([r for r, _ in rows], dtype=float),
                np.array([s for _, s in rows], dtype=float).reshape(len(rows), len(SIGNS)))

    def step(self, x_act_rad: float,
             x_d_rad: float) -> tuple[float, NDArray[np.float64]] | None:
        """(r_gimbal, signature row) at this sample's stamp, or None for the first sample.
        Raises ValueError, and restarts, on a sample so large that the residual overflows."""
        r0 = self.nominal.step(x_act_rad, x_d_rad)
        r_d = self.modified.step(x_act_rad, x_d_rad)
        if r0 is None:
            return None
        sensitivity = (r_d - r0) / self.signature_step_pct
        if not (math.isfinite(r0) and math.isfinite(sensitivity)):
            self.reset()   # the filter states are lost
            raise ValueError('servo samples so large that the residual overflows')
        signature = np.zeros(len(SIGNS))
        signature[SLUGGISHNESS_INDEX] = sensitivity
        return r0, signature


def servo_samples(x_act_rad: ArrayLike, x_d_rad: ArrayLike) -> tuple[list[float], list[float]]:
    """Consecutive servo samples (actuator position, command; rad) as float lists; raises
    ValueError unless they are two finite 1-D sequences of one length."""
    x_act = np.asarray(x_act_rad, dtype=float)
    x_d = np.asarray(x_d_rad, dtype=float)
    if x_act.ndim != 1 or x_act.shape != x_d.shape:
        raise ValueError(f'need two 1-D arrays of one length, got {x_act.shape}, {x_d.shape}')
    if not (np.all(np.isfinite(x_act)) and np.all(np.isfinite(x_d))):
        raise ValueError('non-finite servo sample')
    return x_act.tolist(), x_d.tolist()


def gimbal_residuals(x_act_rad: ArrayLike, x_d_rad: ArrayLike,
                     sample_interval_s: float = bus.SAMPLE_INTERVAL_S,
                     tau_s: float = SMOOTHING_TIME_CONSTANT_S,
                     signature_step_pct: float = faults.SIGNATURE_STEP_PCT,
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Whole run of n consecutive samples: residual[n-1] (rad/s) at t_1 .. t_{n-1} and
    signature[n-1, 4] (rad/s per percent, SIGNS order). Uses the node's code."""
    monitor = GimbalHealthMonitor(sample_interval_s, tau_s, signature_step_pct)
    return monitor.run(x_act_rad, x_d_rad)


def offline_gimbal(t: np.ndarray, bus_values, parameters) -> monitors.FlightOutput:
    """The monitor's record core (monitors.Monitor.offline): :func:`gimbal_residuals` over
    a flight's servo samples, from the second stamp on."""
    servo = bus_values[bus.GIMBAL_SERVO.name]
    r, s = gimbal_residuals(servo[:, 0], servo[:, 1])
    return monitors.FlightOutput(samples=monitors.Samples(r[:, None], s[:, None, :]), first=1)
