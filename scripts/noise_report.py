#!/usr/bin/env python3
"""The figures of docs/sensor_noise.md and docs/estimator.md on sensor noise, as markdown
on stdout: the per-sample sensor sigmas of each grade, the measured residual noise V per
channel against the paper's noise floor, and the seeded Monte Carlo consistency of the
estimates (mean z^2, max |z|, observability, alerts) with the bound against the sigma of
a few windows. Usage: scripts/noise_report.py [--seeds-navigation 20] [--seeds-tactical 10]"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ascent_sim import sensors
from ascent_sim.scenario import load_scenario
from ascent_sim.simulator import simulate
from central_ivhm.alerts import update_alerts
from central_ivhm.estimator import EstimatorConfig
from central_ivhm.whitening import noise_variance
from central_ivhm.noise_model import load_noise_model
from ivhm_offline.flight import estimate_flight, sensed_flight
from ivhm_common import bus

ROOT = Path(__file__).resolve().parents[1]


def sensor_table() -> list[str]:
    lines = ['| figure (1 sigma, one 0.1 s sample) | ' + ' | '.join(sensors.GRADES) + ' |',
             '|---|' + '---|' * len(sensors.GRADES)]
    rows = [(name, [getattr(sensors.sample_sigmas(g), name) for g in sensors.GRADES.values()])
            for name in sensors.SampleSigmas.__dataclass_fields__]
    lines += [f'| {name} | ' + ' | '.join(f'{v:.3g}' for v in values) + ' |'
              for name, values in rows]
    return lines


def v_table() -> list[str]:
    old = np.sqrt(noise_variance('channel_scaled', EstimatorConfig().residual_noise_fraction))
    lines = ['| channel | paper floor (old V) | ' + ' | '.join(
        f'{g}: white rms, min..max; bias rms' for g in sensors.GRADES) + ' |',
        '|---|---|' + '---|' * len(sensors.GRADES)]
    models = [load_noise_model(g) for g in sensors.GRADES]
    for c, channel in enumerate(bus.RESIDUAL_CHANNELS):
        cells = []
        for model in models:
            white = model.white_sigma[:, c]
            bias = np.sqrt(np.sum(model.bias_response[:, :, c] ** 2, axis=0))
            cells.append(f'{np.sqrt(np.mean(white ** 2)):.2g}, {white.min():.2g}..'
                         f'{white.max():.2g}; {np.sqrt(np.mean(bias ** 2)):.2g}')
        lines.append(f'| {channel} ({bus.UNITS[channel]}) | {old[c]:.2g} | '
                     + ' | '.join(cells) + ' |')
    return lines


def monte_carlo(flight, grade: str, seeds: int) -> list[list]:
    return [estimate_flight(sensed_flight(flight, sensors.SensorSuite(grade, 1.0, seed)),
                            {'noise_grade': grade}).updates for seed in range(seeds)]


def consistency_rows(name: str, grade: str, flights: list[list], seeded) -> list[str]:
    rows = []
    for f, s in zip(bus.FAULTS, seeded):
        z = np.array([(u.estimate[f] - s) / u.sigma[f] for updates in flights
                      for u in updates if u.observable[f]])
        ratio = np.array([u.sigma[f] / u.crlb[f] for updates in flights
                          for u in updates if u.observable[f]])
        alerted = sum(update_alerts(u)[f].level != 'OK' for updates in flights for u in updates)
        total = sum(len(updates) for updates in flights)
        stats = (f'{np.mean(z ** 2):.3f} | {np.max(np.abs(z)):.2f} | {np.median(ratio):.2f}'
                 if len(z) else '- | - | -')
        rows.append(f'| {name} | {grade} | {len(flights)} | {f} | {len(z)}/{total} | {stats} '
                    f'| {alerted} |')
    return rows


def bound_rows(updates: list) -> list[str]:
    rows = []
    for u in updates[::4]:
        rows.append(f'| {u.t:.0f} | ' + ' | '.join(
            f'{u.sigma[f]:.3g} / {u.crlb[f]:.3g}' + ('' if u.observable[f] else ' (n.o.)')
            for f in bus.FAULTS) + ' |')
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds-navigation', type=int, default=20)
    parser.add_argument('--seeds-tactical', type=int, default=10)
    args = parser.parse_args()
    seeds = {'navigation': args.seeds_navigation, 'tactical': args.seeds_tactical}
    print('### Sensor sigmas per sample\n\n' + '\n'.join(sensor_table()) + '\n')
    print('### Residual noise V per channel (measured; residual units)\n\n'
          + '\n'.join(v_table()) + '\n')
    table = ['| scenario | grade | flights | fault | observable updates | mean z^2 | max |z| '
             '| median sigma / bound | WARN or ERROR updates |', '|---' * 9 + '|']
    bounds = []
    for name in ('paper', 'nominal'):
        flight = simulate(replace(load_scenario(ROOT / 'scenarios' / f'{name}.yaml'),
                                  noise_seed=None))
        seeded = flight.scenario.fault_vector(0.0)
        for grade, n in seeds.items():
            print(f'  {name} {grade}: {n} flights', file=sys.stderr, flush=True)
            flights = monte_carlo(flight, grade, n)
            table += consistency_rows(name, grade, flights, seeded)
            if name == 'paper':
                bounds += [f'\n{grade}, seed 0: sigma / bound (percent) every 40 s\n',
                           '| t (s) | ' + ' | '.join(bus.FAULTS) + ' |', '|---' * 5 + '|']
                bounds += bound_rows(flights[0])
    print('### Consistency over seeded flights\n\n' + '\n'.join(table) + '\n')
    print('### The bound against the sigma\n' + '\n'.join(bounds))


if __name__ == '__main__':
    main()
