"""Vehicle physics of the Shuttle-class two-stage ascent, the one place it lives (units ft,
ft/s, slug, lbf, rad, s): compiled kernels over a stage's parameter array and thin Python
wrappers. Nothing here knows about faults (:mod:`ascent_model.faults`). The model, its
derivation (eq. 3.3-3.6), the vehicle data and the kernels: docs/vehicle_model.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from numba import njit

# ------------------------------------------------------------------ Earth and atmosphere
MU_EARTH = 1.4076539e16        # ft^3/s^2, Shuttle flight-software constant
EARTH_RADIUS = 20_902_900.0    # ft, spherical (Betts)
G0 = 32.174                    # ft/s^2
NAUTICAL_MILE = 6076.11549     # ft
RHO0 = 0.002378                # slug/ft^3, sea-level density (Betts)
DENSITY_SCALE_HEIGHT = 23_800.0  # ft
P0 = 2116.2                    # lbf/ft^2, sea-level pressure
#: Speed of sound (ft/s) at the ISA layer boundaries (ft), linear between them.
SOUND_SPEED_ALTITUDE = np.array([0.0, 36_089.0, 65_617.0, 104_987.0, 154_199.0, 167_323.0,
                                 232_940.0, 278_386.0])
SOUND_SPEED = np.array([1116.45, 968.08, 968.08, 994.85, 1082.0, 1082.0, 963.7, 899.2])

#: Below this speed (ft/s) the flight path angle is held (vehicle on the launch rail):
#: the gamma equation divides by v.
RAIL_SPEED = 1.0
#: Staging time (s): first-stage propellant spent (paper, section 2).
STAGING_TIME = 153.54


@njit(cache=True)
def interp(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """np.interp at one point, the same arithmetic and edge cases (numpy's
    compiled_base.c), without the arrays numba's np.interp allocates per call (the
    integrators' innermost call)."""
    n = len(xp)
    if math.isnan(x):
        return x
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    lo, hi = 0, n - 1       # the last j with xp[j] <= x
    while lo < hi:
        mid = (lo + hi + 1) >> 1
        if x >= xp[mid]:
            lo = mid
        else:
            hi = mid - 1
    j = lo
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if math.isnan(value):
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(value) and fp[j] == fp[j + 1]:
            value = fp[j]
    return value


@njit(cache=True)
def density(altitude_ft: float) -> float:
    """Exponential atmosphere (slug/ft^3)."""
    return RHO0 * math.exp(-altitude_ft / DENSITY_SCALE_HEIGHT)


@njit(cache=True)
def pressure(altitude_ft: float) -> float:
    """Ambient pressure (lbf/ft^2) with the same scale height as the density."""
    return P0 * math.exp(-altitude_ft / DENSITY_SCALE_HEIGHT)


@njit(cache=True)
def sound_speed(altitude_ft: float) -> float:
    """Speed of sound (ft/s), ISA layers, held constant above 278 kft."""
    return interp(altitude_ft, SOUND_SPEED_ALTITUDE, SOUND_SPEED)


@njit(cache=True)
def gravity(altitude_ft: float) -> float:
    """Inverse-square gravity (ft/s^2)."""
    r = EARTH_RADIUS + altitude_ft
    return MU_EARTH / (r * r)


# ------------------------------------------------------------------ vehicle data
#: Drag coefficient at zero incidence vs Mach (M-V launcher table, docs/vehicle_model.md).
CD_MACH = np.array([0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.1, 1.2, 1.4, 1.6, 1.8, 2.0, 2.5, 3.0, 3.5,
                    4.0, 5.0])
CD_ZERO = np.array([.28, .28, .28, .29, .35, .64, .67, .69, .66, .62, .58, .55, .48, .42, .38,
                    .355, .33])


@dataclass(frozen=True)
class Stage:
    """Data of one stage (with everything above it). Project choices are marked."""

    name: str
    ignition_time_s: float
    ignition_mass_slug: float
    mass_flow_slug_per_s: float     # constant within the stage (paper)
    propellant_slug: float
    vacuum_thrust_lbf: float
    nozzle_exit_area_ft2: float     # T(h) = T_vac - p(h) A_e
    reference_area_ft2: float
    drag_min_alpha_rad: float       # drag minimum at small positive alpha (paper, stage 1)
    induced_drag_per_rad2: float    # project choice
    lift_slope_per_rad: float       # project choice
    body_inertia_full: float        # slug ft^2 about the body CG, propellant full
    body_inertia_empty: float       # ... propellant spent (uniform-rod estimates)
    hinge_arm_full_ft: float        # body CG to gimbal hinge, propellant full
    hinge_arm_empty_ft: float
    cp_offset_ft: float             # centre of pressure ahead of body CG (<0: aft, stable)
    engine_mass_slug: float
    engine_arm_ft: float            # hinge to engine-bell CG
    engine_inertia: float           # slug ft^2 about the engine-bell CG
    actuator_stiffness: float       # K_torque, ft lbf / rad
    actuator_damping: float         # C_torque, ft lbf s / rad
    #: The numeric fields in declaration order, for the compiled kernels (indices below).
    params: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, 'params', np.array([getattr(self, name) for name in PARAMS]))

    @property
    def burnout_mass_slug(self) -> float:
        return self.ignition_mass_slug - self.propellant_slug


#: Names of ``Stage.params``; the kernels index it with the constants below.
PARAMS = tuple(f.name for f in fields(Stage) if f.name not in ('name', 'params'))
_P = {name: i for i, name in enumerate(PARAMS)}
(_IGNITION_TIME, _IGNITION_MASS, _MASS_FLOW, _PROPELLANT, _VACUUM_THRUST, _EXIT_AREA,
 _REFERENCE_AREA, _DRAG_MIN_ALPHA, _INDUCED_DRAG, _LIFT_SLOPE, _BODY_INERTIA_FULL,
 _BODY_INERTIA_EMPTY, _HINGE_ARM_FULL, _HINGE_ARM_EMPTY, _CP_OFFSET, _ENGINE_MASS, _ENGINE_ARM,
 _ENGINE_INERTIA, _STIFFNESS, _DAMPING) = (_P[name] for name in (
    'ignition_time_s', 'ignition_mass_slug', 'mass_flow_slug_per_s', 'propellant_slug',
    'vacuum_thrust_lbf', 'nozzle_exit_area_ft2', 'reference_area_ft2', 'drag_min_alpha_rad',
    'induced_drag_per_rad2', 'lift_slope_per_rad', 'body_inertia_full', 'body_inertia_empty',
    'hinge_arm_full_ft', 'hinge_arm_empty_ft', 'cp_offset_ft', 'engine_mass_slug',
    'engine_arm_ft', 'engine_inertia', 'actuator_stiffness', 'actuator_damping'))


def _engine(engine_mass: float, engine_arm: float, engine_inertia: float,
            mode_rad_s: float = 20.0, damping_ratio: float = 0.7) -> dict[str, float]:
    """The engine-bell fields of a Stage, with the actuator stiffness and damping that give
    the bell a mode of ``mode_rad_s`` about its hinge."""
    inertia_about_hinge = engine_inertia + engine_mass * engine_arm ** 2
    return dict(engine_mass_slug=engine_mass, engine_arm_ft=engine_arm,
                engine_inertia=engine_inertia,
                actuator_stiffness=inertia_about_hinge * mode_rad_s ** 2,
                actuator_damping=2.0 * damping_ratio * mode_rad_s * inertia_about_hinge)


_S1_MASS_FLOW = 12_159.0 / G0      # 377.9 slug/s (12,159 lb/s)

STAGE_1 = Stage(
    name='stage 1', ignition_time_s=0.0,
    ignition_mass_slug=3.2e6 / G0,                      # 3.2e6 lb lift-off weight
    mass_flow_slug_per_s=_S1_MASS_FLOW,
    propellant_slug=_S1_MASS_FLOW * STAGING_TIME,       # spent at 153.54 s
    vacuum_thrust_lbf=5.35e6, nozzle_exit_area_ft2=344.7, reference_area_ft2=1500.0,
    drag_min_alpha_rad=0.035, induced_drag_per_rad2=0.8, lift_slope_per_rad=1.5,
    body_inertia_full=2.7e8, body_inertia_empty=1.1e8,
    hinge_arm_full_ft=90.0, hinge_arm_empty_ft=80.0, cp_offset_ft=-3.0,
    **_engine(650.0, 4.0, 1.2e4),   # ~21,000 lb of engines: slug, ft, slug ft^2 (project choice)
)
#: 180,000 lb of dry first stage jettisoned at staging.
STAGE_1_JETTISON_SLUG = 180_000.0 / G0
_S2_MASS_FLOW = 3_827.0 / G0       # 118.9 slug/s, Isp 455 s at 1.74e6 lbf
STAGE_2 = Stage(
    name='stage 2', ignition_time_s=STAGING_TIME,
    ignition_mass_slug=STAGE_1.burnout_mass_slug - STAGE_1_JETTISON_SLUG,  # 1.153e6 lb
    mass_flow_slug_per_s=_S2_MASS_FLOW,
    # 230 s of propellant: the nominal cut-off leaves some reserve, which the guidance
    # spends when a fault (thrust loss) costs performance.
    propellant_slug=_S2_MASS_FLOW * 230.0,
    vacuum_thrust_lbf=1.74e6, nozzle_exit_area_ft2=100.0, reference_area_ft2=600.0,
    drag_min_alpha_rad=0.0, induced_drag_per_rad2=0.8, lift_slope_per_rad=1.0,
    body_inertia_full=4.4e7, body_inertia_empty=1.0e7,
    hinge_arm_full_ft=60.0, hinge_arm_empty_ft=50.0, cp_offset_ft=-2.0,
    **_engine(120.0, 3.0, 1.5e3),
)
#: ``Stage.params`` of both stages, row ``stage_index(t)``.
STAGES = np.array([STAGE_1.params, STAGE_2.params])


@njit(cache=True)
def stage_index(t_s: float) -> int:
    """Row of ``STAGES`` burning at vehicle time ``t_s``."""
    return 0 if t_s < STAGING_TIME else 1


def stage_at(t_s: float) -> Stage:
    """The burning stage at vehicle time ``t_s``."""
    return STAGE_1 if t_s < STAGING_TIME else STAGE_2


@njit(cache=True)
def burnout_mass(p: np.ndarray) -> float:
    """Mass (slug) at which the stage with parameters ``p`` has spent its propellant."""
    return p[_IGNITION_MASS] - p[_PROPELLANT]


@njit(cache=True)
def mass_at(t_s: float) -> float:
    """Vehicle mass (slug) at ``t_s``: constant mass flow per stage, known on board."""
    p = STAGES[stage_index(t_s)]
    return p[_IGNITION_MASS] - p[_MASS_FLOW] * (t_s - p[_IGNITION_TIME])


@njit(cache=True)
def mass_flow(p: np.ndarray) -> float:
    """Mass flow (slug/s) of the stage with parameters ``p``."""
    return p[_MASS_FLOW]


# ------------------------------------------------------------------ models (compiled kernels)
@njit(cache=True)
def _thrust(p: np.ndarray, altitude_ft: float) -> float:
    return p[_VACUUM_THRUST] - pressure(altitude_ft) * p[_EXIT_AREA]


@njit(cache=True)
def _aerodynamics(p: np.ndarray, altitude_ft: float, velocity_ft_s: float,
                  alpha_rad: float) -> tuple[float, float]:
    mach = velocity_ft_s / sound_speed(altitude_ft)
    q_area = 0.5 * density(altitude_ft) * velocity_ft_s ** 2 * p[_REFERENCE_AREA]
    cd = (interp(mach, CD_MACH, CD_ZERO)
          + p[_INDUCED_DRAG] * (alpha_rad - p[_DRAG_MIN_ALPHA]) ** 2)
    return q_area * p[_LIFT_SLOPE] * alpha_rad, q_area * cd


@njit(cache=True)
def _mass_properties(p: np.ndarray, mass_slug: float) -> tuple[float, float, float]:
    """Body mass, body inertia and hinge arm: inertia and CG move linearly with the
    propellant remaining in the stage."""
    fill = (mass_slug - burnout_mass(p)) / p[_PROPELLANT]
    return (mass_slug - p[_ENGINE_MASS],
            p[_BODY_INERTIA_EMPTY] + fill * (p[_BODY_INERTIA_FULL] - p[_BODY_INERTIA_EMPTY]),
            p[_HINGE_ARM_EMPTY] + fill * (p[_HINGE_ARM_FULL] - p[_HINGE_ARM_EMPTY]))


@njit(cache=True)
def _actuator_torque(p: np.ndarray, actuator_position_rad: float, gimbal_angle_rad: float,
                     engine_rate: float, body_rate: float) -> float:
    return (p[_STIFFNESS] * (actuator_position_rad - gimbal_angle_rad)
            - p[_DAMPING] * (engine_rate - body_rate))


@njit(cache=True)
def _pitch_moments(p: np.ndarray, mass_slug: float, lift: float, drag: float,
                   alpha_rad: float, cp_shift_ft: float = 0.0) -> tuple[float, float, float]:
    """Terms of the body's pitch equation (3.5): the aerodynamic moment (ft lbf), the
    thrust moment arm (m_b/m) l_h (ft) and the effective inertia J_b + mu l_h^2 (slug ft^2).
    ``cp_shift_ft``: the centre of pressure moved forward of the stage's (an anomaly)."""
    body_mass, body_inertia, lh = _mass_properties(p, mass_slug)
    engine_mass = p[_ENGINE_MASS]
    mu = body_mass * engine_mass / mass_slug
    moment = ((p[_CP_OFFSET] + cp_shift_ft + lh * engine_mass / mass_slug)
              * (lift * math.cos(alpha_rad) + drag * math.sin(alpha_rad)))
    return moment, body_mass / mass_slug * lh, body_inertia + mu * lh * lh


@njit(cache=True)
def _translational(p: np.ndarray, mass_slug: float, altitude_ft: float, velocity_ft_s: float,
                   flight_path_angle_rad: float, alpha_rad: float, thrust_direction_rad: float,
                   thrust_lbf: float, drag_factor: float) -> tuple[float, float, float, float]:
    m, h, v, gamma = mass_slug, altitude_ft, velocity_ft_s, flight_path_angle_rad
    lift, drag = _aerodynamics(p, h, v, alpha_rad)
    drag *= drag_factor
    weight = m * gravity(h)
    v_dot = (thrust_lbf * math.cos(thrust_direction_rad) - drag - weight * math.sin(gamma)) / m
    if v < RAIL_SPEED:
        gamma_dot = 0.0
    else:
        gamma_dot = ((thrust_lbf * math.sin(thrust_direction_rad) + lift - weight * math.cos(gamma))
                     / (m * v) + v * math.cos(gamma) / (EARTH_RADIUS + h))
    return v_dot, gamma_dot, lift, drag


@njit(cache=True)
def _flight_accelerations(p: np.ndarray, mass_slug: float, altitude_ft: float,
                          velocity_ft_s: float, flight_path_angle_rad: float,
                          gimbal_angle_rad: float, engine_rate_rad_s: float,
                          body_rate_rad_s: float, pitch_rad: float, thrust_lbf: float,
                          actuator_position_rad: float, drag_factor: float,
                          thrust_misalignment_rad: float = 0.0, cp_shift_ft: float = 0.0
                          ) -> tuple[float, float, float, float]:
    """Eq. (3.3)-(3.5) with (3.6): dv/dt, dgamma/dt, domega/dt, domega_e/dt. The two
    anomalies (0: the nominal vehicle, bit for bit): ``thrust_misalignment_rad`` tilts the
    thrust line from the engine axis in the pitch plane (about the hinge, in the sense of
    delta), ``cp_shift_ft`` moves the centre of pressure forward (docs/vehicle_model.md)."""
    m, delta, eps = mass_slug, gimbal_angle_rad, thrust_misalignment_rad
    alpha = pitch_rad - flight_path_angle_rad
    engine_dir = alpha + delta
    v_dot, gamma_dot, lift, drag = _translational(
        p, m, altitude_ft, velocity_ft_s, flight_path_angle_rad, alpha, engine_dir + eps,
        thrust_lbf, drag_factor)
    aero_moment, thrust_arm, a11 = _pitch_moments(p, m, lift, drag, alpha, cp_shift_ft)
    body_mass, _, lh = _mass_properties(p, m)
    engine_mass, le = p[_ENGINE_MASS], p[_ENGINE_ARM]
    q = _actuator_torque(p, actuator_position_rad, delta, engine_rate_rad_s, body_rate_rad_s)
    mu = body_mass * engine_mass / m
    sin_d, cos_d = math.sin(delta), math.cos(delta)
    coupling = mu * lh * le * cos_d
    a22 = p[_ENGINE_INERTIA] + mu * le * le
    # The thrust's side force on the body axis is T sin(delta + eps); on the engine axis
    # T sin(eps), whose inertial reaction the bell feels like that of lift and drag.
    b1 = (-q + aero_moment - thrust_arm * thrust_lbf * math.sin(delta + eps)
          + mu * lh * le * engine_rate_rad_s ** 2 * sin_d)
    b2 = (q + (engine_mass / m) * le * (lift * math.cos(engine_dir) + drag * math.sin(engine_dir)
                                        - thrust_lbf * math.sin(eps))
          - mu * lh * le * body_rate_rad_s ** 2 * sin_d)
    det = a11 * a22 - coupling * coupling
    return (v_dot, gamma_dot, (b1 * a22 - coupling * b2) / det, (a11 * b2 - coupling * b1) / det)


@njit(cache=True)
def _flight_accelerations_of_copies(p: np.ndarray, mass_slug: float, altitude_ft: float,
                                    velocity_ft_s: float, flight_path_angle_rad: float,
                                    gimbal_angle_rad: float, engine_rate_rad_s: float,
                                    body_rate_rad_s: float, pitch_rad: np.ndarray,
                                    thrust_lbf: np.ndarray, actuator_position_rad: float,
                                    drag_factor: np.ndarray) -> np.ndarray:
    out = np.empty((len(pitch_rad), 3))
    for k in range(len(pitch_rad)):
        v_dot, gamma_dot, omega_dot, _ = _flight_accelerations(
            p, mass_slug, altitude_ft, velocity_ft_s, flight_path_angle_rad,
            gimbal_angle_rad, engine_rate_rad_s, body_rate_rad_s, pitch_rad[k],
            thrust_lbf[k], actuator_position_rad, drag_factor[k])
        out[k, 0], out[k, 1], out[k, 2] = v_dot, gamma_dot, omega_dot
    return out


# ------------------------------------------------------------------ models (Python interface)
def flight_accelerations_of_copies(x: FlightInputs, pitch_rad: np.ndarray,
                                   thrust_lbf: np.ndarray,
                                   drag_factor: np.ndarray) -> np.ndarray:
    """(k, 3): dv/dt, dgamma/dt, domega/dt of k copies of ``x`` that differ only in pitch,
    thrust and drag factor (arrays of length k): a predictor's model copies in one call."""
    return _flight_accelerations_of_copies(
        stage_at(x.t_s).params, x.mass_slug, x.altitude_ft, x.velocity_ft_s,
        x.flight_path_angle_rad, x.gimbal_angle_rad, x.engine_rate_rad_s, x.body_rate_rad_s,
        np.asarray(pitch_rad, dtype=float), np.asarray(thrust_lbf, dtype=float),
        x.actuator_position_rad, np.asarray(drag_factor, dtype=float))


def thrust(stage: Stage, altitude_ft: float) -> float:
    """Nominal thrust (lbf) F_T(h, t), eq. (3.9): vacuum thrust less ambient pressure."""
    return _thrust(stage.params, altitude_ft)


def aerodynamics(stage: Stage, altitude_ft: float, velocity_ft_s: float,
                 alpha_rad: float) -> tuple[float, float]:
    """Lift and drag (lbf) from altitude, speed and angle of attack."""
    return _aerodynamics(stage.params, altitude_ft, velocity_ft_s, alpha_rad)


@dataclass(frozen=True)
class MassProperties:
    """Mass, inertia and geometry at one instant (slug, slug ft^2, ft)."""

    mass: float
    body_mass: float
    body_inertia: float
    hinge_arm: float
    engine_mass: float
    engine_arm: float
    engine_inertia: float


def mass_properties(stage: Stage, mass_slug: float) -> MassProperties:
    """Inertia and CG move linearly with the propellant remaining in the stage."""
    body_mass, body_inertia, hinge_arm = _mass_properties(stage.params, mass_slug)
    return MassProperties(
        mass=mass_slug, body_mass=body_mass, body_inertia=body_inertia, hinge_arm=hinge_arm,
        engine_mass=stage.engine_mass_slug, engine_arm=stage.engine_arm_ft,
        engine_inertia=stage.engine_inertia)


def actuator_torque(stage: Stage, actuator_position_rad: float, gimbal_angle_rad: float,
                    engine_rate: float, body_rate: float) -> float:
    """Gimbal actuator torque Q (ft lbf) on the engine bell, eq. (3.6) as read in the docs."""
    return _actuator_torque(stage.params, actuator_position_rad, gimbal_angle_rad, engine_rate,
                            body_rate)


@dataclass(frozen=True)
class FlightInputs:
    """What the flight-dynamics equations need at one instant (bus units)."""

    t_s: float
    mass_slug: float
    altitude_ft: float
    velocity_ft_s: float
    flight_path_angle_rad: float
    gimbal_angle_rad: float
    engine_rate_rad_s: float
    body_rate_rad_s: float
    pitch_rad: float
    thrust_lbf: float
    actuator_position_rad: float
    drag_factor: float = 1.0        # D_f / D, eq. (3.15)


@dataclass(frozen=True)
class FlightAccelerations:
    """dv/dt (ft/s^2), dgamma/dt (rad/s), domega/dt and domega_e/dt (rad/s^2)."""

    velocity_rate: float
    flight_path_angle_rate: float
    body_accel: float
    engine_accel: float


def translational_accelerations(stage: Stage, mass_slug: float, altitude_ft: float,
                                velocity_ft_s: float, flight_path_angle_rad: float,
                                alpha_rad: float, thrust_direction_rad: float,
                                thrust_lbf: float, drag_factor: float = 1.0
                                ) -> tuple[float, float, float, float]:
    """Eq. (3.3), (3.4): dv/dt (ft/s^2), dgamma/dt (rad/s), and the lift and drag (lbf).

    ``thrust_direction_rad`` is alpha + delta, the thrust angle from the velocity."""
    return _translational(stage.params, mass_slug, altitude_ft, velocity_ft_s,
                          flight_path_angle_rad, alpha_rad, thrust_direction_rad, thrust_lbf,
                          drag_factor)


def flight_accelerations(x: FlightInputs) -> FlightAccelerations:
    """Eq. (3.3)-(3.5) with (3.6): the accelerations F_A of (3.7) plus the engine's."""
    return FlightAccelerations(*_flight_accelerations(
        stage_at(x.t_s).params, x.mass_slug, x.altitude_ft, x.velocity_ft_s,
        x.flight_path_angle_rad, x.gimbal_angle_rad, x.engine_rate_rad_s, x.body_rate_rad_s,
        x.pitch_rad, x.thrust_lbf, x.actuator_position_rad, x.drag_factor))


@njit(cache=True)
def downrange_rate(altitude_ft: float, velocity_ft_s: float, flight_path_angle_rad: float) -> float:
    """dkappa/dt (rad/s)."""
    return velocity_ft_s * math.cos(flight_path_angle_rad) / (EARTH_RADIUS + altitude_ft)


# ------------------------------------------------------------------ orbits
@njit(cache=True)
def orbital_energy(altitude_ft: float, velocity_ft_s: float) -> float:
    """Specific orbital energy v^2/2 - mu/r (ft^2/s^2)."""
    return 0.5 * velocity_ft_s ** 2 - MU_EARTH / (EARTH_RADIUS + altitude_ft)


@njit(cache=True)
def propellant_delta_v(p: np.ndarray, mass_slug: float, altitude_ft: float,
                       thrust_factor: float) -> float:
    """Ideal (rocket-equation) delta-v (ft/s) of the propellant left in the stage with
    parameters ``p`` at ``mass_slug``, its thrust scaled by ``thrust_factor`` (a thrust
    loss lowers the exhaust speed: the mass flow is constant)."""
    exhaust_speed = _thrust(p, altitude_ft) * thrust_factor / p[_MASS_FLOW]
    return exhaust_speed * math.log(mass_slug / burnout_mass(p))


@njit(cache=True)
def speed_short_of_energy(altitude_ft: float, velocity_ft_s: float, energy: float) -> float:
    """The speed (ft/s, negative) missing at ``altitude_ft`` for the specific orbital
    energy ``energy``: v - sqrt(2 (energy + mu / r))."""
    return velocity_ft_s - math.sqrt(2.0 * (energy + MU_EARTH / (EARTH_RADIUS + altitude_ft)))


@njit(cache=True)
def delta_v_margin(reached_energy: bool, mass_slug: float, altitude_ft: float,
                   velocity_ft_s: float, thrust_factor: float, energy: float) -> float:
    """The delta-v margin (ft/s) at the end of the last stage's burn: at cut-off on the
    target energy the ideal delta-v of the propellant left (>= 0), at propellant
    depletion the speed missing for the target energy (< 0)."""
    if reached_energy:
        return propellant_delta_v(STAGES[1], mass_slug, altitude_ft, thrust_factor)
    return speed_short_of_energy(altitude_ft, velocity_ft_s, energy)


def orbit_apsides(altitude_ft: float, velocity_ft_s: float,
                  flight_path_angle_rad: float) -> tuple[float, float]:
    """Perigee and apogee altitudes (ft) of the Keplerian orbit through a state."""
    r = EARTH_RADIUS + altitude_ft
    energy = orbital_energy(altitude_ft, velocity_ft_s)
    ang_mom = r * velocity_ft_s * math.cos(flight_path_angle_rad)
    a = -MU_EARTH / (2.0 * energy)
    e = math.sqrt(max(0.0, 1.0 - ang_mom ** 2 / (MU_EARTH * a)))
    return a * (1.0 - e) - EARTH_RADIUS, a * (1.0 + e) - EARTH_RADIUS


@dataclass(frozen=True)
class TargetOrbit:
    """Insertion at perigee of an equatorial orbit (ft, ft/s)."""

    perigee_altitude_ft: float = 80.0 * NAUTICAL_MILE
    apogee_altitude_ft: float = 150.0 * NAUTICAL_MILE

    @property
    def semi_major_axis_ft(self) -> float:
        return EARTH_RADIUS + 0.5 * (self.perigee_altitude_ft + self.apogee_altitude_ft)

    @property
    def specific_energy(self) -> float:
        """ft^2/s^2."""
        return -MU_EARTH / (2.0 * self.semi_major_axis_ft)

