"""Propulsion subsystem model, eq. (3.9) and (3.14): the thrust the engine should deliver
(the embedded model F_T(h, t); no engine sensors, as in the paper) and its sensitivity to
the thrust_loss fault (eq. 3.22), from which the GN&C monitor builds its thrust_loss
signature. docs/estimator.md.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ascent_model import faults, jit, vehicle
from ivhm_common import bus, monitors

jit.drop_stale_cache(__file__, vehicle, faults)


@njit(cache=True)
def _thrust_and_sensitivity(altitude_ft: float, t_s: float,
                            step_pct: float) -> tuple[float, float]:
    nominal = vehicle._thrust(vehicle.STAGES[vehicle.stage_index(t_s)], altitude_ft)
    return nominal, (faults.faulty_thrust(nominal, step_pct) - nominal) / step_pct


@njit(cache=True)
def _flight_thrust(altitude_ft: np.ndarray, t_s: np.ndarray, step_pct: float,
                   out: np.ndarray) -> None:
    for k in range(len(t_s)):
        out[k, 0], out[k, 1] = _thrust_and_sensitivity(altitude_ft[k], t_s[k], step_pct)


def thrust_and_sensitivity(altitude_ft: float, t_s: float,
                           step_pct: float = faults.SIGNATURE_STEP_PCT) -> tuple[float, float]:
    """Nominal thrust T (lbf) and (T(d) - T(0)) / d (lbf per percent of thrust_loss)."""
    return _thrust_and_sensitivity(float(altitude_ft), float(t_s), float(step_pct))


def flight_thrust(altitude_ft: np.ndarray, t_s: np.ndarray,
                  step_pct: float = faults.SIGNATURE_STEP_PCT) -> np.ndarray:
    """(n, 2): :func:`thrust_and_sensitivity` at each of n samples, in one compiled call."""
    out = np.empty((len(t_s), 2))
    _flight_thrust(np.ascontiguousarray(altitude_ft, dtype=float),
                   np.ascontiguousarray(t_s, dtype=float), float(step_pct), out)
    return out


def offline_thrust(t: np.ndarray, bus_values, parameters) -> monitors.FlightOutput:
    """The monitor's record core (monitors.Monitor.offline): /propulsion/thrust over a
    flight."""
    thrust = flight_thrust(bus_values[bus.VEHICLE_STATE.name][:, 1], t)
    return monitors.FlightOutput(topics={bus.PROPULSION_THRUST.name: thrust})
