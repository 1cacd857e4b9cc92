"""GN&C (flight dynamics) prediction model, eq. (3.7), (3.8), its fault signatures (3.22),
their curvatures and the offset sensitivities, evaluated with the vehicle physics of
:mod:`ascent_model.vehicle`. ROS-free. The model copies behind each signature and the
second-order residual model: docs/estimator.md.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ascent_model import faults, jit, vehicle
from ivhm_common import bus, monitors

jit.drop_stale_cache(__file__, vehicle, faults)

#: The signature's columns: the faults the monitor's record signs.
SIGNS = monitors.GNC.fault_names
_THRUST, _DRAG, _PITCH = (SIGNS.index(f) for f in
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
#: The faults that enter the flight dynamics (SIGNS indices), in the order of the copies.
FLIGHT_FAULTS = np.array([_THRUST, _DRAG, _PITCH])
#: The model copies, as FLIGHT_FAULTS multiples of the step d: nominal, each fault at d
#: (row _SINGLE[fault]), each pair at d, a fault with itself at 2 d (row _PAIR[i, j]).
_UNIT = np.eye(len(FLIGHT_FAULTS))
_PAIRS = [(a, b) for a in range(len(FLIGHT_FAULTS)) for b in range(a, len(FLIGHT_FAULTS))]
_COPIES = np.vstack([np.zeros(len(FLIGHT_FAULTS)), _UNIT,
                     [_UNIT[a] + _UNIT[b] for a, b in _PAIRS]])
_PAIRS_A = np.array([a for a, _ in _PAIRS])
_PAIRS_B = np.array([b for _, b in _PAIRS])


@njit(cache=True)
def _sample_kernel(t_s: float, state: np.ndarray, accel: np.ndarray,
                   actuator_position_rad: float, thrust_lbf: float, thrust_per_pct: float,
                   step_pct: float, residual: np.ndarray, signature: np.ndarray,
                   curvature: np.ndarray, offsets: np.ndarray) -> None:
    """One bus sample's residual, signature, curvature and offsets, written into the
    given arrays (zeroed by the caller): the one definition behind the per-sample node
    path and the whole-flight batch."""
    n_copies = len(_COPIES)
    pct = step_pct * _COPIES
    theta = state[7]
    # The last copy: the nominal model with the pitch reading offset.
    pitch = np.empty(n_copies + 1)
    thrust = np.empty(n_copies + 1)
    drag = np.empty(n_copies + 1)
    for k in range(n_copies):
        pitch[k] = faults.true_pitch(theta, pct[k, 2])
        thrust[k] = thrust_lbf + pct[k, 0] * thrust_per_pct
        drag[k] = faults.drag_factor(pct[k, 1])
    pitch[n_copies] = theta + PITCH_OFFSET_STEP_RAD
    thrust[n_copies] = thrust_lbf
    drag[n_copies] = 1.0
    r = accel - vehicle._flight_accelerations_of_copies(
        vehicle.STAGES[vehicle.stage_index(t_s)], vehicle.mass_at(t_s), state[1], state[2],
        state[3], state[4], state[5], state[6], pitch, thrust, actuator_position_rad, drag)
    r0 = r[0]
    residual[:] = r0
    for a in range(len(FLIGHT_FAULTS)):
        signature[:, FLIGHT_FAULTS[a]] = (r[1 + a] - r0) / step_pct
    for n in range(len(_PAIRS_A)):
        i, j = FLIGHT_FAULTS[_PAIRS_A[n]], FLIGHT_FAULTS[_PAIRS_B[n]]
        h = (r[1 + len(FLIGHT_FAULTS) + n] - r[1 + _PAIRS_A[n]] - r[1 + _PAIRS_B[n]]
             + r0) / step_pct ** 2
        curvature[:, i, j] = h
        curvature[:, j, i] = h
    offsets[:, 0] = (r[n_copies] - r0) / PITCH_OFFSET_STEP_RAD


@njit(cache=True)
def _flight_kernel(t: np.ndarray, state: np.ndarray, accel: np.ndarray,
                   actuator_position: np.ndarray, thrust: np.ndarray,
                   thrust_per_pct: np.ndarray, step_pct: float, residual: np.ndarray,
                   signature: np.ndarray, curvature: np.ndarray, offsets: np.ndarray) -> None:
    for k in range(len(t)):
        _sample_kernel(t[k], state[k], accel[k], actuator_position[k], thrust[k],
                       thrust_per_pct[k], step_pct, residual[k], signature[k], curvature[k],
                       offsets[k])


def _outputs(*n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    c, f = len(bus.GNC_RESIDUAL_CHANNELS), len(SIGNS)
    return (np.zeros(n + (c,)), np.zeros(n + (c, f)), np.zeros(n + (c, f, f)),
            np.zeros(n + (c, len(bus.SENSED_OFFSETS))))


def residual_signature_curvature(t_s: float, state, accel, actuator_position_rad: float,
                                 thrust_lbf: float, thrust_per_pct: float,
                                 step_pct: float = faults.SIGNATURE_STEP_PCT
                                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The residual r_flight (3 channels, bus.GNC_RESIDUAL_CHANNELS), its signature (3 x 4:
    rows channels, columns SIGNS), its curvature (3 x 4 x 4, symmetric in the faults)
    and its offset sensitivities (3 x len(bus.SENSED_OFFSETS), per rad) for one bus
    sample."""
    state, accel = np.asarray(state, dtype=float), np.asarray(accel, dtype=float)
    # The compiled kernel does not check its indices.
    if state.shape != (len(bus.STATE_CHANNELS),) or accel.shape != (len(bus.ACCEL_CHANNELS),):
        raise ValueError(f'need {len(bus.STATE_CHANNELS)} state and {len(bus.ACCEL_CHANNELS)} '
                         f'accel values, got {state.shape} and {accel.shape}')
    out = _outputs()
    _sample_kernel(float(t_s), state, accel, float(actuator_position_rad), float(thrust_lbf),
                   float(thrust_per_pct), float(step_pct), *out)
    return out


def gnc_residuals(t: np.ndarray, state: np.ndarray, accel: np.ndarray, actuator_position: np.ndarray,
                  thrust: np.ndarray, thrust_per_pct: np.ndarray,
                  step_pct: float = faults.SIGNATURE_STEP_PCT
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batch over a flight: residual (n, 3), signature (n, 3, 4), curvature (n, 3, 4, 4)
    and offset sensitivities (n, 3, len(bus.SENSED_OFFSETS)); the same kernel as
    :func:`residual_signature_curvature`, sample by sample, in one compiled call."""
    n = len(t)
    if (np.shape(state) != (n, len(bus.STATE_CHANNELS))
            or np.shape(accel) != (n, len(bus.ACCEL_CHANNELS))
            or not len(actuator_position) == len(thrust) == len(thrust_per_pct) == n):
        raise ValueError('need n samples of every input, in bus channel order')
    out = _outputs(n)
    f = lambda a: np.ascontiguousarray(a, dtype=float)
    _flight_kernel(f(t), f(state), f(accel), f(actuator_position), f(thrust), f(thrust_per_pct),
                   float(step_pct), *out)
    return out


def offline_gnc(t: np.ndarray, bus_values, parameters) -> monitors.FlightOutput:
    """The monitor's record core (monitors.Monitor.offline): :func:`gnc_residuals` over a
    flight's bus (topic name -> (n, channels)) at the step ``signature_step_pct``."""
    step_pct = float(parameters.get('signature_step_pct', faults.SIGNATURE_STEP_PCT))
    thrust = bus_values[bus.PROPULSION_THRUST.name]
    r, s, h, o = gnc_residuals(t, bus_values[bus.VEHICLE_STATE.name],
                               bus_values[bus.VEHICLE_ACCEL.name],
                               bus_values[bus.GIMBAL_SERVO.name][:, 0], thrust[:, 0],
                               thrust[:, 1], step_pct)
    return monitors.FlightOutput(
        samples=monitors.Samples(r, s, h, o, np.full(len(t), step_pct)))
