"""The subsystem residuals and their fault signatures on simulated flights, ROS-free, each
section below against an independent restatement of the paper's models: 1. nominal
residuals rounding-level; 2. signatures the secants of the nonlinear residual; 3.
linearity; 4. the paper's Fig. 3 scales; 5. the whole-flight batch equal to the per-sample
path. Each flight (200 s: lift-off, staging, part of stage 2) is simulated once per module.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import SCENARIOS
from ascent_model import vehicle
from ascent_sim.scenario import load_scenario
from ascent_sim.simulator import simulate
from gimbal_hm.residual import GimbalResidualModel
from gnc_hm.predictor import gnc_residuals, residual_signature_curvature
from ivhm_common import bus
from ivhm_offline.flight import subsystem_residuals
from propulsion_hm.thrust_model import flight_thrust, thrust_and_sensitivity


DURATION_S = 200.0
#: Restated from the paper (section 3 and Fig. 3) (not imported from the code under test).
STAGING_S = 153.54
FIG3_SCALE = {'velocity_rate': 1.5, 'flight_path_angle_rate': 3e-3, 'body_accel': 1e-3,
              'servo_rate': 5e-3}
CHANNELS = ('velocity_rate', 'flight_path_angle_rate', 'body_accel', 'servo_rate')
FAULT_ORDER = ('thrust_loss', 'drag_increase', 'gimbal_sluggishness', 'pitch_sensor_gain')
PAPER_FAULTS = np.array([1.0, 4.0, 25.0, 0.5])      # scenarios/paper.yaml, percent
SAMPLE_T = 0.1
TAU_S = 0.05
W0 = 0.35                                           # 1/s, eq. (3.16)
W_PER_PCT = 0.01 * 8.0 * math.pi / 180.0            # 1/s per percent, eq. (3.16)
SCALE = np.array([FIG3_SCALE[c] for c in CHANNELS])


def test_contract_constants_match_the_paper():
    assert bus.RESIDUAL_CHANNELS == CHANNELS
    assert bus.FAULTS == FAULT_ORDER
    assert [bus.RESIDUAL_SCALE[c] for c in CHANNELS] == list(SCALE)
    assert vehicle.STAGING_TIME == STAGING_S


@pytest.fixture(scope='module')
def nominal():
    flight = simulate(load_scenario(SCENARIOS / 'nominal.yaml'), duration_s=DURATION_S)
    return flight, *subsystem_residuals(flight)


@pytest.fixture(scope='module')
def paper():
    flight = simulate(load_scenario(SCENARIOS / 'paper.yaml'), duration_s=DURATION_S)
    return flight, *subsystem_residuals(flight)


# ------------------------------------------------------------------ independent models
def _fault_inputs(flight, k, thrust_loss=0.0, drag_increase=0.0, pitch_gain=0.0):
    """FlightInputs of bus sample k under assumed faults, eq. (3.14), (3.15), (3.17) restated."""
    t = float(flight.t[k])
    _kappa, h, v, gamma, delta, omega_e, omega, theta = flight.state[k]
    stage = vehicle.STAGE_1 if t < STAGING_S else vehicle.STAGE_2
    if stage is vehicle.STAGE_1:
        mass = vehicle.STAGE_1.ignition_mass_slug - vehicle.STAGE_1.mass_flow_slug_per_s * t
    else:
        mass = (vehicle.STAGE_2.ignition_mass_slug
                - vehicle.STAGE_2.mass_flow_slug_per_s * (t - STAGING_S))
    return vehicle.FlightInputs(
        t_s=t, mass_slug=mass, altitude_ft=h, velocity_ft_s=v, flight_path_angle_rad=gamma,
        gimbal_angle_rad=delta, engine_rate_rad_s=omega_e, body_rate_rad_s=omega,
        pitch_rad=theta * (1.0 + 0.01 * pitch_gain),
        thrust_lbf=vehicle.thrust(stage, h) * (1.0 - 0.01 * thrust_loss),
        actuator_position_rad=float(flight.servo[k, 0]),
        drag_factor=1.0 + 0.01 * drag_increase)


def _gnc_residual(flight, k, **assumed):
    acc = vehicle.flight_accelerations(_fault_inputs(flight, k, **assumed))
    return flight.accel[k] - np.array([acc.velocity_rate, acc.flight_path_angle_rate,
                                       acc.body_accel])


def _gimbal_residual(x_act, x_d, sluggishness_pct):
    """Eq. (3.11): exact ZOH servo prediction error scaled by w/(1-a), then the ZOH
    equivalent of 1/(tau_s s + 1), filter at rest at t_0. Plain loop, written here."""
    w = W0 - W_PER_PCT * sluggishness_pct
    a = math.exp(-w * SAMPLE_T)
    p = math.exp(-SAMPLE_T / TAU_S)
    y, out = 0.0, []
    for k in range(1, len(x_act)):
        v = w / (1.0 - a) * (x_act[k] - a * x_act[k - 1] - (1.0 - a) * x_d[k - 1])
        y = p * y + (1.0 - p) * v
        out.append(y)
    return np.array(out)


# ------------------------------------------------------------------ 1. nominal
def test_nominal_residuals_are_rounding_level_through_staging(nominal):
    flight, t, r, _s, *_ = nominal
    assert flight.staging_time_s == pytest.approx(STAGING_S, abs=1e-3)
    assert t[-1] == pytest.approx(DURATION_S - SAMPLE_T)   # samples 0 .. 199.9 s
    ratio = np.abs(r) / SCALE
    after = t > 2.0
    max_ratio = ratio[after].max(axis=0)
    print('nominal max |r|/scale after 2 s:', dict(zip(CHANNELS, max_ratio)))
    assert np.all(max_ratio < 1e-6), dict(zip(CHANNELS, max_ratio))
    # Right after staging (first stage-2 samples 153.6, 153.7, 153.8 s): still rounding.
    k = int(np.searchsorted(t, STAGING_S))
    assert t[k] == pytest.approx(153.6)
    print('nominal |r|/scale at', t[k - 1:k + 3], ':\n', ratio[k - 1:k + 3])
    assert np.all(ratio[k:k + 3] < 1e-6)
    assert np.all(np.isfinite(r))


# ------------------------------------------------------------------ 2. signatures
def _sample_indices(flight):
    t = flight.t
    picks = [0.5, 5.0, 20.0, 45.0, 70.0, 100.0, 130.0, 150.0, 153.5, 153.6, 153.7, 160.0,
             180.0, 199.9]
    return [int(np.argmin(np.abs(t - x))) for x in picks]


def test_gnc_signature_is_the_secant_of_the_nonlinear_residual(paper):
    flight, t, _r, s, *_ = paper
    columns = {0: dict(thrust_loss=1.0), 1: dict(drag_increase=1.0), 3: dict(pitch_gain=1.0)}
    atol = 1e-14 * SCALE[:3]
    for k in _sample_indices(flight):
        assert k >= 1          # row k - 1 of the offline arrays is bus sample k
        published = s[k - 1, :3, :]
        r0 = _gnc_residual(flight, k)
        for j, fault in columns.items():
            secant = (_gnc_residual(flight, k, **fault) - r0) / 1.0
            for i in range(3):
                np.testing.assert_allclose(
                    published[i, j], secant[i], rtol=1e-9, atol=atol[i],
                    err_msg=f't = {float(flight.t[k]):.1f} s, {CHANNELS[i]}/{FAULT_ORDER[j]}')
        assert np.all(published[:, 2] == 0.0)
        # Not vacuous: a copy assuming less thrust / more drag predicts less v_dot, so the
        # v_dot signature of both is positive (thrust: ~T/(100 m) > 0.01 ft/s^2 per %).
        assert published[0, 0] > 0.01 and published[0, 1] > 0.0


def test_pitch_offset_sensitivity_is_the_pitch_signature_per_radian(paper):
    # The pitch copy reads theta (1 + 0.01 d): an offset of 0.01 d theta. So the tangent
    # pitch signature (s - d h / 2) is the offset sensitivity times 0.01 theta.
    flight, _t, _r, s, h, offsets = paper
    theta = flight.channel('pitch')[1:]
    tangent = s[:, :3, 3] - 0.5 * h[:, :3, 3, 3]
    expected = offsets[:, :3, 0] * 0.01 * theta[:, None]
    big = np.abs(expected) > 1e-3 * np.abs(expected).max(axis=0)
    np.testing.assert_allclose(tangent[big], expected[big], rtol=1e-3)   # third order left
    assert np.all(offsets[:, 3] == 0.0) and big.mean() > 0.5


def test_gimbal_signature_is_the_secant_of_the_gimbal_residual(paper):
    flight, _t, r, s, *_ = paper
    x_act, x_d = flight.servo[:, 0], flight.servo[:, 1]
    r0 = _gimbal_residual(x_act, x_d, 0.0)
    secant = _gimbal_residual(x_act, x_d, 1.0) - r0
    np.testing.assert_allclose(r[:, 3], r0, rtol=1e-9, atol=1e-14 * SCALE[3])
    np.testing.assert_allclose(s[:, 3, 2], secant, rtol=1e-9, atol=1e-15 * SCALE[3])
    assert np.all(s[:, 3, [0, 1, 3]] == 0.0)
    assert np.max(np.abs(secant)) > 1e-6


# ------------------------------------------------------------------ 3. linearity
#: Two to three times the linearisation error on the paper flight (docs/estimator.md, "The
#: window estimate" and "The second-order residual model"). Why it is that small: the
#: thrust, drag and servo-bandwidth faults enter F_A / the servo model (nearly) linearly;
#: the nonlinearity is second order, mostly the pitch fault through alpha (trig and
#: induced-drag terms) and its cross terms with thrust and drag, relative size
#: ~0.01 * f (1 % thrust, 4 % drag) -> 1e-3..1e-2. The servo: w_f is linear in f3, the
#: residual only weakly nonlinear through a = exp(-w T), relative (25 * 0.0014 * 0.1)^2-ish.
LINEARITY_BOUND = {'stage 1': np.array([2e-3, 2e-2, 1e-2, 2e-5]),
                   'stage 2': np.array([2e-3, 3.5e-2, 1e-2, 2e-5])}
#: The same with the curvature (the second-order model the central estimator uses), about
#: twice what is left (third order). The servo model has no curvature.
SECOND_ORDER_BOUND = {'stage 1': np.array([2e-5, 6e-5, 2e-5, 2e-5]),
                      'stage 2': np.array([2e-6, 4e-6, 2e-6, 2e-5])}


@pytest.fixture(scope='module')
def fault_assuming_residual(paper):
    flight, _t, _r, _s, *_ = paper
    f1, f2, f3, f4 = PAPER_FAULTS
    r_gnc = np.array([_gnc_residual(flight, k, thrust_loss=f1, drag_increase=f2, pitch_gain=f4)
                      for k in range(1, len(flight.t))])
    r_gim = GimbalResidualModel(sluggishness_pct=f3).run(flight.servo[:, 0], flight.servo[:, 1])
    return np.column_stack([r_gnc, r_gim])


@pytest.mark.parametrize('stage', ['stage 1', 'stage 2'])
def test_residual_is_linear_in_the_paper_faults(paper, fault_assuming_residual, stage):
    _flight, t, r0, s, h, _offsets = paper
    rf = fault_assuming_residual
    window = (t > 2.0) & (t < STAGING_S) if stage == 'stage 1' else t > STAGING_S
    change = rf[window] - r0[window]
    error = change - np.einsum('nij,j->ni', s[window], PAPER_FAULTS)
    rel = np.linalg.norm(error, axis=0) / np.linalg.norm(change, axis=0)
    print(f'{stage} linearity error per channel:', dict(zip(CHANNELS, rel)))
    assert np.all(rel < LINEARITY_BOUND[stage]), dict(zip(CHANNELS, rel))
    # Second order: the forward difference s_j = J_j + d h_jj / 2 (d = 1 %).
    tangent = s[window] - 0.5 * np.diagonal(h[window], axis1=2, axis2=3)
    second = (np.einsum('nij,j->ni', tangent, PAPER_FAULTS)
              + 0.5 * np.einsum('nijk,j,k->ni', h[window], PAPER_FAULTS, PAPER_FAULTS))
    rel = np.linalg.norm(change - second, axis=0) / np.linalg.norm(change, axis=0)
    print(f'{stage} second-order error per channel:', dict(zip(CHANNELS, rel)))
    assert np.all(rel < SECOND_ORDER_BOUND[stage]), dict(zip(CHANNELS, rel))
    # The truth model is the prediction model with the true faults: r(f_true) ~ 0.
    tiny = np.abs(rf[window]).max(axis=0) / np.abs(r0[window]).max(axis=0)
    print(f'{stage} max|r(f_true)| / max|r0|:', dict(zip(CHANNELS, tiny)))
    assert np.all(tiny < 1e-9), dict(zip(CHANNELS, tiny))


# ------------------------------------------------------------------ 4. Fig. 3
def test_paper_residual_magnitudes_and_signs_against_fig3(paper):
    flight, t, r, _s, *_ = paper
    window = (t >= 5.0) & (t <= 150.0)
    rw = r[window]
    peak = np.abs(rw).max(axis=0)
    print('paper 5..150 s max|r|:', dict(zip(CHANNELS, peak)),
          '\n ratio to Fig. 3 scale:', dict(zip(CHANNELS, peak / SCALE)),
          '\n min:', rw.min(axis=0), '\n max:', rw.max(axis=0),
          '\n fraction positive:', (rw > 0).mean(axis=0))
    # Translational channels within a factor 3 of the paper's scale.
    assert SCALE[0] / 3 < peak[0] < 3 * SCALE[0]
    assert SCALE[1] / 3 < peak[1] < 3 * SCALE[1]
    # Pitch acceleration: 0.14 of the paper's full scale (our two-body rotational model
    # is our own derivation; the aerodynamic moments behind this residual scale with the
    # dynamic pressure, whose maximum the gentle Fig. 2 pitch-over halves); within a
    # factor 8.
    assert SCALE[2] / 8 < peak[2] < 3 * SCALE[2]
    # Servo rate: physics sets it at ~ -dw (x_d - x_act), dw = 25 % * 0.0014 1/s/% =
    # 0.035 1/s; the paper-like command keeps |x_d - x_act| ~ 0.02 rad -> ~6e-4 rad/s, a
    # factor 8 below Fig. 3's +-5e-3. Check the physics, and the order of magnitude.
    dw = W_PER_PCT * PAPER_FAULTS[2]
    servo_error = (flight.servo[:, 1] - flight.servo[:, 0])[1:][window]
    assert peak[3] == pytest.approx(dw * np.abs(servo_error).max(), rel=0.15)
    assert SCALE[3] / 20 < peak[3] < 3 * SCALE[3]
    # Signs (our r = A - F_A): thrust loss and drag make the vehicle accelerate less than
    # predicted, so velocity_rate is negative at every sample (Fig. 3 plots it positive,
    # i.e. F_A - A); the flight path angle rate residual is positive almost everywhere.
    assert np.all(rw[:, 0] < 0.0)
    assert (rw[:, 1] > 0.0).mean() > 0.95


# ------------------------------------------------------------------ 5. batch = per sample
def _residual_arrays(flight) -> dict[str, np.ndarray]:
    """paper_noisy's residuals, signatures, curvatures and offsets (subsystem_residuals)."""
    return dict(zip(('residual', 'signature', 'curvature', 'offsets'),
                    subsystem_residuals(flight)[1:]))


def test_flight_batch_equals_the_per_sample_path_bit_for_bit(recorded):
    flight = simulate(load_scenario(SCENARIOS / 'paper_noisy.yaml'))
    assert flight.cutoff_time_s is not None and len(flight.t) > 3700
    thrust = flight_thrust(flight.state[:, 1], flight.t)
    np.testing.assert_array_equal(thrust, [thrust_and_sensitivity(s[1], t)
                                           for t, s in zip(flight.t, flight.state)])
    np.testing.assert_array_equal(thrust[:, 0], [vehicle.thrust(vehicle.stage_at(t), s[1])
                                                 for t, s in zip(flight.t, flight.state)])
    batch = gnc_residuals(flight.t, flight.state, flight.accel, flight.servo[:, 0],
                          thrust[:, 0], thrust[:, 1])
    for k in range(len(flight.t)):
        sample = residual_signature_curvature(float(flight.t[k]), list(flight.state[k]),
                                              list(flight.accel[k]), float(flight.servo[k, 0]),
                                              float(thrust[k, 0]), float(thrust[k, 1]))
        for whole, one in zip(batch, sample):
            np.testing.assert_array_equal(whole[k], one)
    independent = np.array([_gnc_residual(flight, k) for k in range(len(flight.t))])
    np.testing.assert_array_equal(batch[0], independent)
    # The tolerance against another CPU's last bits: docs/vehicle_model.md (a model change
    # rewrites the record: ``pytest tests/unit/test_gnc_residual.py --write-recorded``).
    recorded('paper_noisy_residuals', _residual_arrays(flight), relative=1e-6)
    # The compiled kernel reads no index beyond its inputs: a short sample is refused.
    with pytest.raises(ValueError, match='need 8 state and 3 accel'):
        residual_signature_curvature(10.0, flight.state[0][:7], flight.accel[0], 0.0, 1e6, -1e4)
    with pytest.raises(ValueError, match='need n samples'):
        gnc_residuals(flight.t[:5], flight.state[:4], flight.accel[:5], flight.servo[:5, 0],
                      thrust[:5, 0], thrust[:5, 1])
    # The faults' columns are non-trivial (the kernel wrote them), the gimbal's is 0.
    assert np.all(np.abs(batch[1][:, 0, [0, 1, 3]]).min(axis=0) > 0.0)
    assert not batch[1][:, :, 2].any() and not batch[2][:, :, 2, :].any()
