"""The four fault models of the paper, eq. (3.14)-(3.17), in percent, and the time profile of
a seeded fault (constant, step or ramp), compiled: one definition for the simulator and
the health monitors' model copies (eq. 3.22). docs/vehicle_model.md.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

#: Nominal open-loop bandwidth of the gimbal servo w0 (1/s): time constant 2.86 s (3.16).
SERVO_BANDWIDTH_NOMINAL = 0.35
#: Bandwidth lost per percent of sluggishness (1/s per percent): 0.01 * 8 pi / 180.
SERVO_BANDWIDTH_PER_PERCENT = 0.01 * 8.0 * math.pi / 180.0
#: Unit fault d of the modified model copies behind the signatures (percent), eq. (3.22):
#: s_j = (r(d e_j) - r(0)) / d in every health node.
SIGNATURE_STEP_PCT = 1.0


@njit(cache=True)
def faulty_thrust(thrust_lbf: float, thrust_loss: float) -> float:
    """T_f = (1 - 0.01 f1) T, eq. (3.14)."""
    return (1.0 - 0.01 * thrust_loss) * thrust_lbf


@njit(cache=True)
def drag_factor(drag_increase: float) -> float:
    """D_f / D = 1 + 0.01 f2, eq. (3.15)."""
    return 1.0 + 0.01 * drag_increase


@njit(cache=True)
def servo_bandwidth(gimbal_sluggishness: float) -> float:
    """w_f = w0 - 0.01 f3 (8 pi / 180) (1/s), eq. (3.16); f3 = 100 % gives 0.21 1/s."""
    return SERVO_BANDWIDTH_NOMINAL - SERVO_BANDWIDTH_PER_PERCENT * gimbal_sluggishness


def sensed_pitch(pitch_rad: float, pitch_sensor_gain: float) -> float:
    """theta_f = theta / (1 + 0.01 f4): what a pitch sensor with gain loss f4 reads, (3.17)."""
    return pitch_rad / (1.0 + 0.01 * pitch_sensor_gain)


@njit(cache=True)
def true_pitch(sensed_pitch_rad: float, pitch_sensor_gain: float) -> float:
    """The pitch a model assuming gain loss f4 infers from the sensor reading (inverse of 3.17)."""
    return sensed_pitch_rad * (1.0 + 0.01 * pitch_sensor_gain)


@njit(cache=True)
def profile_value(value: float, onset_s: float, ramp_s: float, t_s: float) -> float:
    """A seeded fault (percent) at ``t_s``: 0 before ``onset_s``, linear to ``value`` over
    ``ramp_s``, then ``value``."""
    if t_s < onset_s:
        return 0.0
    if ramp_s > 0.0 and t_s < onset_s + ramp_s:
        return value * (t_s - onset_s) / ramp_s
    return value


@dataclass(frozen=True)
class FaultProfile:
    """A seeded fault (percent): 0 before ``onset_s``, linear to ``value`` over ``ramp_s``."""

    value: float
    onset_s: float = 0.0
    ramp_s: float = 0.0

    def at(self, t_s: float) -> float:
        # The interpreted definition: cheaper than a call into compiled code from Python.
        return profile_value.py_func(self.value, self.onset_s, self.ramp_s, t_s)

    @property
    def settled_s(self) -> float:
        """Time from which the fault is constant."""
        return self.onset_s + self.ramp_s


def fault_vector(profiles: Sequence[FaultProfile], t_s: float) -> np.ndarray:
    """The fault vector f(t) (percent), one entry per profile, in the profiles' order."""
    return np.array([p.at(t_s) for p in profiles])
