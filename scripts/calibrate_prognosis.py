#!/usr/bin/env python3
"""Measures the prognosis propagation's model error against the simulator and writes
ascent_prognosis/model_error.json: noise-free flights with faults from lift-off, the
prognosis flown at every 10 s update time from the simulator's bus state with the true
faults (no estimation error), the (propagated - simulated) delta-v margin and cut-off time
per update time over the flights (the cut-off time over those that reach orbit): mean (removed as a bias) and standard deviation (added
to the prediction's sigma). docs/prognosis.md shows the table."""
from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'scripts'))

from ascent_prognosis.prognosis import MODEL_ERROR_FILE, BusState, ModelError, Prognosis  # noqa: E402
from ascent_sim.outcome import flight_outcome  # noqa: E402
from ascent_sim.scenario import parse_scenario  # noqa: E402
from ascent_sim.simulator import simulate  # noqa: E402
from ivhm_common import bus  # noqa: E402

THRUST_LOSSES = (0.0, 2.0, 4.0, 6.0, 7.0, 8.0, 10.0, 12.0)
DRAG_INCREASES = (0.0, 4.0)
PITCH_SENSOR_GAINS = (0.0, 0.5)
UPDATE_TIMES_S = np.arange(25.0, 380.0, 10.0)


def errors() -> tuple[np.ndarray, np.ndarray]:
    """(flights, update times) arrays of margin and cut-off errors, NaN past the end."""
    margin, cutoff = [], []
    for thrust, drag, pitch in itertools.product(THRUST_LOSSES, DRAG_INCREASES,
                                                 PITCH_SENSOR_GAINS):
        faults = {bus.THRUST_LOSS: thrust, bus.DRAG_INCREASE: drag,
                  bus.PITCH_SENSOR_GAIN: pitch}
        flight = simulate(parse_scenario({'name': 'calibration', 'faults': faults}))
        truth = flight_outcome(flight)
        prognosis = Prognosis(ModelError.none())
        row_m, row_c = [], []
        for t in UPDATE_TIMES_S:
            if t > flight.t[-1]:
                row_m.append(np.nan)
                row_c.append(np.nan)
                continue
            k = int(np.argmin(np.abs(flight.t - t)))
            estimate = dict(zip(bus.FAULTS, flight.fault[k]))
            record = prognosis.update(BusState.from_state(float(flight.t[k]), flight.state[k]),
                                      estimate, dict.fromkeys(bus.FAULTS, 0.0), 1.0)
            row_m.append(record['delta_v_margin_ft_s'] - truth['delta_v_margin_ft_s'])
            row_c.append(record['cutoff_time_s'] - truth['cutoff_time_s']
                         if truth['reached_orbit'] else np.nan)
        margin.append(row_m)
        cutoff.append(row_c)
    return np.array(margin), np.array(cutoff)


def main() -> int:
    margin, cutoff = errors()
    table = {
        't_s': UPDATE_TIMES_S.tolist(),
        'margin_bias_ft_s': np.nanmean(margin, axis=0).tolist(),
        'margin_sigma_ft_s': np.nanstd(margin, axis=0, ddof=1).tolist(),
        'cutoff_bias_s': np.nanmean(cutoff, axis=0).tolist(),
        'cutoff_sigma_s': np.nanstd(cutoff, axis=0, ddof=1).tolist(),
        'flights': int(margin.shape[0]),
    }
    MODEL_ERROR_FILE.write_text(json.dumps(table, indent=1) + '\n', encoding='utf-8')
    for row in zip(*(table[k] for k in ('t_s', 'margin_bias_ft_s', 'margin_sigma_ft_s',
                                          'cutoff_bias_s', 'cutoff_sigma_s'))):
        print('{:6.0f} {:8.1f} {:6.1f} {:8.3f} {:6.3f}'.format(*row))
    print(f'{MODEL_ERROR_FILE} ({table["flights"]} flights)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
