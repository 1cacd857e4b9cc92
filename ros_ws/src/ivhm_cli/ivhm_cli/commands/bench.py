"""``ivhm bench``: performance figures of the distributed pipeline, with recording at full
speed, against the offline one, as one JSON object (its keys: docs/command_line.md)."""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from pathlib import Path

from ascent_sim.scenario import load_scenario
from ivhm_common import bus
from ivhm_cli.results.traffic import read_counts
from ivhm_cli.options import DEFAULT_SCENARIO, non_negative, positive_duration

HELP = 'performance figures (JSON on stdout): distributed with recording against offline'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--duration', type=non_negative, default=None,
                        help='end the flight early (s; default: to engine cut-off)')
    parser.add_argument('--scenario', default=str(DEFAULT_SCENARIO))
    parser.add_argument('--out', metavar='DIR', default=str(Path('runs', 'bench')),
                        help='where the benchmark run leaves its bag, logs and summary')


def needs_ros(args: argparse.Namespace) -> bool:
    return True


def main(args: argparse.Namespace) -> int:
    """Performance figures as one JSON object on stdout (progress on stderr)."""
    positive_duration(args.duration)
    print(json.dumps(run_bench(Path(args.scenario), args.duration, Path(args.out)), indent=1))
    return 0


def machine() -> dict:
    """What the figures were measured on."""
    model = next((line.split(':', 1)[1].strip()
                  for line in Path('/proc/cpuinfo').read_text().splitlines()
                  if line.startswith('model name')), platform.processor())
    return {'cpus': os.cpu_count(), 'cpu_model': model, 'python': platform.python_version(),
            'system': platform.platform()}


def run_bench(scenario_file: Path, duration_s: float | None, out_dir: Path) -> dict:
    from ivhm_cli.flight.distributed import run_distributed
    from ivhm_cli.flight.nodes import simulator
    from ivhm_offline.flight import run_offline
    scenario = load_scenario(scenario_file)
    load_before = os.getloadavg()[0]
    with contextlib.redirect_stdout(sys.stderr):   # stdout carries only the JSON
        summary = run_distributed(simulator(scenario_file, duration_s, 0.0), scenario, out_dir)
    # Timed warm, as a campaign worker flies: the compiled kernels loaded from numba's disk
    # cache and the noise calibration read by a first flight.
    run_offline(scenario, duration_s)
    start = time.monotonic()
    offline = run_offline(scenario, duration_s)
    offline_wall_s = time.monotonic() - start

    distributed = summary['updates']
    if len(distributed) != len(offline.updates):
        raise RuntimeError(f'{len(distributed)} distributed updates, {len(offline.updates)} offline')
    max_diff = max((abs(record['estimate'][f] - update.estimate[f])
                    for record, update in zip(distributed, offline.updates) for f in bus.FAULTS),
                   default=0.0)
    prognosis = summary.get('prognosis') or []
    if len(prognosis) != len(offline.prognosis):
        raise RuntimeError(f'{len(prognosis)} distributed prognoses, '
                           f'{len(offline.prognosis)} offline')
    cpu_ms = sorted(1e3 * p['cpu_s'] for p in prognosis)
    flight_s = summary['duration_s']
    flight_wall_s = read_counts(out_dir / 'counts' / f'{bus.NODE_NAMES["ascent_sim"]}.json')['wall_s']
    messages = _messages_per_node(out_dir, summary)
    return {
        'scenario': scenario.name,
        'flight_s': flight_s,
        'wall_s': summary['wall_s'],
        'realtime_factor': flight_s / summary['wall_s'],
        'flight_wall_s': flight_wall_s,
        'flight_realtime_factor': flight_s / flight_wall_s,
        'offline_wall_s': offline_wall_s,
        'offline_realtime_factor': flight_s / offline_wall_s,
        'lost': summary['lost'],
        'max_estimate_diff': max_diff,
        'updates': len(distributed),
        'prognosis_cpu_ms_per_update': {'median': cpu_ms[len(cpu_ms) // 2] if cpu_ms else None,
                                        'max': cpu_ms[-1] if cpu_ms else None},
        'max_prognosis_margin_diff': max(
            (abs(d['delta_v_margin_ft_s'] - o['delta_v_margin_ft_s'])
             for d, o in zip(prognosis, offline.prognosis)), default=0.0),
        'topics': summary['topics'],
        'cpu_s': summary['cpu_s'],
        'cpu_us_per_message': {name: 1e6 * cpu / messages[name]
                               for name, cpu in summary['cpu_s'].items()
                               if cpu is not None and messages.get(name)},
        'machine': machine(),
        # Other work on the machine distorts the wall times (not the CPU seconds).
        'load_average_1min': {'before': load_before, 'after': os.getloadavg()[0]},
        'run_dir': str(out_dir),
    }


def _messages_per_node(out_dir: Path, summary: dict) -> dict[str, int]:
    """Messages each node received and published (the recorder: every recorded one)."""
    messages = {'recorder': sum(t.get('recorded', 0) for t in summary['topics'].values())}
    for path in (out_dir / 'counts').glob('*.json'):
        counts = read_counts(path)
        messages[path.stem] = sum(counts['published'].values()) + sum(counts['received'].values())
    return messages
