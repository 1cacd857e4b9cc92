"""The ascent simulator against independent expectations: the paper's numbers (staging
time, cut-off, target orbit, Fig. 2 trace ranges), Keplerian invariants of a coasting
vehicle, mass balance, and the bus accelerations as true derivatives of the bus state.

Every constant below is restated from the public vehicle data (docs/vehicle_model.md) and the paper, not imported from
the code under test; a test checks the code's constants against them once."""
from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import SCENARIOS
from ascent_model import faults, vehicle
from ascent_sim.scenario import load_scenario, parse_scenario
from ascent_sim.simulator import (DELTA, GAMMA, H, KAPPA, MASS, N_STATES, OMEGA, OMEGA_E, THETA,
                                  V, X_ACT, TruthDynamics, initial_state, simulate)



# Public Shuttle data (docs/vehicle_model.md)
MU = 1.4076539e16            # ft^3/s^2
R_EARTH = 20_902_900.0       # ft
G0 = 32.174                  # ft/s^2
NMI = 6076.11549             # ft
LIFTOFF_WEIGHT_LB = 3.2e6
STAGE1_FLOW_LB_S = 12_159.0
STAGE2_FLOW_LB_S = 3_827.0
JETTISON_LB = 180_000.0
STAGE2_IGNITION_WEIGHT_LB = 1.153e6
# The paper
STAGING_S = 153.54
CUTOFF_S = 370.0
PERIGEE_NMI, APOGEE_NMI = 80.0, 150.0
SAMPLE_S = 0.1


def apsides_nmi(h_ft: float, v_ft_s: float, gamma_rad: float) -> tuple[float, float]:
    """Perigee and apogee altitudes (nmi) from the conic equation r = p / (1 + e cos nu):
    semi-latus rectum p = H^2/mu from the angular momentum H = r v cos(gamma), and the
    eccentricity from the vis-viva energy, e^2 = 1 + 2 eps H^2 / mu^2."""
    r = R_EARTH + h_ft
    energy = 0.5 * v_ft_s ** 2 - MU / r
    ang_mom = r * v_ft_s * math.cos(gamma_rad)
    p = ang_mom ** 2 / MU
    e = math.sqrt(1.0 + 2.0 * energy * ang_mom ** 2 / MU ** 2)
    return (p / (1.0 + e) - R_EARTH) / NMI, (p / (1.0 - e) - R_EARTH) / NMI


def sample(flight, t_s: float) -> int:
    k = int(round(t_s / SAMPLE_S))
    assert flight.t[k] == pytest.approx(t_s, abs=1e-9)
    return k


@pytest.fixture(scope='module')
def nominal():
    return simulate(load_scenario(SCENARIOS / 'nominal.yaml'))


@pytest.fixture(scope='module')
def paper():
    return simulate(load_scenario(SCENARIOS / 'paper.yaml'))


# ------------------------------------------------------------------ constants, helper
def test_code_constants_are_the_documented_ones():
    assert vehicle.MU_EARTH == MU
    assert vehicle.EARTH_RADIUS == R_EARTH
    assert vehicle.NAUTICAL_MILE == NMI
    assert vehicle.STAGING_TIME == STAGING_S


def test_apsides_helper_reproduces_the_published_insertion_state():
    # Insertion at perigee, 486,089 ft, 25,780 ft/s, gamma 0 -> 80 x 150 nmi.
    perigee, apogee = apsides_nmi(486_089.0, 25_780.0, 0.0)
    assert perigee == pytest.approx(80.0, abs=0.01)
    assert apogee == pytest.approx(150.0, abs=0.1)


# ------------------------------------------------------------------ 1. nominal flight
def test_nominal_staging_time(nominal):
    assert nominal.staging_time_s == pytest.approx(STAGING_S, abs=1e-6)


def test_nominal_cutoff_time(nominal):
    assert nominal.cutoff_time_s is not None
    assert nominal.cutoff_time_s == pytest.approx(CUTOFF_S, abs=5.0)
    assert not any('depleted' in e for e in nominal.events)   # guidance cut-off, not burnout


@pytest.mark.parametrize('flight_name', ['nominal', 'paper'])
def test_final_orbit_is_80_by_150_nmi(flight_name, request):
    flight = request.getfixturevalue(flight_name)
    y = flight.final_state
    perigee, apogee = apsides_nmi(y[H], y[V], y[GAMMA])
    assert perigee == pytest.approx(PERIGEE_NMI, abs=2.0)
    assert apogee == pytest.approx(APOGEE_NMI, abs=5.0)
    # The code's own apsides agree with the closed form above.
    code_perigee, code_apogee = flight.final_orbit_nmi
    assert code_perigee == pytest.approx(perigee, abs=1e-6)
    assert code_apogee == pytest.approx(apogee, abs=1e-6)


# ------------------------------------------------------------------ 2. stage-1 traces (Fig. 2)
def test_first_stage_values_near_50_s_in_fig2_ranges(nominal):
    # Fig. 2 shows ~1.0 rad and ~1.1 rad at 50 s: a gentle pitch-over, not a steep one.
    k = sample(nominal, 50.0)
    assert 0.8 <= nominal.channel('flight_path_angle')[k] <= 1.45
    assert 0.9 <= nominal.channel('pitch')[k] <= 1.5


def test_first_stage_values_near_150_s_in_fig2_ranges(nominal):
    k = sample(nominal, 150.0)
    assert 1e5 <= nominal.channel('altitude')[k] <= 2.6e5
    assert 6000.0 <= nominal.channel('velocity')[k] <= 9500.0
    assert 0.2 <= nominal.channel('flight_path_angle')[k] <= 0.6
    assert 0.4 <= nominal.channel('pitch')[k] <= 0.85


def test_first_stage_gimbal_within_fig2_ranges(nominal):
    stage1 = nominal.t < nominal.staging_time_s
    command = nominal.channel('servo_command')[stage1]
    assert np.max(np.abs(command)) <= 0.05
    after_20 = stage1 & (nominal.t >= 20.0)
    gimbal = nominal.channel('gimbal_angle')[after_20]
    assert np.max(np.abs(gimbal)) < 0.05
    assert np.max(np.abs(gimbal)) > 1e-4     # the engine does steer: not a vacuous bound


def test_first_stage_altitude_and_velocity_increase(nominal):
    stage1 = nominal.t < nominal.staging_time_s
    assert np.all(np.diff(nominal.channel('altitude')[stage1]) > 0.0)
    assert np.all(np.diff(nominal.channel('velocity')[stage1]) > 0.0)


def test_first_stage_flight_path_angle_and_pitch_fall_smoothly(nominal):
    # Fig. 2: from the end of the pitch-over to staging both curves only fall (~1.2 -> ~0.4
    # and ~1.4 -> ~0.6 rad), no dip and climb back.
    after_pitch_over = (nominal.t >= 20.0) & (nominal.t < nominal.staging_time_s)
    gamma = nominal.channel('flight_path_angle')[after_pitch_over]
    pitch = nominal.channel('pitch')[after_pitch_over]
    assert np.all(np.diff(gamma) < 0.0) and np.all(np.diff(pitch) < 0.0)
    assert gamma[0] > 1.2 and pitch[0] > 1.3
    assert gamma[-1] < 0.6 and pitch[-1] < 0.7


# ------------------------------------------------------------------ 3. paper scenario
def test_paper_staging_and_cutoff(paper):
    assert paper.staging_time_s == pytest.approx(STAGING_S, abs=1e-6)
    assert paper.cutoff_time_s == pytest.approx(CUTOFF_S, abs=5.0)


def test_paper_true_pitch_is_sensed_pitch_times_1_005(paper):
    sensed = paper.channel('pitch')
    np.testing.assert_allclose(paper.true_pitch, 1.005 * sensed, rtol=1e-15, atol=0.0)
    stage1 = paper.t < paper.staging_time_s     # pitch 1.57 -> ~0.6 rad (crosses 0 in stage 2)
    assert np.min(np.abs(paper.true_pitch - sensed)[stage1]) > 2e-3


def test_paper_velocity_at_150_s_lower_by_a_plausible_margin(nominal, paper):
    """To first order the 1 % thrust loss costs 0.01 * integral of T cos(alpha + delta)/m
    and the 4 % drag increase 0.04 * integral of D/m, both along the nominal trajectory
    (evaluated here with the documented thrust and aerodynamic models). The guidance then
    keeps the staging flight path angle for a slower vehicle, which costs some more gravity
    loss: the actual loss is accepted between 0.8 and 1.5 times the first-order one."""
    k150 = sample(nominal, 150.0)
    thrust_acc, drag_acc = [], []
    for k in range(k150 + 1):
        t = nominal.t[k]
        stage = vehicle.stage_at(t)
        h, v, gamma = (nominal.channel(c)[k] for c in ('altitude', 'velocity', 'flight_path_angle'))
        alpha = nominal.true_pitch[k] - gamma
        _, drag = vehicle.aerodynamics(stage, h, v, alpha)
        thrust_acc.append(vehicle.thrust(stage, h) * math.cos(alpha + nominal.channel('gimbal_angle')[k])
                          / nominal.mass[k])
        drag_acc.append(drag / nominal.mass[k])
    first_order = 0.01 * np.trapezoid(thrust_acc, dx=SAMPLE_S) + 0.04 * np.trapezoid(drag_acc, dx=SAMPLE_S)
    loss = nominal.channel('velocity')[k150] - paper.channel('velocity')[sample(paper, 150.0)]
    assert 100.0 < first_order < 200.0       # ~1 % of ~11,000 ft/s plus 4 % of ~900 ft/s
    assert 0.8 * first_order <= loss <= 1.5 * first_order
    # ...and the paper flight is lower as well.
    assert paper.channel('altitude')[k150] < nominal.channel('altitude')[k150]


# ------------------------------------------------------------------ 4. integrator: reference
@pytest.fixture(scope='module')
def paper_reference():
    """The paper flight integrated by scipy's DOP853 at rtol 1e-10 (the integrator the
    compiled RK4 replaced), same equations, same closed loop."""
    return simulate(load_scenario(SCENARIOS / 'paper.yaml'), reference=True)


#: Bus channels that follow the trajectory, and those of the 20 rad/s engine-bell mode that
#: every held servo command and the thrust jump at staging excite.
TRAJECTORY_CHANNELS = ('downrange_angle', 'altitude', 'velocity', 'flight_path_angle', 'pitch',
                       'velocity_rate', 'flight_path_angle_rate')
ENGINE_MODE_CHANNELS = ('gimbal_angle', 'engine_rate', 'body_rate', 'body_accel',
                        'actuator_position', 'servo_command')


def test_fast_integrator_matches_the_dop853_reference(paper, paper_reference):
    """Every channel within a fraction of its largest magnitude over the flight: 1e-7 for
    the trajectory (the RK4 step of 0.01 s leaves ~1e-10; the closed loop amplifies that
    where a guidance re-plan converges a little differently, to a few 1e-8 in the flight
    path angle rate), 1e-4 for the engine-bell mode (|h lambda| = 0.2 per RK4 step; the
    largest deviation is just after staging, ~1e-5) and for the flight path angle channels
    in the first 20 s (the rail hold below 1 ft/s is a discontinuity the two integrators
    step across differently: ~1e-5 at 0.1 s, decaying as the vehicle speeds up). Events to
    1e-9 s (staging) and 1e-6 s (cut-off)."""
    ref, fast = paper_reference, paper
    assert len(ref.t) == len(fast.t)

    def deviation(name: str, where: np.ndarray) -> float:
        a, b = ref.channel(name), fast.channel(name)
        return np.max(np.abs(a - b)[where]) / np.max(np.abs(a))
    everywhere, early = np.ones(len(ref.t), dtype=bool), ref.t < 20.0
    for name in TRAJECTORY_CHANNELS:
        if name.startswith('flight_path_angle'):
            assert deviation(name, early) <= 1e-4, name
            assert deviation(name, ~early) <= 1e-7, name
        else:
            assert deviation(name, everywhere) <= 1e-7, name
    for name in ENGINE_MODE_CHANNELS:
        assert deviation(name, everywhere) <= 1e-4, name
    assert fast.staging_time_s == pytest.approx(ref.staging_time_s, abs=1e-9)
    assert fast.cutoff_time_s == pytest.approx(ref.cutoff_time_s, abs=1e-6)
    np.testing.assert_allclose(fast.final_orbit_nmi, ref.final_orbit_nmi, atol=1e-6)


# ------------------------------------------------------------------ 5. integrator: Kepler
@pytest.fixture(scope='module')
def coast():
    """A coasting stage-2 vehicle far above the atmosphere (density ~ e^-84), thrust
    exactly zero (thrust_loss 100 %), servo command 0, 400 s in 0.1 s pieces."""
    dynamics = TruthDynamics(parse_scenario({'faults': {'thrust_loss': 100.0}}))
    y = np.zeros(N_STATES)
    y[H] = 2.0e6
    y[V] = 0.99 * math.sqrt(MU / (R_EARTH + y[H]))    # a little under circular: elliptic
    y[GAMMA] = y[THETA] = 0.01
    y[KAPPA] = 0.3
    y[MASS] = 1.0e5      # 400 s at 118.9 slug/s leaves ~52,000 slug, far above burnout
    t0, n_pieces = 200.0, 4000
    t, states = t0, [y.copy()]
    for i in range(n_pieces):
        t1 = t0 + (i + 1) * SAMPLE_S
        t, y, event = dynamics.propagate(t, y, t1, 0.0, stop_at_cutoff=False)
        assert event is None and t == t1
        states.append(y.copy())
    return dynamics, t0, t, np.array(states)


def test_coast_thrust_is_exactly_zero_and_acceleration_is_gravity(coast):
    dynamics, t0, _, states = coast
    y = states[0]
    assert faults.faulty_thrust(vehicle.thrust(vehicle.stage_at(t0), y[H]), 100.0) == 0.0
    acc = dynamics.accelerations(t0, y)
    r = R_EARTH + y[H]
    g = MU / r ** 2
    assert acc.velocity_rate == pytest.approx(-g * math.sin(y[GAMMA]), rel=1e-12)
    assert acc.flight_path_angle_rate == pytest.approx(
        (-g * math.cos(y[GAMMA])) / y[V] + y[V] * math.cos(y[GAMMA]) / r, rel=1e-12)


def test_coast_conserves_energy_and_angular_momentum(coast):
    _, _, _, states = coast
    r = R_EARTH + states[:, H]
    energy = 0.5 * states[:, V] ** 2 - MU / r
    ang_mom = r * states[:, V] * np.cos(states[:, GAMMA])
    assert np.max(np.abs(energy / energy[0] - 1.0)) < 1e-9
    assert np.max(np.abs(ang_mom / ang_mom[0] - 1.0)) < 1e-9
    # The coast is a real test: altitude changes by ~50,000 ft and stays out of the air.
    assert np.ptp(states[:, H]) > 1e4
    assert np.min(states[:, H]) >= 1.99e6
    # Rigid-body states stay at rest (no thrust, no air, actuator at 0).
    assert np.max(np.abs(states[:, [DELTA, OMEGA_E, OMEGA, X_ACT]])) < 1e-20


def test_coast_downrange_angle_follows_kepler(coast):
    """kappa is the polar angle of the vehicle, so over the coast it advances by the
    true-anomaly change that Kepler's equation predicts from the initial state.

    Tolerance 1e-9 rad (0.02 ft along track): an energy error at the 1e-9 bound of the
    test above shifts the mean motion n ~ a^-3/2 by 1.5e-9 relative, i.e. 1.5e-9 * 0.43 rad
    ~ 6e-10 rad over the coast; a model error such as dkappa/dt = v cos(gamma)/r_s (without
    h) would show up as ~4e-2 rad."""
    _, t0, t1, states = coast
    y0, y1 = states[0], states[-1]
    r0 = R_EARTH + y0[H]
    energy = 0.5 * y0[V] ** 2 - MU / r0
    ang_mom = r0 * y0[V] * math.cos(y0[GAMMA])
    a = -MU / (2.0 * energy)
    p = ang_mom ** 2 / MU
    e = math.sqrt(1.0 + 2.0 * energy * ang_mom ** 2 / MU ** 2)
    # Initial true anomaly from r = p/(1 + e cos nu) and tan(gamma) = e sin nu/(1 + e cos nu).
    nu0 = math.atan2(math.tan(y0[GAMMA]) * (p / r0) / e, (p / r0 - 1.0) / e)
    ecc0 = 2.0 * math.atan(math.sqrt((1 - e) / (1 + e)) * math.tan(nu0 / 2))
    mean1 = ecc0 - e * math.sin(ecc0) + math.sqrt(MU / a ** 3) * (t1 - t0)
    ecc1 = mean1
    for _ in range(50):                                     # Newton on Kepler's equation
        ecc1 -= (ecc1 - e * math.sin(ecc1) - mean1) / (1 - e * math.cos(ecc1))
    nu1 = 2.0 * math.atan(math.sqrt((1 + e) / (1 - e)) * math.tan(ecc1 / 2))
    assert y1[KAPPA] - y0[KAPPA] == pytest.approx(nu1 - nu0, abs=1e-9)
    assert R_EARTH + y1[H] == pytest.approx(p / (1 + e * math.cos(nu1)), rel=1e-9)
    assert nu1 - nu0 > 0.4     # a non-trivial arc


# ------------------------------------------------------------------ 6. mass balance
def test_first_stage_propellant_burned(nominal):
    k = sample(nominal, 153.5)               # the last sample before staging
    assert nominal.mass[0] == pytest.approx(LIFTOFF_WEIGHT_LB / G0, rel=1e-12)
    burned = nominal.mass[0] - nominal.mass[k]
    assert burned == pytest.approx(STAGE1_FLOW_LB_S / G0 * nominal.t[k], rel=1e-6)


def test_jettison_is_180000_lb(nominal):
    k = sample(nominal, 153.5)
    before, after = nominal.mass[k], nominal.mass[k + 1]
    burned_stage1 = STAGE1_FLOW_LB_S / G0 * (STAGING_S - nominal.t[k])
    burned_stage2 = STAGE2_FLOW_LB_S / G0 * (nominal.t[k + 1] - STAGING_S)
    jettison = before - burned_stage1 - after - burned_stage2
    assert jettison == pytest.approx(JETTISON_LB / G0, rel=1e-6)


def test_second_stage_propellant_burned(nominal):
    ignition = (LIFTOFF_WEIGHT_LB - STAGE1_FLOW_LB_S * STAGING_S - JETTISON_LB) / G0
    assert ignition * G0 == pytest.approx(STAGE2_IGNITION_WEIGHT_LB, rel=1e-3)  # public Shuttle data
    burned = ignition - nominal.final_state[MASS]
    assert burned == pytest.approx(STAGE2_FLOW_LB_S / G0 * (nominal.cutoff_time_s - STAGING_S), rel=1e-6)


# ------------------------------------------------------------------ 7. accelerations = derivatives
@pytest.mark.parametrize('t_s', [15.0, 50.0, 75.0, 100.0, 140.0, 170.0, 250.0, 330.0, 365.0])
@pytest.mark.parametrize('position, rate', [('velocity', 'velocity_rate'),
                                            ('flight_path_angle', 'flight_path_angle_rate')])
def test_bus_accelerations_are_derivatives_of_the_bus_state(paper, t_s, position, rate):
    """Central difference (x[k+1] - x[k-1]) / 2h = x'(t_k) + h^2/6 x'''(t_k) + O(h^4).
    x''' is estimated from the second differences of the published rate around t_k; the
    tolerance is twice that truncation term, plus the integrator's error (rtol 1e-10 of
    the value over two samples) and rounding."""
    assert abs(t_s - paper.staging_time_s) > 1.0 and t_s < paper.cutoff_time_s - 1.0
    k = sample(paper, t_s)
    h = SAMPLE_S
    x, a = paper.channel(position), paper.channel(rate)
    central = (x[k + 1] - x[k - 1]) / (2 * h)
    third = max(abs(a[j + 1] - 2 * a[j] + a[j - 1]) for j in (k - 1, k, k + 1)) / h ** 2
    tolerance = 2.0 * h ** 2 / 6.0 * third + 1e-10 * abs(x[k]) / h + 1e-12
    assert abs(central - a[k]) <= tolerance
    # The check resolves a mis-stamped sample: half a sample of time shift of the rate
    # would be well beyond the tolerance.
    assert tolerance < 0.1 * abs(a[k + 1] - a[k - 1]) / 4


def test_initial_state_on_the_pad():
    y = initial_state()
    assert y[H] == 0.0 and y[V] == 0.0 and y[GAMMA] == pytest.approx(math.pi / 2)
    assert y[THETA] == pytest.approx(math.pi / 2) and y[MASS] == pytest.approx(LIFTOFF_WEIGHT_LB / G0)


def test_scalar_interp_is_numpys_bit_for_bit():
    """The compiled one-point interpolation the aerodynamics use gives np.interp's values
    exactly: outside both ends, on every knot, between knots, NaN."""
    rng = np.random.default_rng(5)
    for xp, fp in ((vehicle.CD_MACH, vehicle.CD_ZERO),
                   (vehicle.SOUND_SPEED_ALTITUDE, vehicle.SOUND_SPEED)):
        x = np.concatenate([xp, xp[0] - 1.0 - rng.random(5), xp[-1] + 1.0 + rng.random(5),
                            rng.uniform(xp[0], xp[-1], 2000), np.nextafter(xp, np.inf)])
        ours = np.array([vehicle.interp(float(v), xp, fp) for v in x])
        np.testing.assert_array_equal(ours, np.interp(x, xp, fp))
        assert math.isnan(vehicle.interp(math.nan, xp, fp))


def _paper_noisy_flight() -> dict[str, np.ndarray]:
    f = simulate(load_scenario(SCENARIOS / 'paper_noisy.yaml'))
    assert len(f.t) == 3731
    return {'t': f.t, 'state': f.state, 'accel': f.accel, 'servo': f.servo,
            'true_pitch': f.true_pitch, 'mass': f.mass, 'final_state': f.final_state[None]}


def test_paper_noisy_flight_is_the_recorded_one(recorded):
    """The compiled and Python speed-ups must not change the flight (a physics change
    rewrites the record: ``pytest tests/unit/test_simulator.py --write-recorded``); the
    tolerance against another CPU's last bits: docs/vehicle_model.md."""
    recorded('paper_noisy_flight', _paper_noisy_flight(), relative=1e-9)
