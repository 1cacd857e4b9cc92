#!/usr/bin/env python3
"""Measures the prognosis propagation's model error against the simulator (noise-free flights
from campaigns/prognosis.yaml's fault distributions, true faults) and writes
ascent_prognosis/model_error.json: per update time the mean (removed as a bias) and the
standard deviation (added to the sigma). The method and the table: docs/prognosis.md.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from ascent_prognosis.prognosis import MODEL_ERROR_FILE, BusState, ModelError, Prognosis
from ascent_sim.outcome import flight_outcome
from ascent_sim.scenario import parse_scenario
from ascent_sim.simulator import simulate
from ivhm_cli.campaigns.spec import load_campaign
from ivhm_common import bus

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGN = ROOT / 'campaigns' / 'prognosis.yaml'
SEED = 7
FLIGHTS = 60
UPDATE_TIMES_S = np.arange(25.0, 380.0, 10.0)


def errors() -> tuple[np.ndarray, np.ndarray]:
    """(flights, update times) arrays of margin and cut-off errors, NaN where not judged."""
    campaign = dataclasses.replace(load_campaign(CAMPAIGN), seed=SEED)
    margin = np.full((FLIGHTS, len(UPDATE_TIMES_S)), np.nan)
    cutoff = margin.copy()
    for i in range(FLIGHTS):
        _, drawn = campaign.draw(i)
        drawn.pop('noise', None)
        scenario = parse_scenario(drawn)
        settled = max((p.settled_s for p in scenario.profiles if p.value > 0.0), default=0.0)
        flight = simulate(scenario)
        truth = flight_outcome(flight)
        prognosis = Prognosis(ModelError.none())
        for j, t in enumerate(UPDATE_TIMES_S):
            if t > flight.t[-1]:
                break
            k = int(np.argmin(np.abs(flight.t - t)))
            record = prognosis.update(BusState.from_state(float(flight.t[k]), flight.state[k]),
                                      dict(zip(bus.FAULTS, flight.fault[k])),
                                      dict.fromkeys(bus.FAULTS, 0.0), 1.0)
            if t < settled:
                continue
            margin[i, j] = record['delta_v_margin_ft_s'] - truth['delta_v_margin_ft_s']
            if truth['reached_orbit']:
                cutoff[i, j] = record['cutoff_time_s'] - truth['cutoff_time_s']
    return margin, cutoff


def _column_stats(values: np.ndarray) -> tuple[list[float], list[float]]:
    """Mean and standard deviation per column (0 and 0 where fewer than two flights)."""
    counts = np.sum(np.isfinite(values), axis=0)
    safe = np.where(np.isfinite(values), values, 0.0)
    mean = np.where(counts > 0, safe.sum(axis=0) / np.maximum(counts, 1), 0.0)
    var = np.where(counts > 1, ((safe - mean) ** 2 * np.isfinite(values)).sum(axis=0)
                   / np.maximum(counts - 1, 1), 0.0)
    return mean.tolist(), np.sqrt(var).tolist()


def main() -> int:
    margin, cutoff = errors()
    margin_bias, margin_sigma = _column_stats(margin)
    cutoff_bias, cutoff_sigma = _column_stats(cutoff)
    table = {'t_s': UPDATE_TIMES_S.tolist(), 'margin_bias_ft_s': margin_bias,
             'margin_sigma_ft_s': margin_sigma, 'cutoff_bias_s': cutoff_bias,
             'cutoff_sigma_s': cutoff_sigma, 'flights': FLIGHTS, 'seed': SEED,
             'judged': np.sum(np.isfinite(margin), axis=0).tolist()}
    MODEL_ERROR_FILE.write_text(json.dumps(table, indent=1) + '\n', encoding='utf-8')
    for row in zip(*(table[k] for k in ('t_s', 'margin_bias_ft_s', 'margin_sigma_ft_s',
                                          'cutoff_bias_s', 'cutoff_sigma_s'))):
        print('{:6.0f} {:8.1f} {:6.1f} {:8.3f} {:6.3f}'.format(*row))
    print(f'{MODEL_ERROR_FILE} ({table["flights"]} flights)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
