"""The simulated vehicle's closed-loop GN&C: guidance that re-plans the pitch program from the
current state every ``GUIDANCE_PERIOD_S``, and the digital PID pitch loop that commands the
gimbal servo through a zero-order hold. The laws, their constants and the trajectory they
give: docs/vehicle_model.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ascent_model import faults, jit, vehicle

jit.drop_stale_cache(__file__, vehicle)

GUIDANCE_PERIOD_S = 1.0
PITCH_OVER_START_S = 8.0
PITCH_OVER_END_S = 20.0
PITCH_OVER_END_RAD = 1.45
PITCH_TIME_CONSTANT_S = 70.0
#: Asymptote of the law the pitch-over blends into, before the first re-plan at its end:
#: near what that re-plan solves on the nominal flight, so the pitch rate does not jump there.
INITIAL_PITCH_ASYMPTOTE_RAD = 0.37
#: Flight path angle (rad) stage-1 guidance aims for at staging.
STAGING_FLIGHT_PATH_ANGLE = 0.45
#: Stage-1 re-planning stops here: the last seconds before staging need no new plan.
STAGE_1_FREEZE_S = 145.0
TERMINAL_FREEZE_S = 40.0
#: Gimbal travel limit (rad) of Shuttle-class engines.
GIMBAL_LIMIT_RAD = 0.15
POINT_MASS_STEP_S = 2.5
#: Pitch laws of the point-mass shooting (``law`` argument of point_mass_flight).
EXPONENTIAL, LINEAR_TANGENT = 0, 1


#: Factors of the point-mass model on thrust, drag and true pitch over commanded pitch
#: (rows of point_mass_flight's ``factors``): the guidance plans with the nominal vehicle.
NOMINAL_FACTORS = np.ones(3)


@njit(cache=True)
def _steps(t0: float, t1: float) -> int:
    return max(1, math.ceil((t1 - t0) / POINT_MASS_STEP_S))


@njit(cache=True)
def exponential_pitch(t: float, t_plan: float, theta_plan: float, theta_inf: float,
                      time_constant_s: float) -> tuple[float, float, float]:
    """theta = theta_inf + (theta_plan - theta_inf) exp(-(t - t_plan) / tau): pitch (rad),
    rate (rad/s) and acceleration (rad/s^2)."""
    excess = (theta_plan - theta_inf) * math.exp(-(t - t_plan) / time_constant_s)
    return (theta_inf + excess, -excess / time_constant_s, excess / time_constant_s ** 2)


@njit(cache=True)
def linear_tangent_pitch(t: float, t_plan: float, a: float, b: float) -> tuple[float, float, float]:
    """tan(theta) = a + b (t - t_plan): pitch (rad), rate (rad/s), acceleration (rad/s^2)."""
    u = a + b * (t - t_plan)
    return math.atan(u), b / (1.0 + u * u), -2.0 * u * b ** 2 / (1.0 + u * u) ** 2


@njit(cache=True)
def _point_mass_rates(t: float, h: float, v: float, gamma: float, law: int, c: np.ndarray,
                      factors: np.ndarray) -> tuple[float, float, float]:
    if law == EXPONENTIAL:
        theta = exponential_pitch(t, c[0], c[1], c[2], c[3])[0]
    else:
        theta = linear_tangent_pitch(t, c[0], c[1], c[2])[0]
    p = vehicle.STAGES[vehicle.stage_index(t)]
    alpha = theta * factors[2] - gamma
    v_dot, gamma_dot, _, _ = vehicle._translational(
        p, vehicle.mass_at(t), h, v, gamma, alpha, alpha,
        vehicle._thrust(p, h) * factors[0], factors[1])
    return v * math.sin(gamma), v_dot, gamma_dot


@njit(cache=True)
def point_mass_flight(t0: float, t1: float, h: float, v: float, gamma: float, law: int,
                       c: np.ndarray, n: int, factors: np.ndarray) -> np.ndarray:
    """Integrate the point-mass model (engine along the body) from t0 to t1 with ``n``
    RK4 steps under pitch law ``law`` with coefficients ``c`` (the arguments after ``t``
    of exponential_pitch or linear_tangent_pitch); returns (h, v, gamma) at t1.
    ``factors`` scale thrust, drag and the pitch the vehicle flies over the law's
    (NOMINAL_FACTORS: the guidance's model; others: a faulty vehicle, as the prognosis
    flies it)."""
    dt = (t1 - t0) / n
    t = t0
    # Scalars, not 3-vectors: no array per stage of a step (the shooting's inner loop).
    for _ in range(n):
        h1, v1, g1 = _point_mass_rates(t, h, v, gamma, law, c, factors)
        h2, v2, g2 = _point_mass_rates(t + dt / 2, h + dt / 2 * h1, v + dt / 2 * v1,
                                       gamma + dt / 2 * g1, law, c, factors)
        h3, v3, g3 = _point_mass_rates(t + dt / 2, h + dt / 2 * h2, v + dt / 2 * v2,
                                       gamma + dt / 2 * g2, law, c, factors)
        h4, v4, g4 = _point_mass_rates(t + dt, h + dt * h3, v + dt * v3, gamma + dt * g3,
                                       law, c, factors)
        h = h + dt / 6 * (h1 + 2 * h2 + 2 * h3 + h4)
        v = v + dt / 6 * (v1 + 2 * v2 + 2 * v3 + v4)
        gamma = gamma + dt / 6 * (g1 + 2 * g2 + 2 * g3 + g4)
        t += dt
    return np.array([h, v, gamma])


@njit(cache=True)
def _staging_gamma_error(t: float, h: float, v: float, gamma: float, theta_now: float,
                         theta_inf: float, n: int) -> float:
    c = np.array([t, theta_now, theta_inf, PITCH_TIME_CONSTANT_S])
    return (point_mass_flight(t, vehicle.STAGING_TIME, h, v, gamma, EXPONENTIAL, c, n,
                               NOMINAL_FACTORS)[2] - STAGING_FLIGHT_PATH_ANGLE)


@njit(cache=True)
def stage1_asymptote(t: float, h: float, v: float, gamma: float, theta_now: float,
                     theta_inf_guess: float) -> float:
    """The asymptote of the exponential pitch law from (t, theta_now) that reaches
    STAGING_FLIGHT_PATH_ANGLE at staging on the nominal point-mass model: the secant
    method from theta_inf_guess, theta_inf_guess + 0.01."""
    n = _steps(t, vehicle.STAGING_TIME)
    x0, x1 = theta_inf_guess, theta_inf_guess + 0.01
    f0 = _staging_gamma_error(t, h, v, gamma, theta_now, x0, n)
    f1 = _staging_gamma_error(t, h, v, gamma, theta_now, x1, n)
    for _ in range(20):
        if abs(f1) < 1e-7 or f1 == f0:
            break
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        f1 = _staging_gamma_error(t, h, v, gamma, theta_now, x1, n)
    return x1


#: Stage-2 shooting: terminal errors scaled to comparable sizes (ft, rad, ft^2/s^2), the
#: finite-difference steps of its Jacobian, and the first plan's guess (the public
#: trajectory calibration: tan(theta) at the plan, its rate, the cut-off time).
_TERMINAL_SCALE = np.array([1e3, 1e-3, 1e4])
_SHOOTING_STEPS = np.array([1e-4, 1e-6, 1e-2])
FIRST_STAGE2_PLAN = np.array([0.338, -0.00199, 370.0])


@njit(cache=True)
def _terminal_error(t: float, h: float, v: float, gamma: float, p: np.ndarray, n: int,
                    perigee_ft: float, energy: float) -> np.ndarray:
    hf, vf, gf = point_mass_flight(t, p[2], h, v, gamma, LINEAR_TANGENT,
                                    np.array([t, p[0], p[1]]), n, NOMINAL_FACTORS)
    return np.array([hf - perigee_ft, gf,
                     vehicle.orbital_energy(hf, vf) - energy]) / _TERMINAL_SCALE


@njit(cache=True)
def stage2_plan(t: float, h: float, v: float, gamma: float, guess: np.ndarray,
                iterations: int, perigee_ft: float, energy: float) -> np.ndarray:
    """Linear-tangent plan (a, b, t_cutoff) from ``t`` to insertion at ``perigee_ft`` with
    orbital energy ``energy`` on the nominal point-mass model: at most ``iterations``
    Newton steps from ``guess``, stopping when every scaled terminal error is below 1e-3."""
    p = guess.copy()
    # A fixed step count keeps the shooting map smooth in t_cutoff (Jacobian).
    n = _steps(t, p[2])
    for _ in range(iterations):
        err = _terminal_error(t, h, v, gamma, p, n, perigee_ft, energy)
        if np.max(np.abs(err)) < 1e-3:
            break
        jac = np.empty((3, 3))
        for i in range(3):
            q = p.copy()
            q[i] += _SHOOTING_STEPS[i]
            jac[:, i] = (_terminal_error(t, h, v, gamma, q, n, perigee_ft, energy) - err) \
                / _SHOOTING_STEPS[i]
        p = p - np.linalg.solve(jac, err)
    return p


@dataclass
class _ExponentialPlan:
    t_plan: float
    theta_plan: float
    theta_inf: float

    def pitch(self, t: float) -> tuple[float, float, float]:
        return exponential_pitch(t, self.t_plan, self.theta_plan, self.theta_inf,
                                 PITCH_TIME_CONSTANT_S)


@dataclass
class _LinearTangentPlan:
    t_plan: float
    a: float
    b: float
    t_cutoff: float

    def pitch(self, t: float) -> tuple[float, float, float]:
        return linear_tangent_pitch(t, self.t_plan, self.a, self.b)


class AscentGuidance:
    """Pitch command from the current state, re-planned every ``GUIDANCE_PERIOD_S``."""

    def __init__(self, target: vehicle.TargetOrbit = vehicle.TargetOrbit()):
        self.target = target
        self._stage1 = _ExponentialPlan(PITCH_OVER_END_S, PITCH_OVER_END_RAD,
                                        INITIAL_PITCH_ASYMPTOTE_RAD)
        self._stage2: _LinearTangentPlan | None = None
        self._next_plan_s = PITCH_OVER_END_S

    def pitch_command(self, t: float, h: float, v: float, gamma: float) -> tuple[float, float, float]:
        """Commanded pitch (rad), its rate (rad/s) and acceleration (rad/s^2) at ``t`` for
        the state (ft, ft/s, rad)."""
        if t < PITCH_OVER_START_S:
            return 0.5 * math.pi, 0.0, 0.0
        if t < PITCH_OVER_END_S:
            # Quintic blend from vertical into the stage-1 law: pitch, rate and
            # acceleration continuous at both ends (no kick into the servo lead).
            duration = PITCH_OVER_END_S - PITCH_OVER_START_S
            x = (t - PITCH_OVER_START_S) / duration
            s, ds, dds = (x ** 3 * (10 - 15 * x + 6 * x * x),
                          30 * x * x * (1 - x) ** 2 / duration,
                          60 * x * (1 - x) * (1 - 2 * x) / duration ** 2)
            law, law_rate, law_accel = self._stage1.pitch(t)
            excess = law - 0.5 * math.pi
            return (0.5 * math.pi + excess * s, law_rate * s + excess * ds,
                    law_accel * s + 2 * law_rate * ds + excess * dds)
        if t < vehicle.STAGING_TIME:
            if t >= self._next_plan_s and t < STAGE_1_FREEZE_S:
                self._replan_stage1(t, h, v, gamma)
            return self._stage1.pitch(t)
        if self._stage2 is None or (t >= self._next_plan_s
                                    and t < self._stage2.t_cutoff - TERMINAL_FREEZE_S):
            self._replan_stage2(t, h, v, gamma)
        return self._stage2.pitch(t)

    def _replan_stage1(self, t: float, h: float, v: float, gamma: float) -> None:
        theta_now = self._stage1.pitch(t)[0]
        theta_inf = stage1_asymptote(t, h, v, gamma, theta_now, self._stage1.theta_inf)
        self._stage1 = _ExponentialPlan(t, theta_now, theta_inf)
        self._next_plan_s = t + GUIDANCE_PERIOD_S

    def _replan_stage2(self, t: float, h: float, v: float, gamma: float) -> None:
        if self._stage2 is None:
            guess, iterations = FIRST_STAGE2_PLAN, 20
        else:
            prev = self._stage2
            # Re-express the previous law from the new planning time.
            guess = np.array([prev.a + prev.b * (t - prev.t_plan), prev.b, prev.t_cutoff])
            iterations = 1
        p = stage2_plan(t, h, v, gamma, guess, iterations, self.target.perigee_altitude_ft,
                        self.target.specific_energy)
        self._stage2 = _LinearTangentPlan(t, p[0], p[1], p[2])
        self._next_plan_s = t + GUIDANCE_PERIOD_S


@dataclass
class PitchGains:
    """PID gains on the pitch error, in desired angular acceleration (1/s^2, 1/s, 1/s^3)."""

    kp: float = 0.04
    kd: float = 0.4
    ki: float = 8e-4


@njit(cache=True)
def gimbal_model(t: float, altitude_ft: float, velocity_ft_s: float,
                 alpha_rad: float) -> tuple[float, float]:
    """The nominal vehicle's aerodynamic trim, the gimbal angle (rad) whose thrust moment
    balances the aerodynamic moment, and its thrust-vectoring effectiveness, d(body
    angular acceleration)/d(gimbal angle) (1/s^2)."""
    p = vehicle.STAGES[vehicle.stage_index(t)]
    mass = vehicle.mass_at(t)
    lift, drag = vehicle._aerodynamics(p, altitude_ft, velocity_ft_s, alpha_rad)
    moment, arm, inertia = vehicle._pitch_moments(p, mass, lift, drag, alpha_rad)
    thrust = vehicle._thrust(p, altitude_ft)
    return moment / (arm * thrust), arm * thrust / inertia


class PitchController:
    """Digital PID at the bus rate with feedforward of the commanded pitch acceleration and
    of the aerodynamic trim (the GN&C knows the nominal vehicle model), and a lead that
    cancels the nominal 2.86 s servo lag: x_d = delta + (d delta/dt) / w0, so that the
    actuator position follows the desired gimbal angle. The output x_d (rad) is held until
    the next sample."""

    def __init__(self, sample_interval_s: float, gains: PitchGains = PitchGains()):
        self.dt = sample_interval_s
        self.gains = gains
        self.integral = 0.0
        self._previous_gimbal: float | None = None

    def servo_command(self, t: float, altitude_ft: float, velocity_ft_s: float,
                      flight_path_angle_rad: float, pitch_command: tuple[float, float, float],
                      pitch_sensed: float, pitch_rate_sensed: float) -> float:
        g = self.gains
        theta_c, rate_c, accel_c = pitch_command
        error = theta_c - pitch_sensed
        accel = accel_c + g.kp * error + g.kd * (rate_c - pitch_rate_sensed) + g.ki * self.integral
        trim, effectiveness = gimbal_model(t, altitude_ft, velocity_ft_s,
                                           pitch_sensed - flight_path_angle_rad)
        gimbal = trim - accel / effectiveness
        previous = gimbal if self._previous_gimbal is None else self._previous_gimbal
        self._previous_gimbal = gimbal
        command = gimbal + (gimbal - previous) / (self.dt * faults.SERVO_BANDWIDTH_NOMINAL)
        if abs(command) < GIMBAL_LIMIT_RAD:
            self.integral += error * self.dt    # no wind-up while saturated
        return max(-GIMBAL_LIMIT_RAD, min(GIMBAL_LIMIT_RAD, command))
