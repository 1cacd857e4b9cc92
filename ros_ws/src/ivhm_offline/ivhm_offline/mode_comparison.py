"""The estimator modes side by side on the same seeded flights, each simulated once and
estimated by every mode: the figures of docs/persistent_estimation.md
(``scripts/compare_estimator_modes.py``; the flights and figures: docs/command_line.md)."""
from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable
import pickle
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import stats

from ascent_model.faults import FaultProfile
from ascent_sim.scenario import Scenario
from ascent_sim.sensors import SensorSuite
from ascent_sim.simulator import FlightData, simulate
from central_ivhm.alerts import update_alerts
from central_ivhm.modes import MODES, estimator_from_parameters, estimator_parameters
from ivhm_common import bus
from ivhm_offline.flight import feed, sensed_flight, sensor_parameters, subsystem_residuals

PHASES = ('stage1', 'stage2')
ALARMS = frozenset({'WARN', 'ERROR'})
CONFIDENCE = 0.95
#: Draws per fault (percent, s): size range and onset range, as the acceptance campaign's.
DRAWS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    bus.FAULTS[0]: ((0.0, 2.0), (0.0, 120.0)),
    bus.FAULTS[1]: ((0.0, 8.0), (0.0, 60.0)),
    bus.FAULTS[2]: ((0.0, 50.0), (0.0, 200.0)),
    bus.FAULTS[3]: ((0.0, 1.0), (0.0, 200.0)),
}
#: Groups and their weights: fault-free, each fault alone (a step), all four (ramps <= 30 s).
GROUPS: tuple[tuple[str, int], ...] = (('fault_free', 3), *((f, 1) for f in bus.FAULTS),
                                       ('all_four', 1))


@dataclass(frozen=True)
class FlightResult:
    """One flight estimated by every mode: arrays (modes, updates, faults) but t."""

    index: int
    group: str
    grade: str
    scenario: Scenario
    staging_time_s: float | None
    t: np.ndarray              # (updates,) window ends, s
    window_start: np.ndarray   # (updates,) s
    estimate: np.ndarray
    sigma: np.ndarray
    observable: np.ndarray     # bool
    alarm: np.ndarray          # bool: WARN or ERROR
    seeded: np.ndarray         # (updates, faults), at the window end
    constant: np.ndarray       # (updates,) the seeded vector is constant over the window
    fit_ratio: np.ndarray      # (updates,) the window's fit chi^2 / dof


def draw_scenario(index: int, seed: int) -> tuple[str, Scenario]:
    """Flight ``index`` of a comparison seeded ``seed``: its group and its noise-free
    scenario (the noise seed drawn for it; each grade corrupts the same flight)."""
    rng = np.random.default_rng([seed, index])
    names, weights = zip(*GROUPS)
    group = names[rng.choice(len(names), p=np.array(weights) / sum(weights))]
    faults = {}
    for fault, ((low, high), (onset_low, onset_high)) in DRAWS.items():
        if group in (fault, 'all_four'):
            ramp = rng.uniform(0.0, 30.0) if group == 'all_four' else 0.0
            faults[fault] = FaultProfile(rng.uniform(low, high),
                                         rng.uniform(onset_low, onset_high), ramp)
    return group, Scenario(name=f'{group}-{index}', faults=faults,
                           noise_seed=int(rng.integers(2 ** 31)))


def true_flight(scenario: Scenario, cache: Path | None = None) -> FlightData:
    """The scenario's noise-free flight, simulated or from ``cache`` (a directory of
    pickles named by the faults: the vehicle flies on true values, so the noise seed and
    grade do not change it)."""
    clean = replace(scenario, name='', noise_seed=None)
    path = None
    if cache is not None:
        path = Path(cache) / (hashlib.sha256(repr(clean).encode()).hexdigest()[:20] + '.pickle')
        if path.exists():
            return pickle.loads(path.read_bytes())
    flight = simulate(clean)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix('.partial')
        partial.write_bytes(pickle.dumps(flight))
        partial.replace(path)
    return flight


def estimate_flight(index: int, group: str, grade: str, scenario: Scenario,
                    flight: FlightData, options: dict | None = None) -> FlightResult:
    """The flight as ``grade``'s sensors (seed ``scenario.noise_seed``) report it, estimated
    by every mode (``options``: the other estimator parameters, the same for all)."""
    noisy = replace(scenario, noise_grade=grade)
    sensed = sensed_flight(flight, SensorSuite(grade, noisy.noise_scale, noisy.noise_seed))
    samples = subsystem_residuals(sensed)
    per_mode = [feed(estimator_from_parameters({**sensor_parameters(noisy), **(options or {}),
                                                'mode': mode}), *samples)
                for mode in MODES]
    updates = per_mode[0]

    def table(value: Callable) -> np.ndarray:
        return np.array([[[value(u, f) for f in bus.FAULTS] for u in mode_updates]
                         for mode_updates in per_mode])

    alerts = [[update_alerts(u) for u in mode_updates] for mode_updates in per_mode]
    profiles = scenario.profiles
    return FlightResult(
        index=index, group=group, grade=grade, scenario=noisy,
        staging_time_s=flight.staging_time_s,
        t=np.array([u.t for u in updates]),
        window_start=np.array([u.window[0] for u in updates]),
        estimate=table(lambda u, f: u.estimate[f]),
        sigma=table(lambda u, f: u.sigma[f]),
        observable=table(lambda u, f: u.observable[f]),
        alarm=np.array([[[a[f].level in ALARMS for f in bus.FAULTS] for a in mode_alerts]
                        for mode_alerts in alerts]),
        seeded=np.array([scenario.fault_vector(u.t) for u in updates]),
        constant=np.array([all(u.t < p.onset_s or u.window[0] >= p.settled_s
                               for p in profiles) for u in updates]),
        fit_ratio=np.array([u.fit_ratio for u in updates]))


def phase_of(result: FlightResult) -> np.ndarray:
    """(updates,) 0 for a window end before staging, 1 after."""
    staging = result.staging_time_s
    return (np.zeros(len(result.t), dtype=int) if staging is None
            else (result.t >= staging).astype(int))


@dataclass(frozen=True)
class CellStats:
    """One fault, phase and grade: per mode RMSE and NEES, and the ratio to the window."""

    n_updates: int
    n_flights: int
    rmse: tuple[float, ...]                     # per mode
    ratio: tuple[float, ...]                    # per mode, RMSE / window RMSE
    ratio_interval: tuple[tuple[float, float], ...]
    nees: tuple[float, ...]
    nees_interval: tuple[float, float]


def cell_stats(results: Iterable[FlightResult], fault: int, phase: int,
               select: Callable[[FlightResult], np.ndarray] | None = None,
               rng: np.random.Generator | None = None, bootstrap: int = 2000
               ) -> CellStats | None:
    """Statistics of one fault and phase over the flights' updates with a constant fault
    vector (and ``select``, a further (updates,) mask); None when there are none."""
    squared, normalised, counts = [], [], []
    for result in results:
        mask = result.constant & (phase_of(result) == phase)
        if select is not None:
            mask &= select(result)
        if not mask.any():
            continue
        error = result.estimate[:, mask, fault] - result.seeded[mask, fault]
        squared.append(np.sum(error ** 2, axis=1))
        normalised.append(np.sum((error / result.sigma[:, mask, fault]) ** 2, axis=1))
        counts.append(int(mask.sum()))
    if not counts:
        return None
    squared, normalised, counts = np.array(squared), np.array(normalised), np.array(counts)
    n = counts.sum()
    rmse = np.sqrt(squared.sum(axis=0) / n)
    rng = rng or np.random.default_rng(0)
    picks = rng.integers(len(counts), size=(bootstrap, len(counts)))
    boot = np.sqrt(squared[picks].sum(axis=1) / counts[picks].sum(axis=1)[:, None])
    with np.errstate(divide='ignore', invalid='ignore'):
        ratios = boot / boot[:, :1]
        ratio = rmse / rmse[0]
    tail = (1 - CONFIDENCE) / 2
    flights = len(counts)
    return CellStats(
        n_updates=int(n), n_flights=flights, rmse=tuple(rmse.tolist()),
        ratio=tuple(ratio.tolist()),
        ratio_interval=tuple((float(np.nanquantile(ratios[:, m], tail)),
                              float(np.nanquantile(ratios[:, m], 1 - tail)))
                             for m in range(len(MODES))),
        nees=tuple((normalised.sum(axis=0) / n).tolist()),
        nees_interval=(float(stats.chi2.ppf(tail, flights) / flights),
                       float(stats.chi2.ppf(1 - tail, flights) / flights)))


def constraint_checks(results: Iterable[FlightResult], options: dict | None = None) -> dict:
    """Per mode the lowest estimate (percent) and the largest fall below the latest earlier
    update whose window saw constant faults (fit ratio <= consistency_ratio: the monotone
    mode's reference), in units of the monotone tolerance c sqrt(sigma_ref^2 + Q dt)
    (``options``: the estimator parameters the flights were estimated with)."""
    parameters = {**estimator_parameters(), **(options or {})}
    q_rate = np.square(parameters['fault_sigma_prior']) / parameters['hold_random_walk_s']
    c = parameters['monotone_tolerance_sigma']
    lowest = np.full(len(MODES), math.inf)
    fall = np.full(len(MODES), -math.inf)
    n = 0
    for result in results:
        lowest = np.minimum(lowest, result.estimate.min(axis=(1, 2)))
        consistent = result.fit_ratio <= parameters['consistency_ratio']
        reference = None
        for k in range(len(result.t)):
            if reference is not None:
                allowed = c * np.sqrt(result.sigma[:, reference] ** 2
                                      + q_rate * (result.t[k] - result.t[reference]))
                falls = (result.estimate[:, reference] - result.estimate[:, k]) / allowed
                fall = np.maximum(fall, falls.max(axis=1))
            if consistent[k]:
                reference = k
        n += result.estimate.shape[1] * result.estimate.shape[2]
    return {'estimates_per_mode': n, 'monotone_tolerance_sigma': c,
            'lowest_estimate': dict(zip(MODES, lowest.tolist())),
            'largest_fall_in_tolerances': dict(zip(MODES, fall.tolist()))}


def step_nees(results: Iterable[FlightResult], fault: int
              ) -> tuple[int, int, tuple[float, ...], tuple[float, float]] | None:
    """Single-step flights of ``fault``: over the updates whose window lies after the
    onset and observes the fault (a held estimate cannot know of the step),
    (flights, updates, per mode the mean (error / sigma)^2, the chi-square 95 % interval
    of as many independent draws as flights); None without such flights."""
    normalised, counts = [], []
    for result in results:
        if result.group != bus.FAULTS[fault]:
            continue
        mask = ((result.window_start >= result.scenario.profiles[fault].settled_s)
                & result.observable[0, :, fault])
        if not mask.any():
            continue
        error = result.estimate[:, mask, fault] - result.seeded[mask, fault]
        normalised.append(np.sum((error / result.sigma[:, mask, fault]) ** 2, axis=1))
        counts.append(int(mask.sum()))
    if not counts:
        return None
    n, flights, tail = sum(counts), len(counts), (1 - CONFIDENCE) / 2
    return (flights, n, tuple((np.sum(normalised, axis=0) / n).tolist()),
            (float(stats.chi2.ppf(tail, flights) / flights),
             float(stats.chi2.ppf(1 - tail, flights) / flights)))


def detection_delays(result: FlightResult) -> dict[str, tuple[float, float, list]] | None:
    """A single-step flight: fault -> (size, onset, per mode the delay s from the onset to
    the first alarm at or after it, None if never)."""
    if result.group not in bus.FAULTS:
        return None
    j = bus.FAULTS.index(result.group)
    profile = result.scenario.profiles[j]
    after = result.t >= profile.onset_s
    delays = []
    for m in range(len(MODES)):
        hits = np.flatnonzero(result.alarm[m, :, j] & after)
        delays.append(float(result.t[hits[0]] - profile.onset_s) if hits.size else None)
    return {result.group: (profile.value, profile.onset_s, delays)}
