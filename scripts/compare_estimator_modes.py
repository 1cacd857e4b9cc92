#!/usr/bin/env python3
"""Compare the estimator modes (window, persistent, monotone) on the same seeded flights.

RMSE ratios, NEES, constraint checks and step-fault detection delays as markdown tables on
stdout, everything as JSON in --out, progress on stderr; the command and the tables:
docs/persistent_estimation.md.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ascent_model.faults import FaultProfile
from ascent_sim.scenario import Scenario
from central_ivhm.modes import MODES
from ivhm_offline import mode_comparison as mc
from ivhm_cli.estimator_options import EstimatorOptionError, parse_estimator_options
from ivhm_common import bus

GRADES = ('navigation', 'tactical')
#: Step sizes (percent) of the detection-delay flights: the paper's seeded value and twice it.
STEP_SIZES = dict(zip(bus.FAULTS, ((1.0, 2.0), (4.0, 8.0), (25.0, 50.0), (0.5, 1.0))))


def _jobs(flights: int, steps: int, seed: int) -> list[tuple[int, str, Scenario]]:
    """(index, group, scenario): the acceptance-like draws, then ``steps`` single steps per
    fault and size at random onsets; every one is estimated in every grade."""
    jobs = [(index, *mc.draw_scenario(index, seed)) for index in range(flights)]
    index = flights
    for fault, sizes in STEP_SIZES.items():
        for size in sizes:
            for _ in range(steps):
                rng = np.random.default_rng([seed, index])
                jobs.append((index, fault, Scenario(
                    name=f'step-{fault}-{size:g}-{index}',
                    faults={fault: FaultProfile(size, float(rng.uniform(*mc.DRAWS[fault][1])))},
                    noise_seed=int(rng.integers(2 ** 31)))))
                index += 1
    return jobs


def _run(job, options, cache) -> list[mc.FlightResult]:
    index, group, scenario = job
    flight = mc.true_flight(scenario, cache)
    return [mc.estimate_flight(index, group, grade, scenario, flight, options)
            for grade in GRADES]


def _ratio_cell(cell: mc.CellStats | None, m: int) -> str:
    if cell is None:
        return '-'
    low, high = cell.ratio_interval[m]
    return f'{cell.ratio[m]:.2f} [{low:.2f}, {high:.2f}]'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--flights', type=int, default=64, help='acceptance-like flights')
    parser.add_argument('--steps', type=int, default=4,
                        help='step flights per fault, size and grade (detection delays)')
    parser.add_argument('--seed', type=int, default=15)
    parser.add_argument('--workers', type=int, default=1)
    parser.add_argument('--cache', type=Path, default=None,
                        help='directory of simulated flights to reuse (a pickle per fault draw)')
    parser.add_argument('--estimator', action='append', default=[], metavar='KEY=VALUE',
                        help='estimator parameters for every mode (not mode)')
    parser.add_argument('--out', type=Path, default=Path('runs/compare_modes.json'))
    args = parser.parse_args(argv)
    try:
        options = parse_estimator_options(args.estimator)
    except EstimatorOptionError as bad:
        print(f'compare_estimator_modes.py: error: {bad}', file=sys.stderr)
        return 2
    if 'mode' in options:
        print('compare_estimator_modes.py: error: --estimator mode: every mode is run',
              file=sys.stderr)
        return 2
    jobs = _jobs(args.flights, args.steps, args.seed)
    start, results = time.monotonic(), []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for k, result in enumerate(pool.map(_run, jobs, [options] * len(jobs),
                                            [args.cache] * len(jobs)), 1):
            results.extend(result)
            print(f'\rflight {k}/{len(jobs)}  {time.monotonic() - start:.0f} s',
                  end='', file=sys.stderr, flush=True)
    print(file=sys.stderr)
    acceptance = [r for r in results if r.index < args.flights]
    steps = [r for r in results if r.index >= args.flights]
    report = _report(acceptance, steps, options, args)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1))
    return 0


def _report(acceptance, steps, options, args) -> dict:
    rng = np.random.default_rng(args.seed)
    out = {'flights': len(acceptance), 'step_flights': len(steps), 'seed': args.seed,
           'estimator': options, 'modes': list(MODES), 'cells': [], 'weak': [], 'delays': []}
    print(f'## RMSE ratio to the window GLS (95 % bootstrap over flights), seed {args.seed}\n')
    print('| grade | fault | phase | flights | updates | window RMSE % | persistent | '
          'monotone | NEES window | NEES persistent | NEES monotone | NEES 95 % |')
    print('|' + '---|' * 12)
    for grade in GRADES:
        flights = [r for r in acceptance if r.grade == grade]
        for j, fault in enumerate(bus.FAULTS):
            for p, phase in enumerate(mc.PHASES):
                cell = mc.cell_stats(flights, j, p, rng=rng)
                if cell is None:
                    continue
                out['cells'].append({'grade': grade, 'fault': fault, 'phase': phase,
                                     **cell.__dict__})
                low, high = cell.nees_interval
                print(f'| {grade} | {fault} | {phase} | {cell.n_flights} | {cell.n_updates} | '
                      f'{cell.rmse[0]:.3g} | {_ratio_cell(cell, 1)} | {_ratio_cell(cell, 2)} | '
                      + ' | '.join(f'{v:.2f}' for v in cell.nees)
                      + f' | [{low:.2f}, {high:.2f}] |')
    print('\n## Weak windows: updates where the window GLS cannot observe the fault\n')
    print('| grade | fault | phase | flights | updates | window RMSE % | persistent | monotone |')
    print('|' + '---|' * 8)
    for grade in GRADES:
        flights = [r for r in acceptance if r.grade == grade]
        for j, fault in enumerate(bus.FAULTS):
            for p, phase in enumerate(mc.PHASES):
                cell = mc.cell_stats(flights, j, p, select=lambda r, j=j: ~r.observable[0, :, j],
                                     rng=rng)
                if cell is None:
                    continue
                out['weak'].append({'grade': grade, 'fault': fault, 'phase': phase,
                                    **cell.__dict__})
                print(f'| {grade} | {fault} | {phase} | {cell.n_flights} | {cell.n_updates} | '
                      f'{cell.rmse[0]:.3g} | {_ratio_cell(cell, 1)} | {_ratio_cell(cell, 2)} |')
    checks = mc.constraint_checks(acceptance + steps, options)
    out['constraints'] = checks
    print(f'\n## Constraints over {len(acceptance) + len(steps)} flights '
          f'({checks["estimates_per_mode"]} estimates per mode)\n')
    print('| mode | lowest estimate % | largest fall / monotone tolerance |')
    print('|---|---|---|')
    for mode in MODES:
        print(f'| {mode} | {checks["lowest_estimate"][mode]:.3g} | '
              f'{checks["largest_fall_in_tolerances"][mode]:.3g} |')
    print('\n## Step faults: NEES after the onset (windows wholly after it that observe '
          'the fault)\n')
    print('| grade | fault | flights | updates | NEES window | persistent | monotone | 95 % |')
    print('|' + '---|' * 8)
    out['step_nees'] = []
    for grade in GRADES:
        for j, fault in enumerate(bus.FAULTS):
            nees = mc.step_nees([r for r in steps if r.grade == grade], j)
            if nees is None:
                continue
            flights, n, values, (low, high) = nees
            out['step_nees'].append({'grade': grade, 'fault': fault, 'flights': flights,
                                     'updates': n, 'nees': values, 'interval': [low, high]})
            print(f'| {grade} | {fault} | {flights} | {n} | '
                  + ' | '.join(f'{v:.2f}' for v in values) + f' | [{low:.2f}, {high:.2f}] |')
    print(f'\n## Step faults: detection delay (s, onset to the first WARN/ERROR), '
          f'{args.steps} flights per fault, size and grade\n')
    print('| fault | size % | grade | detected window / persistent / monotone | '
          'median delay window | persistent | monotone | median paired difference |')
    print('|' + '---|' * 8)
    for fault, sizes in STEP_SIZES.items():
        for size in sizes:
            for grade in GRADES:
                delays = [mc.detection_delays(r)[fault][2] for r in steps
                          if r.group == fault and r.grade == grade
                          and r.scenario.profiles[bus.FAULTS.index(fault)].value == size]
                detected = [sum(d[m] is not None for d in delays) for m in range(len(MODES))]
                medians = [np.median([d[m] for d in delays if d[m] is not None])
                           if detected[m] else None for m in range(len(MODES))]
                paired = [d[1] - d[0] for d in delays if d[0] is not None and d[1] is not None]
                out['delays'].append({'fault': fault, 'size': size, 'grade': grade,
                                      'delays': delays})
                print(f'| {fault} | {size:g} | {grade} | '
                      + ' / '.join(f'{k}/{len(delays)}' for k in detected) + ' | '
                      + ' | '.join('-' if v is None else f'{v:.0f}' for v in medians) + ' | '
                      + (f'{np.median(paired):+.0f}' if paired else '-') + ' |')
    return out


if __name__ == '__main__':
    sys.exit(main())
