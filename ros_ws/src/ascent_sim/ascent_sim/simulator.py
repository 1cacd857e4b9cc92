"""The ascent simulation (truth model): integrates the vehicle physics under the closed-loop
GN&C with seeded faults and anomalies and produces every bus channel at the 0.1 s sample
instants (:func:`simulate`). The sampled-data structure, the integrator and its measured
accuracy and cost: docs/vehicle_model.md, "Integration".
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from ascent_model import anomalies, faults, jit, vehicle
from ascent_sim import flight_control
from ascent_sim.sensors import SensorSuite, with_accelerometer_bias
from ascent_sim.scenario import Scenario
from ivhm_common import bus

jit.drop_stale_cache(__file__, vehicle, faults, anomalies)

# Truth state vector: the bus state (3.1) with the *true* pitch, plus mass and actuator.
KAPPA, H, V, GAMMA, DELTA, OMEGA_E, OMEGA, THETA, MASS, X_ACT = range(10)
N_STATES = 10
#: Largest RK4 step (s): the 20 rad/s engine-bell mode is resolved (|h lambda| = 0.2).
STEP_S = 0.01
#: Reference integrator (DOP853) tolerances; absolute per state (rad, ft, ft/s, rad, rad,
#: rad/s, rad/s, rad, slug, rad).
ATOL = np.array([1e-12, 1e-6, 1e-8, 1e-12, 1e-12, 1e-12, 1e-12, 1e-12, 1e-6, 1e-12])
RTOL = 1e-10
#: The anomalies the equations of motion feel (rows 4, 5 of the integrator's profiles).
DYNAMIC_ANOMALIES = (anomalies.THRUST_MISALIGNMENT, anomalies.CENTER_OF_PRESSURE_SHIFT)
#: Events ending a propagation (0: none), and their names per stage (rows of vehicle.STAGES).
_NO_EVENT, _PROPELLANT_SPENT, _CUTOFF = range(3)
_EVENT_NAMES = ((None, 'staging', 'cutoff'), (None, 'burnout', 'cutoff'))
#: The rows of vehicle.STAGES, sliced once rather than per propagation.
_STAGE_PARAMS = tuple(vehicle.STAGES)


@dataclass
class BusSample:
    """One bus sample: the three vehicle-bus topics at ``t_s`` (values in contract order)."""

    t_s: float
    state: tuple[float, ...]
    accel: tuple[float, ...]
    servo: tuple[float, float]


@dataclass
class FlightData:
    """A whole flight: every bus channel at every sample, plus truth for checking."""

    scenario: Scenario
    t: np.ndarray                 # (n,) s
    state: np.ndarray             # (n, 8) bus.STATE_CHANNELS (pitch as sensed)
    accel: np.ndarray             # (n, 3) bus.ACCEL_CHANNELS
    servo: np.ndarray             # (n, 2) bus.SERVO_CHANNELS
    true_pitch: np.ndarray        # (n,) rad
    mass: np.ndarray              # (n,) slug
    fault: np.ndarray             # (n, 4) seeded faults, percent
    staging_time_s: float | None
    cutoff_time_s: float | None
    final_state: np.ndarray       # truth state at the end (cut-off or duration)
    events: list[str] = field(default_factory=list)

    def channel(self, name: str) -> np.ndarray:
        """A bus channel by its contract name."""
        for names, data in ((bus.STATE_CHANNELS, self.state), (bus.ACCEL_CHANNELS, self.accel),
                            (bus.SERVO_CHANNELS, self.servo)):
            if name in names:
                return data[:, names.index(name)]
        raise KeyError(f'no bus channel {name!r}')

    @property
    def final_orbit_nmi(self) -> tuple[float, float]:
        """Perigee and apogee altitudes (nmi) of the orbit through the final state."""
        y = self.final_state
        perigee, apogee = vehicle.orbit_apsides(y[H], y[V], y[GAMMA])
        return perigee / vehicle.NAUTICAL_MILE, apogee / vehicle.NAUTICAL_MILE


# ------------------------------------------------------------------ compiled integration
@njit(cache=True)
def _derivatives(t: float, y: np.ndarray, servo_command: float, p: np.ndarray,
                 profiles: np.ndarray) -> np.ndarray:
    """dy/dt of the truth state with the stage of parameters ``p`` burning and the seeded
    faults ``profiles`` (rows bus.VEHICLE_FAULTS, then DYNAMIC_ANOMALIES: value, onset, ramp)."""
    thrust_loss = faults.profile_value(profiles[0, 0], profiles[0, 1], profiles[0, 2], t)
    drag_increase = faults.profile_value(profiles[1, 0], profiles[1, 1], profiles[1, 2], t)
    gimbal_sluggishness = faults.profile_value(profiles[2, 0], profiles[2, 1], profiles[2, 2], t)
    misalignment_deg = faults.profile_value(profiles[4, 0], profiles[4, 1], profiles[4, 2], t)
    cp_shift_ft = faults.profile_value(profiles[5, 0], profiles[5, 1], profiles[5, 2], t)
    thrust = faults.faulty_thrust(vehicle._thrust(p, y[H]), thrust_loss)
    v_dot, gamma_dot, body_accel, engine_accel = vehicle._flight_accelerations(
        p, y[MASS], y[H], y[V], y[GAMMA], y[DELTA], y[OMEGA_E], y[OMEGA], y[THETA], thrust,
        y[X_ACT], faults.drag_factor(drag_increase), misalignment_deg * anomalies.DEG,
        cp_shift_ft)
    kappa_dot = vehicle.downrange_rate(y[H], y[V], y[GAMMA])
    dy = np.empty(10)
    dy[KAPPA] = kappa_dot
    dy[H] = y[V] * math.sin(y[GAMMA])
    dy[V] = v_dot
    dy[GAMMA] = gamma_dot
    dy[DELTA] = y[OMEGA_E] - y[OMEGA]
    dy[OMEGA_E] = engine_accel
    dy[OMEGA] = body_accel
    dy[THETA] = y[OMEGA] - kappa_dot
    dy[MASS] = -vehicle.mass_flow(p)
    dy[X_ACT] = faults.servo_bandwidth(gimbal_sluggishness) * (servo_command - y[X_ACT])
    return dy


@njit(cache=True)
def _rk4_step(t: float, y: np.ndarray, h: float, u: float, p: np.ndarray,
              profiles: np.ndarray) -> np.ndarray:
    k1 = _derivatives(t, y, u, p, profiles)
    k2 = _derivatives(t + 0.5 * h, y + 0.5 * h * k1, u, p, profiles)
    k3 = _derivatives(t + 0.5 * h, y + 0.5 * h * k2, u, p, profiles)
    k4 = _derivatives(t + h, y + h * k3, u, p, profiles)
    return y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True)
def _event_function(event: int, y: np.ndarray, p: np.ndarray, target_energy: float) -> float:
    """Zero at the event; positive before it (propellant left, energy short of the target)."""
    if event == _PROPELLANT_SPENT:
        return y[MASS] - vehicle.burnout_mass(p)
    return target_energy - vehicle.orbital_energy(y[H], y[V])


@njit(cache=True)
def _locate(event: int, t: float, y: np.ndarray, h: float, u: float, p: np.ndarray,
            profiles: np.ndarray, target_energy: float) -> float:
    """The step s in (0, h] whose RK4 step from (t, y) ends on the event: Illinois
    regula falsi, to the last bits of s."""
    a, b = 0.0, h
    ga = _event_function(event, y, p, target_energy)
    gb = _event_function(event, _rk4_step(t, y, b, u, p, profiles), p, target_energy)
    side = 0
    for _ in range(100):
        s = b - gb * (b - a) / (gb - ga)
        if not a < s < b:
            s = 0.5 * (a + b)
        gs = _event_function(event, _rk4_step(t, y, s, u, p, profiles), p, target_energy)
        if gs > 0.0:
            a, ga = s, gs
            if side == -1:
                gb *= 0.5
            side = -1
        else:
            b, gb = s, gs
            if side == 1:
                ga *= 0.5
            side = 1
        if gs == 0.0 or b - a <= 4e-16 * (t + h):
            break
    return b


@njit(cache=True)
def _propagate(t0: float, y0: np.ndarray, t1: float, u: float, p: np.ndarray,
               profiles: np.ndarray, target_energy: float, watch_cutoff: bool
               ) -> tuple[float, np.ndarray, int]:
    """RK4 from t0 to t1 in equal steps of at most STEP_S, stopping at the first event."""
    n = max(1, int(math.ceil((t1 - t0) / STEP_S - 1e-9)))
    h = (t1 - t0) / n
    y = y0.copy()
    for i in range(n):
        t = t0 + i * h
        y_next = _rk4_step(t, y, h, u, p, profiles)
        first, s_first = _NO_EVENT, h
        for event in (_PROPELLANT_SPENT, _CUTOFF):
            if event == _CUTOFF and not watch_cutoff:
                continue
            if _event_function(event, y_next, p, target_energy) <= 0.0:
                s = _locate(event, t, y, h, u, p, profiles, target_energy)
                if first == _NO_EVENT or s < s_first:
                    first, s_first = event, s
        if first != _NO_EVENT:
            return t + s_first, _rk4_step(t, y, s_first, u, p, profiles), first
        y = y_next
    return t1, y, _NO_EVENT


class TruthDynamics:
    """The simulated vehicle's equations of motion with the scenario's faults."""

    def __init__(self, scenario: Scenario, target: vehicle.TargetOrbit = vehicle.TargetOrbit(),
                 reference: bool = False):
        self.target = target
        self._target_energy = target.specific_energy
        self.reference = reference
        self._profiles = scenario.vehicle_profiles
        dynamic = tuple(scenario.anomaly(kind) for kind in DYNAMIC_ANOMALIES)
        self._profile_array = np.array([(p.value, p.onset_s, p.ramp_s)
                                        for p in self._profiles + dynamic], dtype=float)
        # Where a profile has a corner: the integration restarts there.
        self._breakpoints = sorted({t for p in self._profiles + dynamic if p.value != 0.0
                                    for t in (p.onset_s, p.settled_s)})

    def fault_vector(self, t: float) -> tuple[float, float, float, float]:
        return tuple(p.at(t) for p in self._profiles)

    def rhs(self, t: float, y: np.ndarray, servo_command: float) -> np.ndarray:
        """dy/dt at ``t`` with the stage burning at ``t``."""
        return _derivatives(t, np.asarray(y, dtype=float), servo_command,
                            vehicle.stage_at(t).params, self._profile_array)

    def accelerations(self, t: float, y: np.ndarray) -> vehicle.FlightAccelerations:
        dy = self.rhs(t, y, 0.0).tolist()
        return vehicle.FlightAccelerations(velocity_rate=dy[V], flight_path_angle_rate=dy[GAMMA],
                                           body_accel=dy[OMEGA], engine_accel=dy[OMEGA_E])

    def propagate(self, t0: float, y0: np.ndarray, t1: float, servo_command: float,
                  stop_at_cutoff: bool = True, stage: int | None = None
                  ) -> tuple[float, np.ndarray, str | None]:
        """Integrate from t0 to t1 with the servo command held; stops early when the
        stage's propellant is spent ('staging' in stage 1, the state before jettison;
        'burnout' in stage 2) or at cut-off ('cutoff'). ``stage`` is the row of
        vehicle.STAGES burning (default: the one at t0)."""
        stage = vehicle.stage_index(t0) if stage is None else stage
        p = _STAGE_PARAMS[stage]
        watch_cutoff = stop_at_cutoff and stage == 1
        y = np.asarray(y0, dtype=float)
        t = t0
        for t_end in [b for b in self._breakpoints if t0 < b < t1] + [t1]:
            if self.reference:
                t, y, event = self._propagate_reference(t, y, t_end, servo_command, p, watch_cutoff)
            else:
                t, y, event = _propagate(t, y, t_end, servo_command, p, self._profile_array,
                                         self._target_energy, watch_cutoff)
            if event != _NO_EVENT:
                return t, y, _EVENT_NAMES[stage][event]
        return t1, y, None

    def _propagate_reference(self, t0: float, y0: np.ndarray, t1: float, u: float,
                             p: np.ndarray, watch_cutoff: bool) -> tuple[float, np.ndarray, int]:
        target_energy = self.target.specific_energy

        def event(kind: int, direction: int):
            def g(t, y):
                return _event_function(kind, y, p, target_energy)
            g.terminal, g.direction = True, direction
            return g
        kinds = [_PROPELLANT_SPENT] + ([_CUTOFF] if watch_cutoff else [])
        sol = solve_ivp(lambda t, y: _derivatives(t, y, u, p, self._profile_array), (t0, t1), y0,
                        method='DOP853', rtol=RTOL, atol=ATOL,
                        events=[event(kind, -1) for kind in kinds])
        if not sol.success:
            raise RuntimeError(f'integration failed at t = {sol.t[-1]:.3f} s: {sol.message}')
        for kind, t_ev, y_ev in zip(kinds, sol.t_events, sol.y_events):
            if len(t_ev):
                return float(t_ev[0]), y_ev[0].copy(), kind
        return t1, sol.y[:, -1].copy(), _NO_EVENT


def initial_state() -> np.ndarray:
    """On the pad at lift-off: vertical, at rest, full first stage."""
    y = np.zeros(N_STATES)
    y[GAMMA] = y[THETA] = 0.5 * math.pi
    y[MASS] = vehicle.STAGE_1.ignition_mass_slug
    return y


def simulate(scenario: Scenario, duration_s: float | None = None,
             on_sample: Callable[[BusSample], None] | None = None,
             sample_interval_s: float = bus.SAMPLE_INTERVAL_S, reference: bool = False
             ) -> FlightData:
    """Fly the scenario to engine cut-off, or to ``duration_s`` (or the scenario's
    duration) if that comes first. ``on_sample`` is called with each bus sample as soon
    as it exists (the simulator node publishes from it). ``reference`` integrates with
    the reference integrator (see TruthDynamics)."""
    end_s = duration_s if duration_s is not None else scenario.duration_s
    end_s = math.inf if end_s is None else end_s
    dynamics = TruthDynamics(scenario, reference=reference)
    guidance = flight_control.AscentGuidance(dynamics.target)
    controller = flight_control.PitchController(sample_interval_s)
    sensors = (SensorSuite(scenario.noise_grade, scenario.noise_scale, scenario.noise_seed)
               if scenario.noise_seed is not None else None)
    accel_bias = scenario.anomaly(anomalies.ACCELEROMETER_BIAS)

    rows: dict[str, list] = {k: [] for k in ('t', 'state', 'accel', 'servo', 'pitch', 'mass', 'fault')}
    y = initial_state()
    staging_time = cutoff_time = None
    stage = vehicle.stage_index(0.0)
    events: list[str] = []
    k = 0
    while True:
        t = k * sample_interval_s
        if t > end_s + 1e-9:
            break
        f = dynamics.fault_vector(t)
        acc = dynamics.accelerations(t, y)
        # Python floats: the same values, cheaper per-sample arithmetic than numpy scalars.
        kappa, h, v, gamma, delta, omega_e, omega, theta, mass, x_act = y.tolist()
        pitch_sensed = faults.sensed_pitch(theta, f[3])
        kappa_dot = vehicle.downrange_rate(h, v, gamma)
        x_d = controller.servo_command(t, h, v, gamma, guidance.pitch_command(t, h, v, gamma),
                                       pitch_sensed, omega - kappa_dot)
        state = [kappa, h, v, gamma, delta, omega_e, omega, pitch_sensed]
        accel = [acc.velocity_rate, acc.flight_path_angle_rate, acc.body_accel]
        servo = [x_act, x_d]
        if sensors is not None:   # the GN&C above flies on the true (noise-free) values
            state, accel, servo = sensors.measure(state, accel, servo)
        if accel_bias.value != 0.0:
            accel = with_accelerometer_bias(accel, accel_bias.at(t))
        for key, value in (('t', t), ('state', state), ('accel', accel), ('servo', servo),
                           ('pitch', theta), ('mass', mass), ('fault', f)):
            rows[key].append(value)
        if on_sample is not None:
            on_sample(BusSample(t, tuple(state), tuple(accel), tuple(servo)))

        t_next = min((k + 1) * sample_interval_s, end_s)
        if t_next <= t:
            break
        t_cur = t
        while t_cur < t_next:
            t_cur, y, event = dynamics.propagate(t_cur, y, t_next, x_d, stage=stage)
            if event == 'staging':
                staging_time = t_cur
                stage = vehicle.stage_index(vehicle.STAGING_TIME)
                events.append(f'staging at {t_cur:.3f} s')
                y[MASS] -= vehicle.STAGE_1_JETTISON_SLUG
            elif event in ('cutoff', 'burnout'):
                cutoff_time = t_cur
                events.append(f'engine cut-off at {t_cur:.3f} s'
                              + (' (propellant depleted)' if event == 'burnout' else ''))
                break
        if cutoff_time is not None or t_next >= end_s:
            break
        k += 1

    return FlightData(
        scenario=scenario, t=np.array(rows['t']), state=np.array(rows['state']),
        accel=np.array(rows['accel']), servo=np.array(rows['servo']),
        true_pitch=np.array(rows['pitch']), mass=np.array(rows['mass']),
        fault=np.array(rows['fault']), staging_time_s=staging_time, cutoff_time_s=cutoff_time,
        final_state=y, events=events)
