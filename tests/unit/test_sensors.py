"""The sensor model against its data-sheet figures: the conversions to one 10 Hz sample,
the measured scatter of each channel, derived channels carrying their sources' noise,
and the simulator's noisy bus equal to the noise-free one re-read through the sensors."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ascent_sim.scenario import load_scenario
from ascent_sim.sensors import BIAS_SOURCES, GRADES, SensorSuite, corrupt, sample_sigmas
from ascent_sim.simulator import simulate
from helpers import SCENARIOS
from ivhm_offline.flight import sensed_flight

DT = 0.1
#: Closed forms of the conversions, written out from the data-sheet figures:
#: ARW deg/sqrt(h) -> rad/sqrt(s) is x pi/180 / 60; white rate sigma = ARW / sqrt(dt);
#: VRW ft/s/sqrt(h) -> ft/s/sqrt(s) is / 60; white accel sigma = VRW / sqrt(dt);
#: bias micro-g -> ft/s^2 is x 1e-6 x 32.174.
EXPECTED = {
    'navigation': dict(gyro_white_rad_s=0.002 * math.pi / 180 / 60 / math.sqrt(DT),
                       gyro_bias_rad_s=0.003 * math.pi / 180 / 3600,
                       accel_white_ft_s2=0.0065 / 60 / math.sqrt(DT),
                       accel_bias_ft_s2=25e-6 * 32.174, pitch_bias_rad=25e-6),
    'tactical': dict(gyro_white_rad_s=0.125 * math.pi / 180 / 60 / math.sqrt(DT),
                     gyro_bias_rad_s=1.0 * math.pi / 180 / 3600,
                     accel_white_ft_s2=0.065 / 60 / math.sqrt(DT),
                     accel_bias_ft_s2=1e-3 * 32.174, pitch_bias_rad=1e-3),
}


@pytest.mark.parametrize('grade', GRADES)
def test_data_sheet_figures_convert_to_one_sample(grade):
    sigmas = sample_sigmas(GRADES[grade], dt_s=DT)
    for name, value in EXPECTED[grade].items():
        assert getattr(sigmas, name) == pytest.approx(value, rel=1e-12), name
    doubled = sample_sigmas(GRADES[grade], scale=2.0, dt_s=DT)
    assert doubled.accel_bias_ft_s2 == pytest.approx(2.0 * sigmas.accel_bias_ft_s2, rel=1e-12)


def _errors(grade: str, n: int, seed: int, speed: float = 2000.0, white: bool = True):
    """Sensed minus true over n samples of a constant true state at ``speed``."""
    state = np.tile([-1.4, 1e5, speed, 0.5, 0.01, 0.0, 0.0, 0.8], (n, 1))
    accel, servo = np.tile([20.0, 1e-3, 1e-4], (n, 1)), np.tile([0.01, 0.02], (n, 1))
    suite = SensorSuite(grade, 1.0, seed, white=white)
    sensed = corrupt(state, accel, servo, suite)
    return [s - t for s, t in zip(sensed, (state, accel, servo))], suite


@pytest.mark.parametrize('grade', GRADES)
def test_white_noise_scatter_matches_the_sigmas_and_derived_channels_carry_their_sources(grade):
    (state, accel, servo), suite = _errors(grade, 20000, seed=5)
    s = suite.sigmas
    # 20,000 samples: a sample sigma within 3 % (about 4 standard errors).
    assert np.std(accel[:, 0]) == pytest.approx(s.accel_white_ft_s2, rel=0.03)
    assert np.std(state[:, 6]) == pytest.approx(s.gyro_white_rad_s, rel=0.03)
    # The normal accelerometer's noise over the speed (2000 ft/s).
    assert np.std(accel[:, 1]) == pytest.approx(s.accel_white_ft_s2 / 2000.0, rel=0.03)
    # body_accel is exactly the differenced body gyro noise: sqrt(2) sigma / dt, lag-1 -1/2.
    gyro = state[:, 6] - np.mean(state[:, 6])
    np.testing.assert_allclose(accel[1:, 2], np.diff(gyro) / DT, rtol=1e-6,
                               atol=1e-9 * s.gyro_white_rad_s / DT)
    assert np.std(accel[:, 2]) == pytest.approx(math.sqrt(2) * s.gyro_white_rad_s / DT, rel=0.03)
    body = accel[:, 2] - accel[:, 2].mean()
    assert np.mean(body[1:] * body[:-1]) / np.var(body) == pytest.approx(-0.5, abs=0.03)
    assert np.all(servo[:, 1] == 0.0)      # the servo command is the computer's own value


def test_biases_are_constant_over_a_flight_and_scatter_over_seeds_by_their_sigma():
    means = []
    for seed in range(400):
        (state, accel, _), suite = _errors('navigation', 3, seed, white=False)
        assert np.ptp(accel[:, 0]) == 0.0 and np.ptp(state[:, 7]) == 0.0
        means.append([accel[0, 0], state[0, 7], state[0, 6]])
    spread = np.std(means, axis=0)
    s = suite.sigmas
    # 400 seeds: sigma within 15 % (about 4 standard errors).
    np.testing.assert_allclose(spread, [s.accel_bias_ft_s2, s.pitch_bias_rad, s.gyro_bias_rad_s],
                               rtol=0.15)


def test_bias_draws_set_the_biases_in_sigmas():
    unit = tuple(1.0 if source == 'pitch' else 0.0 for source in BIAS_SOURCES)
    suite = SensorSuite('tactical', 1.0, 0, white=False, bias_draws=unit)
    sensed = suite.measure([0.0] * 8, [0.0] * 3, [0.0, 0.0])
    assert sensed[0][7] == pytest.approx(1e-3, rel=1e-12)
    assert sensed[0][:7] == [0.0] * 7 and sensed[1] == [0.0] * 3


def test_rejects_unknown_grade_and_negative_scale():
    with pytest.raises(ValueError, match='grade'):
        SensorSuite('consumer', 1.0, 0)
    with pytest.raises(ValueError, match='scale'):
        SensorSuite('navigation', -1.0, 0)


def test_simulated_noisy_bus_is_the_noise_free_flight_through_the_sensors():
    noisy = load_scenario(SCENARIOS / 'paper_noisy.yaml')
    flown = simulate(noisy, duration_s=3.0)
    clean = simulate(replace(noisy, noise_seed=None), duration_s=3.0)
    reread = sensed_flight(clean, SensorSuite(noisy.noise_grade, noisy.noise_scale,
                                              noisy.noise_seed))
    for name in ('state', 'accel', 'servo'):
        np.testing.assert_array_equal(getattr(flown, name), getattr(reread, name))
    assert not np.array_equal(flown.state, clean.state)
    np.testing.assert_array_equal(flown.true_pitch, clean.true_pitch)   # the same flight
