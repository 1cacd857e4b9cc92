"""The residual noise calibration: each sensor grade's residual noise model
(:mod:`central_ivhm.noise_model`) measured on seeded nominal flights, written to the file
the central node loads (``scripts/calibrate_noise.py``; the method: docs/command_line.md)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ascent_sim.scenario import Scenario
from ascent_sim.sensors import BIAS_SOURCES, GRADES, SensorSuite, sample_sigmas
from ascent_sim.simulator import FlightData, simulate
from central_ivhm.noise_model import CALIBRATION_FILE, FORMAT_VERSION, measured_channels
from ivhm_common import bus
from ivhm_offline.flight import sensed_flight, subsystem_residuals

#: Seeds per grade for the white part (the sigma of a window's white part is then known
#: to about 1 / sqrt(2 x seeds x window samples)).
CALIBRATION_SEEDS = 100
#: Seeds of the calibration: disjoint from the small seeds the tests and scenarios use.
FIRST_SEED = 100_000
#: Correlation lags kept (why 3: docs/estimator.md, "Under sensor noise").
LAGS = 3
#: Time grid: every sample up to FINE_UNTIL_S (the 1/speed channels change fast after
#: lift-off) and within FINE_AROUND_STAGING_S of staging (the residuals jump there), else
#: the mean of COARSE_BIN samples.
FINE_UNTIL_S = 30.0
FINE_AROUND_STAGING_S = 3.0
COARSE_BIN = 10
#: The correlations between channels of a grid point pool the samples up to this many
#: before and after its bin: a correlation from s seeds and b samples has a sampling
#: error of about 1 / sqrt(s b).
CORRELATION_POOL_SAMPLES = 5
#: The lag correlations of a grid point pool this many samples before and after its bin,
#: on its side of staging: they change with the mix of sources in a channel (the
#: differenced gyro against the gimbal pick-off in body_accel).
LAG_POOL_SAMPLES = 50


#: The residual columns the calibration measures.
MEASURED = [bus.RESIDUAL_CHANNELS.index(c) for c in measured_channels()]


def _residuals(flight: FlightData) -> np.ndarray:
    """The measured channels' residuals of a flight (n, channels)."""
    return subsystem_residuals(flight)[1][:, MEASURED]


def nominal_flight() -> FlightData:
    """The noise-free nominal flight every calibration seed re-reads."""
    return simulate(Scenario(name='calibration'))


def _grid_bins(t: np.ndarray, staging_time_s: float | None) -> list[np.ndarray]:
    """Index groups of the time grid, in time order: single samples where fine, else
    runs of up to COARSE_BIN samples."""
    fine = t <= FINE_UNTIL_S
    if staging_time_s is not None:
        fine |= np.abs(t - staging_time_s) <= FINE_AROUND_STAGING_S
    bins, run = [], []
    for k in range(len(t)):
        if fine[k] or len(run) == COARSE_BIN:
            bins += [np.array(run)] if run else []
            run = []
        if fine[k]:
            bins.append(np.array([k]))
        else:
            run.append(k)
    return bins + ([np.array(run)] if run else [])


def calibrate_grade(flight: FlightData, grade: str, seeds: int = CALIBRATION_SEEDS,
                    first_seed: int = FIRST_SEED, progress=None) -> dict:
    """One grade's model (the calibration file's entry) from ``seeds`` seeded re-readings
    of the noise-free nominal ``flight``."""
    t, residual = subsystem_residuals(flight)[:2]
    clean = residual[:, MEASURED]
    white = []
    for k in range(seeds):
        suite = SensorSuite(grade, 1.0, first_seed + k, bias_draws=(0.0,) * len(BIAS_SOURCES))
        white.append(_residuals(sensed_flight(flight, suite)) - clean)
        if progress:
            progress(f'{grade}: white noise, seed {k + 1}/{seeds}')
    white = np.array(white)                                  # (seeds, n, channels)
    bins = _grid_bins(t, flight.staging_time_s)
    sigma = np.array([np.sqrt(np.mean(white[:, b] ** 2, axis=(0, 1))) for b in bins])
    per_sample = np.sqrt(np.mean(white ** 2, axis=0))        # (n, channels)
    normalised = white / np.where(per_sample > 0.0, per_sample, 1.0)
    n = len(t)
    products = np.einsum('skc,skd->kcd', normalised, normalised) / seeds   # (n, c, c)
    pool = CORRELATION_POOL_SAMPLES
    cross = np.array([products[max(0, b[0] - pool):b[-1] + pool + 1].mean(axis=0)
                      for b in bins])
    # lag_products[l - 1, k] = E[x_c(k) x_d(k - l)] of the normalised white part.
    lag_products = np.zeros((LAGS, n) + products.shape[1:])
    for lag in range(1, LAGS + 1):
        lag_products[lag - 1, lag:] = np.einsum('skc,skd->kcd', normalised[:, lag:],
                                                normalised[:, :n - lag]) / seeds
    stage = (np.zeros(n, dtype=int) if flight.staging_time_s is None
             else (t >= flight.staging_time_s).astype(int))
    lag_correlation = []
    for b in bins:
        pooled = np.arange(max(LAGS, b[0] - LAG_POOL_SAMPLES),
                           min(n, b[-1] + LAG_POOL_SAMPLES + 1))
        pooled = pooled[stage[pooled] == stage[b[0]]]
        lag_correlation.append(lag_products[:, pooled].mean(axis=1))
    responses = []
    calibrated = [source for source in BIAS_SOURCES if source not in bus.SENSED_OFFSETS]
    for source in calibrated:
        unit = tuple(1.0 if s == source else 0.0 for s in BIAS_SOURCES)
        suite = SensorSuite(grade, 1.0, first_seed, white=False, bias_draws=unit)
        response = _residuals(sensed_flight(flight, suite)) - clean
        responses.append([response[b].mean(axis=0) for b in bins])
        if progress:
            progress(f'{grade}: bias response of {source}')
    return {
        't_s': [float(t[b].mean()) for b in bins],
        'white_sigma': sigma.tolist(),
        'cross_correlation': cross.tolist(),
        'lag_correlation': np.array(lag_correlation).tolist(),
        'bias_sources': calibrated,
        'bias_response': np.array(responses).tolist(),
        'sensed_bias_sigma': {'pitch': sample_sigmas(GRADES[grade]).pitch_bias_rad},
        'seeds': seeds, 'first_seed': first_seed,
        'sensor_figures': vars(GRADES[grade]),
    }


def trajectory_fingerprint(flight: FlightData) -> dict:
    """What identifies the nominal flight a calibration was measured on."""
    return {'samples': len(flight.t), 'staging_time_s': flight.staging_time_s,
            'cutoff_time_s': flight.cutoff_time_s,
            'velocity_at_100_s_ft_s': float(flight.channel('velocity')[1000])}


def calibrate(path: Path = CALIBRATION_FILE, seeds: int = CALIBRATION_SEEDS) -> dict:
    """Measure every grade and write the calibration file (rounded to 5 digits)."""
    def progress(text: str) -> None:
        print(f'  {text}', file=sys.stderr, flush=True)

    progress('nominal flight')
    flight = nominal_flight()
    data = {'format_version': FORMAT_VERSION,
            'generated_by': 'scripts/calibrate_noise.py',
            'channels': list(measured_channels()),
            'trajectory': trajectory_fingerprint(flight),
            'grades': {grade: calibrate_grade(flight, grade, seeds, progress=progress)
                       for grade in GRADES}}
    text = json.dumps(data, indent=1, default=lambda x: x)
    text = json.dumps(json.loads(text, parse_float=lambda s: float(f'{float(s):.5g}')))
    path.write_text(text + '\n')
    return data
