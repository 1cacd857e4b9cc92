"""GN&C (flight dynamics) prediction model, eq. (3.7), (3.8), and its fault signatures (3.22).

The predictor takes the measured state X, the thrust T published by the propulsion node,
and the *applied* actuator position x_act, and evaluates the vehicle physics of
:mod:`ascent_model.vehicle` (the same equations the simulator integrates) to predict the
accelerations F_A(X, T, x_act, t). The residual is r_flight = A - F_A (3.8). It uses no
control law and no engine model.

Signatures: beside the nominal model, modified copies assume a unit fault d e_j:
- thrust_loss: T + d dT/df1, with the sensitivity dT/df1 from the propulsion node (the
  GN&C node does not know how the engine loses thrust);
- drag_increase: D (1 + 0.01 d), eq. (3.15);
- pitch_sensor_gain: the true pitch is theta_bus (1 + 0.01 d), the inverse of (3.17);
- gimbal_sluggishness does not enter the flight dynamics: its signature is exactly 0.
s_j = (r(d e_j) - r_0) / d, in residual units per percent.

Curvature: the second differences over further copies, at d (e_i + e_j) and 2 d e_j,
h_ij = (r(d e_i + d e_j) - r(d e_i) - r(d e_j) + r_0) / d^2 (residual unit per percent^2):
with them the central estimator models the residual to second order, so that the
linearisation error of S f no longer limits its sigmas (docs/estimator.md).

Offset sensitivities: the residual's derivative by an offset of each input of
bus.SENSED_OFFSETS (a sensor bias), on the flight's own data, for the central estimator
to marginalise that bias with.
"""
from __future__ import annotations

import numpy as np

from ascent_model import faults, vehicle
from ivhm_common import bus

_THRUST, _DRAG, _PITCH = (bus.FAULTS.index(f) for f in
                          (bus.THRUST_LOSS, bus.DRAG_INCREASE, bus.PITCH_SENSOR_GAIN))


def flight_inputs(t_s: float, state, actuator_position_rad: float, thrust_lbf: float) -> vehicle.FlightInputs:
    """The prediction model's inputs from one bus sample (state in bus.STATE_CHANNELS order)."""
    _kappa, h, v, gamma, delta, omega_e, omega, theta = state
    return vehicle.FlightInputs(
        t_s=t_s, mass_slug=vehicle.mass_at(t_s), altitude_ft=h, velocity_ft_s=v,
        flight_path_angle_rad=gamma, gimbal_angle_rad=delta, engine_rate_rad_s=omega_e,
        body_rate_rad_s=omega, pitch_rad=theta, thrust_lbf=thrust_lbf,
        actuator_position_rad=actuator_position_rad)


#: Offset (rad) of the pitch reading behind the pitch-offset sensitivity: small enough that
#: the residual is linear in it, large enough to stay far above the rounding error.
PITCH_OFFSET_STEP_RAD = 1e-6
#: The faults that enter the flight dynamics (bus.FAULTS indices), in the order of the copies.
FLIGHT_FAULTS: tuple[int, ...] = (_THRUST, _DRAG, _PITCH)
#: The model copies, as FLIGHT_FAULTS multiples of the step d: nominal, each fault at d
#: (row _SINGLE[fault]), each pair at d, a fault with itself at 2 d (row _PAIR[i, j]).
_UNIT = np.eye(len(FLIGHT_FAULTS))
_PAIRS = [(a, b) for a in range(len(FLIGHT_FAULTS)) for b in range(a, len(FLIGHT_FAULTS))]
_COPIES = np.vstack([np.zeros(len(FLIGHT_FAULTS)), _UNIT,
                     [_UNIT[a] + _UNIT[b] for a, b in _PAIRS]])
_SINGLE = {fault: 1 + a for a, fault in enumerate(FLIGHT_FAULTS)}
_PAIR = {(FLIGHT_FAULTS[a], FLIGHT_FAULTS[b]): 1 + len(FLIGHT_FAULTS) + n
         for n, (a, b) in enumerate(_PAIRS)}


def residual_signature_curvature(t_s: float, state, accel, actuator_position_rad: float,
                                 thrust_lbf: float, thrust_per_pct: float,
                                 step_pct: float = faults.SIGNATURE_STEP_PCT
                                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The residual r_flight (3 channels, bus.GNC_RESIDUAL_CHANNELS), its signature (3 x 4:
    rows channels, columns bus.FAULTS), its curvature (3 x 4 x 4, symmetric in the faults)
    and its offset sensitivities (3 x len(bus.SENSED_OFFSETS), per rad) for one bus
    sample."""
    nominal = flight_inputs(t_s, state, actuator_position_rad, thrust_lbf)
    pct = step_pct * _COPIES
    theta = nominal.pitch_rad
    # The last copy: the nominal model with the pitch reading offset.
    pitch = np.append(faults.true_pitch(theta, pct[:, 2]), theta + PITCH_OFFSET_STEP_RAD)
    thrust = np.append(thrust_lbf + pct[:, 0] * thrust_per_pct, thrust_lbf)
    drag = np.append(faults.drag_factor(pct[:, 1]), 1.0)
    r = np.asarray(accel, dtype=float) - vehicle.flight_accelerations_of_copies(
        nominal, pitch, thrust, drag)
    r0 = r[0]
    n_channels, n_faults = len(bus.GNC_RESIDUAL_CHANNELS), len(bus.FAULTS)
    signature = np.zeros((n_channels, n_faults))
    curvature = np.zeros((n_channels, n_faults, n_faults))
    for i, k in _SINGLE.items():
        signature[:, i] = (r[k] - r0) / step_pct
    for (i, j), k in _PAIR.items():
        curvature[:, i, j] = curvature[:, j, i] = (
            r[k] - r[_SINGLE[i]] - r[_SINGLE[j]] + r0) / step_pct ** 2
    offsets = ((r[-1] - r0) / PITCH_OFFSET_STEP_RAD)[:, None]
    return r0, signature, curvature, offsets


def gnc_residuals(t: np.ndarray, state: np.ndarray, accel: np.ndarray, actuator_position: np.ndarray,
                  thrust: np.ndarray, thrust_per_pct: np.ndarray,
                  step_pct: float = faults.SIGNATURE_STEP_PCT
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batch over a flight: residual (n, 3), signature (n, 3, 4), curvature (n, 3, 4, 4)
    and offset sensitivities (n, 3, len(bus.SENSED_OFFSETS))."""
    out = [residual_signature_curvature(float(t[k]), state[k], accel[k],
                                        float(actuator_position[k]), float(thrust[k]),
                                        float(thrust_per_pct[k]), step_pct)
           for k in range(len(t))]
    return tuple(np.array([sample[i] for sample in out]) for i in range(4))
