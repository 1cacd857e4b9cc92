"""Campaign statistics: per fault and per flight phase, from the flight records of a
campaign (docs/campaigns.md defines each figure).

Estimation (updates where the fault is observable and the seeded fault vector constant
over the window): RMSE, the Cramer-Rao bound (rms of the per-update bound), efficiency bound^2 /
MSE, mean NEES (error / sigma)^2 with the chi-square 95 % interval of a consistent
estimator. Detection (alert WARN or ERROR): false-alarm rate per update and per flight on
fault-free flights, missed-detection rate and detection delay (onset to the first alarm
at or after it) overall and by fault size, and the isolation confusion table. Each
record is reduced to its :class:`FlightFacts` on reading, so that a campaign of any size
aggregates in one pass over flights.jsonl.
"""
from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from ascent_sim.scenario import parse_scenario
from ascent_sim.sensors import DEFAULT_GRADE
from central_ivhm.alerts import DEFAULT_THRESHOLDS
from ivhm_app import campaign_prognosis
from ivhm_common.bus import FAULTS

PHASES: tuple[str, ...] = ('stage1', 'stage2')
ALARM_LEVELS = frozenset({'WARN', 'ERROR'})
NOISE_FREE = 'noise-free'
#: Fault-size bins of the detection figures (equal width over the drawn sizes).
SIZE_BINS = 6
CONFIDENCE = 0.95


@dataclass
class FlightFacts:
    """What the statistics need of one flight."""

    index: int
    grade: str
    #: Seeded faults (value > 0): fault -> (value percent, onset s, phase of the onset).
    seeded: dict[str, tuple[float, float, str]]
    updates: dict[str, int]                        # phase -> number of updates
    alarm_updates: dict[str, dict[str, int]]       # fault -> phase -> updates alarmed
    any_alarm_updates: dict[str, int]              # phase -> updates alarmed on any fault
    first_alarm: dict[str, float]                  # fault -> first alarmed update t (any time)
    #: Faults alarmed in an update whose window holds a constant fault vector (no step or
    #: ramp of any fault inside it).
    settled_alarms: set[str]
    #: fault -> delay (s) from the onset to the first alarm at or after it; None = missed.
    detection_delay: dict[str, float | None]
    #: Estimation rows: fault index, phase index, error, sigma, bound (NaN if none), percent.
    estimation: np.ndarray = field(default_factory=lambda: np.empty((0, 5)))
    prognosis: campaign_prognosis.PrognosisFacts | None = None

    @property
    def fault_free(self) -> bool:
        return not self.seeded

    @property
    def false_alarm(self) -> bool:
        """A fault-free flight with any alarm."""
        return self.fault_free and bool(self.first_alarm)


def _phase(t_s: float, staging_time_s: float | None) -> str:
    return PHASES[0] if staging_time_s is None or t_s < staging_time_s else PHASES[1]


def flight_facts(record: dict) -> FlightFacts:
    scenario = parse_scenario(record['scenario'], f'flight {record["index"]}')
    staging = record.get('staging_time_s')
    noise = record['scenario'].get('noise')
    grade = noise.get('grade', DEFAULT_GRADE) if noise else NOISE_FREE
    profiles = dict(zip(FAULTS, scenario.profiles))
    seeded = {f: (p.value, p.onset_s, _phase(p.onset_s, staging))
              for f, p in profiles.items() if p.value > 0.0}
    updates = dict.fromkeys(PHASES, 0)
    alarm_updates = {f: dict.fromkeys(PHASES, 0) for f in FAULTS}
    any_alarm = dict.fromkeys(PHASES, 0)
    first_alarm: dict[str, float] = {}
    settled: set[str] = set()
    delay: dict[str, float | None] = dict.fromkeys(seeded)
    rows = []
    for u in record['updates']:
        phase = _phase(u['t'], staging)
        updates[phase] += 1
        start, end = u['window'] or (u['t'], u['t'])
        any_alarm[phase] += any(u['alerts'][f] in ALARM_LEVELS for f in FAULTS)
        # The window model holds the fault vector constant: a window across a step or a
        # ramp of any fault measures the transition, not the estimator.
        constant = all(end < p.onset_s or start >= p.settled_s for p in profiles.values())
        for j, f in enumerate(FAULTS):
            if u['alerts'][f] in ALARM_LEVELS:
                alarm_updates[f][phase] += 1
                first_alarm.setdefault(f, u['t'])
                if constant:
                    settled.add(f)
                if f in seeded and delay[f] is None and u['t'] >= seeded[f][1]:
                    delay[f] = u['t'] - seeded[f][1]
            if u['observable'][f] and constant:
                bound = (u.get('crlb') or {}).get(f)
                rows.append((j, PHASES.index(phase), u['estimate'][f] - u['seeded'][f],
                             u['sigma'][f], math.nan if bound is None else bound))
    return FlightFacts(record['index'], grade, seeded, updates, alarm_updates, any_alarm,
                       first_alarm, settled, delay, np.array(rows, dtype=float).reshape(-1, 5),
                       campaign_prognosis.flight_facts(record, grade))


def read_records(path: Path) -> Iterator[dict]:
    """The flight records of a flights.jsonl, skipping an unfinished last line."""
    with path.open() as lines:
        for line in lines:
            if line.endswith('\n'):
                yield json.loads(line)


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> list[float] | None:
    """Wilson score interval of a binomial proportion k / n."""
    if not n:
        return None
    z = stats.norm.ppf(0.5 + confidence / 2)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # exact ends at k = 0 and k = n, where rounding leaves a hair
    return [0.0 if k == 0 else centre - half, 1.0 if k == n else centre + half]


def nees_interval(n: int, confidence: float = CONFIDENCE) -> list[float] | None:
    """Where the mean of n independent chi-square(1) values lies with ``confidence``."""
    if not n:
        return None
    tail = (1 - confidence) / 2
    return [float(stats.chi2.ppf(tail, n) / n), float(stats.chi2.ppf(1 - tail, n) / n)]


def estimation_figures(rows: np.ndarray) -> dict:
    """RMSE, bound, efficiency, NEES of estimation rows (error, sigma, bound columns)."""
    n = len(rows)
    if not n:
        return {'updates': 0, 'rmse': None, 'crlb': None, 'efficiency': None, 'nees': None,
                'nees_interval': None}
    err, sigma, bound = rows[:, 2], rows[:, 3], rows[:, 4]
    mse = float(np.mean(err ** 2))
    has_bound = np.isfinite(bound).all()
    crlb = float(np.sqrt(np.mean(bound ** 2))) if has_bound else None
    return {'updates': n, 'rmse': math.sqrt(mse), 'crlb': crlb,
            'efficiency': crlb ** 2 / mse if crlb is not None and mse > 0 else None,
            'nees': float(np.mean((err / sigma) ** 2)), 'nees_interval': nees_interval(n)}


def detection_figures(facts: list[FlightFacts], fault: str, phases: tuple[str, ...]) -> dict:
    """False alarms, missed detections and delays of one fault, over the flights whose
    update (false alarms) or onset (detections) falls in ``phases``."""
    free = [x for x in facts if x.fault_free]
    free_updates = sum(x.updates[p] for x in free for p in phases)
    free_alarms = sum(x.alarm_updates[fault][p] for x in free for p in phases)
    alarmed_flights = sum(any(x.alarm_updates[fault][p] for p in phases) for x in free)
    seeded = [x for x in facts if fault in x.seeded and x.seeded[fault][2] in phases]
    delays = [x.detection_delay[fault] for x in seeded if x.detection_delay[fault] is not None]
    warn = DEFAULT_THRESHOLDS[fault].warn
    large = [x for x in seeded if x.seeded[fault][0] >= warn]
    return {
        'false_alarm_rate_update': _rate(free_alarms, free_updates),
        'false_alarm_rate_flight': _rate(alarmed_flights, len(free)),
        'false_alarm_flight_interval': wilson_interval(alarmed_flights, len(free)),
        'fault_free_flights': len(free),
        'seeded_flights': len(seeded),
        'missed_detection_rate': _rate(len(seeded) - len(delays), len(seeded)),
        'missed_detection_rate_above_warn': _rate(
            sum(x.detection_delay[fault] is None for x in large), len(large)),
        'detection_delay_median_s': _quantile(delays, 0.5),
        'detection_delay_p95_s': _quantile(delays, 0.95),
        'by_size': size_bins(seeded, fault),
    }


def size_bins(seeded: list[FlightFacts], fault: str, bins: int = SIZE_BINS) -> list[dict]:
    """Detection probability (Wilson 95 % interval) and delay per bin of seeded size."""
    if not seeded:
        return []
    sizes = np.array([x.seeded[fault][0] for x in seeded])
    edges = np.linspace(sizes.min(), sizes.max(), bins + 1) if np.ptp(sizes) > 0 else (
        np.array([sizes.min(), sizes.max()]))
    where = np.clip(np.searchsorted(edges, sizes, side='right') - 1, 0, len(edges) - 2)
    table = []
    for b in range(len(edges) - 1):
        members = [x for x, w in zip(seeded, where) if w == b]
        delays = [x.detection_delay[fault] for x in members
                  if x.detection_delay[fault] is not None]
        table.append({'size': [float(edges[b]), float(edges[b + 1])], 'flights': len(members),
                      'detected': len(delays),
                      'detection_probability': _rate(len(delays), len(members)),
                      'detection_probability_interval': wilson_interval(len(delays), len(members)),
                      'detection_delay_median_s': _quantile(delays, 0.5),
                      'detection_delay_p95_s': _quantile(delays, 0.95)})
    return table


def seeded_label(x: FlightFacts) -> str:
    """Row of the confusion table: 'none' or the seeded faults joined by '+'."""
    return '+'.join(f for f in FAULTS if f in x.seeded) or 'none'


def confusion(facts: list[FlightFacts], settled: bool = False) -> dict[str, dict[str, int]]:
    """Per seeded label: flights, flights alarmed on each fault, flights with no alarm;
    ``settled``: counting only the alarms of windows without a step or ramp inside."""
    table: dict[str, dict[str, int]] = {}
    for x in facts:
        alarmed = x.settled_alarms if settled else set(x.first_alarm)
        row = table.setdefault(seeded_label(x), {'flights': 0, **dict.fromkeys(FAULTS, 0),
                                                 'none': 0})
        row['flights'] += 1
        for f in alarmed:
            row[f] += 1
        row['none'] += not alarmed
    return table


def _per_fault(facts: list[FlightFacts], phases: tuple[str, ...]) -> dict[str, dict]:
    rows = np.concatenate([x.estimation for x in facts]) if facts else np.empty((0, 5))
    in_phase = np.isin(rows[:, 1], [PHASES.index(p) for p in phases])
    return {f: {**estimation_figures(rows[in_phase & (rows[:, 0] == j)]),
                **detection_figures(facts, f, phases)} for j, f in enumerate(FAULTS)}


def summarize(facts: list[FlightFacts]) -> dict:
    """aggregate (whole flight), by_phase, confusion and the any-fault false alarms."""
    free = [x for x in facts if x.fault_free]
    alarms = sum(x.false_alarm for x in free)
    updates = sum(sum(x.updates.values()) for x in free)
    alarmed_updates = sum(sum(x.any_alarm_updates.values()) for x in free)
    return {
        'flights': len(facts),
        'aggregate': _per_fault(facts, PHASES),
        'by_phase': {p: _per_fault(facts, (p,)) for p in PHASES},
        'confusion': confusion(facts),
        'confusion_settled': confusion(facts, settled=True),
        'false_alarms': {'fault_free_flights': len(free), 'flights_alarmed': alarms,
                         'rate_flight': _rate(alarms, len(free)),
                         'rate_flight_interval': wilson_interval(alarms, len(free)),
                         'rate_update': _rate(alarmed_updates, updates)},
    }


def campaign_statistics(facts: Iterable[FlightFacts]) -> dict:
    """The statistics of all flights, and the same per noise grade (``by_grade``)."""
    facts = sorted(facts, key=lambda x: x.index)
    grades = sorted({x.grade for x in facts})
    return {**summarize(facts),
            'by_grade': {g: summarize([x for x in facts if x.grade == g]) for g in grades},
            'prognosis': campaign_prognosis.campaign_figures(x.prognosis for x in facts)}


def _cell(value: float | None, spec: str, width: int) -> str:
    return ('-' if value is None else format(value, spec)).rjust(width)


def statistics_table(summary: dict) -> str:
    """Per noise grade and fault, the whole-flight figures of a campaign.json, as text."""
    columns = (('FA/flight', 'false_alarm_rate_flight', '.3f'),
               ('FA/update', 'false_alarm_rate_update', '.4f'),
               ('missed>=warn', 'missed_detection_rate_above_warn', '.3f'),
               ('delay med', 'detection_delay_median_s', '.0f'),
               ('delay p95', 'detection_delay_p95_s', '.0f'),
               ('rmse', 'rmse', '.3g'), ('crlb', 'crlb', '.3g'), ('eff', 'efficiency', '.2f'),
               ('nees', 'nees', '.3g'))
    head = f"{'grade':<11} {'fault':<20} " + ' '.join(f'{c[0]:>12}' for c in columns) + (
        f" {'nees 95 % if consistent':>24}")
    lines = [head, '-' * len(head)]
    for grade, part in summary['by_grade'].items():
        for f, a in part['aggregate'].items():
            interval = a['nees_interval']
            lines.append(f'{grade:<11} {f:<20} ' + ' '.join(
                _cell(a[key], spec, 12) for _, key, spec in columns) + ' ' + (
                f'[{interval[0]:.2f}, {interval[1]:.2f}]' if interval else '-').rjust(24))
    return '\n'.join(lines)
