"""The rest of the ascent flown ahead under given faults: a compiled point-mass flight of the
faulty vehicle under its own closed-loop guidance (``ascent_sim.flight_control``), to the
cut-off or to propellant depletion. Step, re-plan period and their accuracy against the
simulator: docs/prognosis.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ascent_model import jit, vehicle
from ascent_sim import flight_control as fc

jit.drop_stale_cache(__file__, vehicle, fc)

#: Time (s) the last stage's propellant runs out: the mass flow is constant per stage.
BURNOUT_TIME_S = (vehicle.STAGE_2.ignition_time_s
                  + vehicle.STAGE_2.propellant_slug / vehicle.STAGE_2.mass_flow_slug_per_s)
#: Integration step (the guidance's own planning step) and re-plan period (s).
STEP_S = fc.POINT_MASS_STEP_S
REPLAN_S = 20.0
#: A stage-2 shooting whose Newton steps meet a singular Jacobian (a vehicle much slower
#: at staging than the guess assumes) is tried again from a guess this much later (s),
#: from the warm start and then from the guidance's first guess.
SHOOTING_RETRIES_S = (0.0, 20.0, 40.0, 80.0)
#: Cut-off is located to this specific energy (ft^2/s^2; 1e-4 ft/s at orbital speed).
CUTOFF_ENERGY_TOLERANCE = 1.0
#: Entries of _fly's result.
(T_END, ALTITUDE, VELOCITY, FLIGHT_PATH_ANGLE, REACHED, PLAN_T, PLAN_A, PLAN_B, PLAN_CUTOFF,
 STAGE1_ASYMPTOTE, N_RESULT) = range(11)


@njit(cache=True)
def _energy_error(t: float, y: np.ndarray, s: float, c: np.ndarray, factors: np.ndarray,
                  energy: float) -> float:
    yy = fc.point_mass_flight(t, t + s, y[0], y[1], y[2], fc.LINEAR_TANGENT, c, 1, factors)
    return vehicle.orbital_energy(yy[0], yy[1]) - energy


@njit(cache=True)
def _cutoff_step(t: float, y: np.ndarray, h: float, c: np.ndarray, factors: np.ndarray,
                 energy: float) -> float:
    """The step s in (0, h] from (t, y) that ends on the target energy (secant; the
    energy grows smoothly over a step)."""
    a, b = 0.0, h
    ga, gb = _energy_error(t, y, a, c, factors, energy), _energy_error(t, y, b, c, factors, energy)
    for _ in range(30):
        s = b - gb * (b - a) / (gb - ga)
        gs = _energy_error(t, y, s, c, factors, energy)
        if abs(gs) < CUTOFF_ENERGY_TOLERANCE or b - a < 1e-9:
            return s
        if gs < 0.0:
            a, ga = s, gs
        else:
            b, gb = s, gs
    return b


@njit(cache=True)
def _flying(y: np.ndarray) -> bool:
    """Still in the air with a finite state (a vehicle far too weak falls back)."""
    return y[0] > 0.0 and math.isfinite(y[1]) and math.isfinite(y[2])


@njit(cache=True)
def _ended(out: np.ndarray, t: float, y: np.ndarray, theta_inf: float) -> np.ndarray:
    """The result of a flight that fell back at ``t``: no orbit, no plan to carry on."""
    out[:] = np.nan
    out[T_END], out[ALTITUDE], out[VELOCITY], out[FLIGHT_PATH_ANGLE] = t, max(y[0], 0.0), \
        y[1] if math.isfinite(y[1]) else 0.0, y[2] if math.isfinite(y[2]) else 0.0
    out[REACHED] = 0.0
    out[STAGE1_ASYMPTOTE] = theta_inf
    return out


@njit(cache=True)
def _fly(t0: float, h: float, v: float, gamma: float, theta_now: float,
         stage1_guess: float, stage2_guess: np.ndarray, factors: np.ndarray, step_s: float,
         replan_s: float, perigee_ft: float, energy: float, burnout_s: float) -> np.ndarray:
    """Fly from (t0, h, v, gamma) with the guidance's pitch law at ``theta_now`` (rad) to
    cut-off or depletion; ``stage2_guess``: a stage-2 plan (a, b, t_cutoff) from t0 or
    staging, whichever is later, to start the shooting from (or to keep, once the
    guidance has frozen it). The result's
    entries are named by T_END ... STAGE1_ASYMPTOTE (the plan: the first stage-2 plan of
    the flight ahead, from PLAN_T)."""
    out = np.empty(N_RESULT)
    y = np.array([h, v, gamma])
    t = t0
    theta_inf = stage1_guess
    if t < vehicle.STAGING_TIME:
        c1 = np.array([t, theta_now, theta_inf, fc.PITCH_TIME_CONSTANT_S])
        if t < fc.STAGE_1_FREEZE_S:
            c1[2] = fc.stage1_asymptote(t, y[0], y[1], y[2], theta_now, theta_inf)
        theta_inf = c1[2]
        next_plan = t + replan_s
        while t < vehicle.STAGING_TIME:
            t_end = min(next_plan, vehicle.STAGING_TIME) if next_plan < fc.STAGE_1_FREEZE_S \
                else vehicle.STAGING_TIME
            y = fc.point_mass_flight(t, t_end, y[0], y[1], y[2], fc.EXPONENTIAL, c1,
                                     max(1, math.ceil((t_end - t) / step_s)), factors)
            t = t_end
            if not _flying(y):
                return _ended(out, t, y, theta_inf)
            if t < vehicle.STAGING_TIME:
                theta = fc.exponential_pitch(t, c1[0], c1[1], c1[2], c1[3])[0]
                c1 = np.array([t, theta, fc.stage1_asymptote(t, y[0], y[1], y[2], theta, c1[2]),
                               fc.PITCH_TIME_CONSTANT_S])
                next_plan = t + replan_s
        plan = fc.stage2_plan(t, y[0], y[1], y[2], stage2_guess, 20, perigee_ft, energy)
    elif t >= stage2_guess[2] - fc.TERMINAL_FREEZE_S:
        plan = stage2_guess   # the guidance has frozen its law
    else:
        plan = fc.stage2_plan(t, y[0], y[1], y[2], stage2_guess, 20, perigee_ft, energy)
    c2 = np.array([t, plan[0], plan[1]])
    out[PLAN_T], out[PLAN_A], out[PLAN_B], out[PLAN_CUTOFF] = t, plan[0], plan[1], plan[2]
    next_plan = t + replan_s
    reached = False
    while True:
        t_end = burnout_s
        if next_plan < plan[2] - fc.TERMINAL_FREEZE_S:
            t_end = min(t_end, next_plan)
        n = max(1, math.ceil((t_end - t) / step_s))
        dt = (t_end - t) / n
        for _ in range(n):
            y_next = fc.point_mass_flight(t, t + dt, y[0], y[1], y[2], fc.LINEAR_TANGENT, c2, 1,
                                          factors)
            if vehicle.orbital_energy(y_next[0], y_next[1]) >= energy:
                s = _cutoff_step(t, y, dt, c2, factors, energy)
                y = fc.point_mass_flight(t, t + s, y[0], y[1], y[2], fc.LINEAR_TANGENT, c2, 1,
                                         factors)
                t += s
                reached = True
                break
            y = y_next
            t += dt
            if not _flying(y):
                return _ended(out, t, y, theta_inf)
        if reached or t_end >= burnout_s:
            break
        # The guidance re-plans from the state it reaches, one Newton step from its law.
        guess = np.array([c2[1] + c2[2] * (t - c2[0]), c2[2], plan[2]])
        plan = fc.stage2_plan(t, y[0], y[1], y[2], guess, 1, perigee_ft, energy)
        c2 = np.array([t, plan[0], plan[1]])
        next_plan = t + replan_s
    if not reached:
        t = burnout_s
    out[T_END], out[ALTITUDE], out[VELOCITY], out[FLIGHT_PATH_ANGLE] = t, y[0], y[1], y[2]
    out[REACHED] = 1.0 if reached else 0.0
    out[STAGE1_ASYMPTOTE] = theta_inf
    return out


@dataclass(frozen=True)
class EndOfBurn:
    """Where a propagated ascent ends."""

    time_s: float                   # cut-off or depletion
    reached_orbit: bool             # cut-off on the target energy before depletion
    delta_v_margin_ft_s: float      # ascent_model.vehicle.delta_v_margin
    perigee_nmi: float
    apogee_nmi: float
    thrust_factor: float
    mass_slug: float


@dataclass
class GuidanceStart:
    """Warm starts of the guidance's shooting from the latest propagation: the stage-1
    asymptote (rad) and the stage-2 plan (planning time, tan(theta), its rate, cut-off
    time)."""

    stage1_asymptote: float = fc.INITIAL_PITCH_ASYMPTOTE_RAD
    stage2_plan: np.ndarray | None = None

    def stage2_guess(self, t_s: float) -> np.ndarray:
        """The stage-2 plan re-expressed from ``t_s``, as the guidance re-plans."""
        if self.stage2_plan is None:
            return fc.FIRST_STAGE2_PLAN
        t_plan, a, b, t_cutoff = self.stage2_plan
        return np.array([a + b * (t_s - t_plan), b, t_cutoff])

    def advance(self, raw: np.ndarray) -> None:
        """Take the warm starts of a propagation's result (of _fly)."""
        self.stage1_asymptote = float(raw[STAGE1_ASYMPTOTE])
        if raw[PLAN_T] >= vehicle.STAGING_TIME:   # NaN (never planned) is not
            self.stage2_plan = raw[[PLAN_T, PLAN_A, PLAN_B, PLAN_CUTOFF]].copy()


def fly_ahead(t_s: float, altitude_ft: float, velocity_ft_s: float,
              flight_path_angle_rad: float, pitch_rad: float, thrust_factor: float,
              drag_factor: float, pitch_factor: float, start: GuidanceStart,
              target: vehicle.TargetOrbit = vehicle.TargetOrbit(), step_s: float = STEP_S,
              replan_s: float = REPLAN_S) -> tuple[EndOfBurn, np.ndarray]:
    """The ascent from the bus state at ``t_s`` (``pitch_rad``: the pitch the guidance
    commands, which the sensed pitch follows) with thrust, drag and true pitch scaled by
    the factors; also the raw result of _fly (its plans warm-start the next)."""
    factors = np.array([thrust_factor, drag_factor, pitch_factor])
    guesses = [base + np.array([0.0, 0.0, later_s])
               for base in (start.stage2_guess(max(t_s, vehicle.STAGING_TIME)),
                            fc.FIRST_STAGE2_PLAN)
               for later_s in SHOOTING_RETRIES_S]
    for guess in guesses:
        try:
            out = _fly(t_s, altitude_ft, velocity_ft_s, flight_path_angle_rad, pitch_rad,
                       start.stage1_asymptote, guess, factors, step_s, replan_s,
                       target.perigee_altitude_ft, target.specific_energy, BURNOUT_TIME_S)
            break
        except np.linalg.LinAlgError:
            continue
    else:
        # The guidance's shooting found no plan: the vehicle is taken to go no further.
        out = np.full(N_RESULT, np.nan)
        out[T_END], out[ALTITUDE], out[VELOCITY], out[FLIGHT_PATH_ANGLE] = \
            t_s, altitude_ft, velocity_ft_s, flight_path_angle_rad
        out[REACHED], out[STAGE1_ASYMPTOTE] = 0.0, start.stage1_asymptote
    reached = bool(out[REACHED])
    mass = vehicle.mass_at(min(out[T_END], BURNOUT_TIME_S - 1e-9)) if reached \
        else vehicle.STAGE_2.burnout_mass_slug
    perigee, apogee = vehicle.orbit_apsides(out[ALTITUDE], out[VELOCITY], out[FLIGHT_PATH_ANGLE])
    return EndOfBurn(
        time_s=float(out[T_END]), reached_orbit=reached,
        delta_v_margin_ft_s=float(vehicle.delta_v_margin(
            reached, mass, out[ALTITUDE], out[VELOCITY], thrust_factor, target.specific_energy)),
        perigee_nmi=perigee / vehicle.NAUTICAL_MILE, apogee_nmi=apogee / vehicle.NAUTICAL_MILE,
        thrust_factor=thrust_factor, mass_slug=float(mass)), out
