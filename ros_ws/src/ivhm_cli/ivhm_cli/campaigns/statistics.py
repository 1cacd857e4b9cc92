"""Campaign statistics in one streaming pass over flights.jsonl in index order: each flight
record reduced to its :class:`FlightFacts` and fed to the accumulators (the settled windows,
the onsets, the healthy tail, and what other modules add with :func:`register_statistics`);
docs/campaigns.md defines each figure and the hook."""
from __future__ import annotations

import importlib
import json
import math
import re
from array import array
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy import stats

from ascent_sim.scenario import parse_scenario
from ascent_sim.sensors import DEFAULT_GRADE
from central_ivhm.alerts import DEFAULT_SIGNIFICANCE, DEFAULT_THRESHOLDS
from central_ivhm.estimator import EstimatorConfig
from ivhm_common.bus import FAULTS

PHASES: tuple[str, ...] = ('stage1', 'stage2')
#: The phase sets figures are given over: the whole flight, and each phase alone.
PHASE_SETS: dict[str, tuple[str, ...]] = {'aggregate': PHASES, **{p: (p,) for p in PHASES}}
ALARM_LEVELS = frozenset({'WARN', 'ERROR'})
NOISE_FREE = 'noise-free'
#: Fault-size bins of the detection figures (equal width over the drawn sizes).
SIZE_BINS = 6
CONFIDENCE = 0.95
#: An alarm larger than this multiple of the seeded size is a misdiagnosis.
OVERSIZE = 2.0
#: |f_hat| / sigma levels of the healthy-tail table (the last: the alerts' significance).
TAIL_LEVELS: tuple[float, ...] = (3.0, 4.0, round(DEFAULT_SIGNIFICANCE, 2))
#: The change test's design (the estimator's defaults): the least mean delay at its
#: false-alarm probability alpha is |ln alpha| / I (Lorden), plus the mean wait for a test.
DESIGN = EstimatorConfig()


def least_delay_s(size: float, sigma: float, window_s: float) -> float:
    """|ln alpha| / I + half the test period: the least mean delay of a change test at the
    design alpha for a step of ``size`` whose window of ``window_s`` after the onset
    estimates it with ``sigma``; I = size^2 / (2 sigma^2 window_s), the Kullback-Leibler
    information per second."""
    information = size ** 2 / (2.0 * sigma ** 2 * window_s)
    return (abs(math.log(DESIGN.single_change_probability)) / information
            + 0.5 * DESIGN.change_test_period_s)


@dataclass
class FlightFacts:
    """What the statistics need of one flight."""

    index: int
    grade: str
    #: Seeded faults (value != 0): fault -> (value percent, onset s, phase of the onset).
    seeded: dict[str, tuple[float, float, str]]
    #: Seeded faults' ramp durations (s; 0 = a step).
    ramp_s: dict[str, float]
    updates: dict[str, int]                        # phase -> number of updates
    alarm_updates: dict[str, dict[str, int]]       # fault -> phase -> updates alarmed
    any_alarm_updates: dict[str, int]              # phase -> updates alarmed on any fault
    first_alarm: dict[str, float]                  # fault -> first alarmed update t (any time)
    #: Faults alarmed in an update whose window holds a constant fault vector (no step or
    #: ramp of any fault inside it).
    settled_alarms: set[str]
    #: fault -> delay (s) from the onset to the first alarm at or after it; None = missed.
    detection_delay: dict[str, float | None]
    #: Estimation rows of the settled windows: fault index, phase index, error, sigma,
    #: bound (NaN if none), percent.
    estimation: np.ndarray = field(default_factory=lambda: np.empty((0, 5)))
    #: Every update, as read (alarm updates and across-onset windows included).
    all_updates: list[dict] = field(default_factory=list)
    #: An anomaly outside the model (scenario ``anomalies``) is seeded.
    anomalous: bool = False
    #: Per update of all_updates: its window holds a constant fault vector.
    constant: list[bool] = field(default_factory=list)
    #: Per update of all_updates: each fault's seeded value at the update's ``seen_until``
    #: (at the update time where it has none).
    seen_seeded: list[dict[str, float]] = field(default_factory=list)

    @property
    def fault_free(self) -> bool:
        """No modelled fault and no anomaly seeded."""
        return not self.seeded and not self.anomalous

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
              for f, p in profiles.items() if p.value != 0.0}
    updates = dict.fromkeys(PHASES, 0)
    alarm_updates = {f: dict.fromkeys(PHASES, 0) for f in FAULTS}
    any_alarm = dict.fromkeys(PHASES, 0)
    first_alarm: dict[str, float] = {}
    settled: set[str] = set()
    delay: dict[str, float | None] = dict.fromkeys(seeded)
    rows = []
    constant_windows = []
    seen_seeded = []
    for u in record['updates']:
        phase = _phase(u['t'], staging)
        updates[phase] += 1
        start, end = u['window'] or (u['t'], u['t'])
        any_alarm[phase] += any(u['alerts'][f] in ALARM_LEVELS for f in FAULTS)
        # The window model holds the fault vector constant: a window across a step or a
        # ramp of any fault measures the transition, not the estimator.
        constant = all(end < p.onset_s or start >= p.settled_s for p in profiles.values())
        constant_windows.append(constant)
        seen = u.get('seen_until') or {}
        seen_seeded.append({f: u['seeded'][f] if seen.get(f) is None
                            else float(scenario.fault_vector(seen[f])[j])
                            for j, f in enumerate(FAULTS)})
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
    return FlightFacts(record['index'], grade, seeded, {f: profiles[f].ramp_s for f in seeded},
                       updates, alarm_updates, any_alarm, first_alarm, settled, delay,
                       np.array(rows, dtype=float).reshape(-1, 5), record['updates'],
                       any(p.value != 0.0 for p in scenario.anomalies.values()),
                       constant_windows, seen_seeded)


# ----------------------------------------------------------------------------- reading
_INDEX = re.compile(rb'\{"index": (\d+)[,}]')


def read_records(path: Path) -> Iterator[dict]:
    """The flight records of a flights.jsonl in file order, skipping an unfinished last
    line."""
    with path.open() as lines:
        for line in lines:
            if line.endswith('\n'):
                yield json.loads(line)


def records_by_index(path: Path, below: int | None = None) -> Iterator[dict]:
    """The flight records of a flights.jsonl in index order (those with index < ``below``),
    one at a time: a first pass notes each whole line's index and offset (16 bytes a
    flight), the second reads the lines in index order."""
    where = []
    with path.open('rb') as lines:
        offset = 0
        for line in lines:
            if not line.endswith(b'\n'):
                break
            match = _INDEX.match(line)
            index = int(match[1]) if match else json.loads(line)['index']
            if below is None or index < below:
                where.append((index, offset))
            offset += len(line)
        where.sort()
        for _, offset in where:
            lines.seek(offset)
            yield json.loads(lines.readline())


# ----------------------------------------------------------------------------- helpers
def _quantile(values, q: float) -> float | None:
    return float(np.quantile(values, q)) if len(values) else None


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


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


def exact_interval(k: int, n: int, confidence: float = CONFIDENCE) -> list[float] | None:
    """Clopper-Pearson (exact) interval of a binomial proportion k / n."""
    if not n:
        return None
    tail = (1 - confidence) / 2
    return [0.0 if k == 0 else float(stats.beta.ppf(tail, k, n - k + 1)),
            1.0 if k == n else float(stats.beta.ppf(1 - tail, k + 1, n - k))]


def nees_interval(n: int, confidence: float = CONFIDENCE) -> list[float] | None:
    """Where the mean of n independent chi-square(1) values lies with ``confidence``."""
    if not n:
        return None
    tail = (1 - confidence) / 2
    return [float(stats.chi2.ppf(tail, n) / n), float(stats.chi2.ppf(1 - tail, n) / n)]


class Samples:
    """Pairs (size, delay) of seeded flights, compact (16 bytes each); delay NaN = none."""

    def __init__(self):
        self.size, self.delay = array('d'), array('d')

    def add(self, size: float, delay: float | None) -> None:
        self.size.append(size)
        self.delay.append(math.nan if delay is None else delay)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.frombuffer(self.size), np.frombuffer(self.delay)


def size_bins(sizes: np.ndarray, delays: np.ndarray, bins: int = SIZE_BINS) -> list[dict]:
    """Detection probability (Wilson 95 % interval) and delay per bin of seeded size;
    ``delays`` NaN where the flight was not detected."""
    if not len(sizes):
        return []
    edges = np.linspace(sizes.min(), sizes.max(), bins + 1) if np.ptp(sizes) > 0 else (
        np.array([sizes.min(), sizes.max()]))
    where = np.clip(np.searchsorted(edges, sizes, side='right') - 1, 0, len(edges) - 2)
    table = []
    for b in range(len(edges) - 1):
        members = delays[where == b]
        found = members[np.isfinite(members)]
        table.append({'size': [float(edges[b]), float(edges[b + 1])], 'flights': len(members),
                      'detected': len(found),
                      'detection_probability': _rate(len(found), len(members)),
                      'detection_probability_interval': wilson_interval(len(found), len(members)),
                      'detection_delay_median_s': _quantile(found, 0.5),
                      'detection_delay_p95_s': _quantile(found, 0.95)})
    return table


def seeded_label(x: FlightFacts) -> str:
    """Row of the confusion table: 'none' or the seeded faults joined by '+'."""
    return '+'.join(f for f in FAULTS if f in x.seeded) or 'none'


# ----------------------------------------------------------------------------- the hook
class Statistics(Protocol):
    """An accumulator of campaign statistics: fed every flight once, in index order, then
    asked for its part of campaign.json (top-level keys of its own, JSON values)."""

    def add(self, record: dict, facts: FlightFacts) -> None: ...

    def result(self) -> dict: ...


#: Factories of the accumulators every campaign runs, in output order.
STATISTICS: list[Callable[[], Statistics]] = []
#: Modules that register further accumulators when imported (each calls
#: register_statistics); imported before a campaign's statistics run.
STATISTICS_MODULES: tuple[str, ...] = ('ivhm_cli.campaigns.anomaly',
                                       'ivhm_cli.campaigns.prognosis')


def register_statistics(factory: Callable[[], Statistics]) -> Callable[[], Statistics]:
    """Add an accumulator factory (a class) to every campaign's statistics; usable as a
    class decorator. Its result keys must be its own: a clash is an error at the end."""
    STATISTICS.append(factory)
    return factory


# ----------------------------------------------------------------------------- settled windows
class _Estimation:
    """Running sums of the estimation figures of one fault and phase."""

    def __init__(self):
        self.n = 0
        self.sq_err = self.nees = self.sq_bound = 0.0
        self.bounded = True

    def add(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        err, sigma, bound = rows[:, 2], rows[:, 3], rows[:, 4]
        self.n += len(rows)
        self.sq_err += float(np.sum(err ** 2))
        self.nees += float(np.sum((err / sigma) ** 2))
        self.bounded &= bool(np.isfinite(bound).all())
        if self.bounded:
            self.sq_bound += float(np.sum(bound ** 2))

    @staticmethod
    def figures(parts: list[_Estimation]) -> dict:
        n = sum(p.n for p in parts)
        if not n:
            return {'updates': 0, 'rmse': None, 'crlb': None, 'efficiency': None,
                    'nees': None, 'nees_interval': None}
        mse = sum(p.sq_err for p in parts) / n
        crlb = (math.sqrt(sum(p.sq_bound for p in parts) / n)
                if all(p.bounded for p in parts if p.n) else None)
        return {'updates': n, 'rmse': math.sqrt(mse), 'crlb': crlb,
                'efficiency': crlb ** 2 / mse if crlb is not None and mse > 0 else None,
                'nees': sum(p.nees for p in parts) / n, 'nees_interval': nees_interval(n)}


class _Detection:
    """Running counts of the detection figures of one fault over one phase set."""

    def __init__(self):
        self.free = self.free_updates = self.free_alarms = self.alarmed_flights = 0
        self.seeded = Samples()

    def add(self, x: FlightFacts, fault: str, phases: tuple[str, ...]) -> None:
        if x.fault_free:
            self.free += 1
            self.free_updates += sum(x.updates[p] for p in phases)
            alarms = sum(x.alarm_updates[fault][p] for p in phases)
            self.free_alarms += alarms
            self.alarmed_flights += alarms > 0
        elif fault in x.seeded and x.seeded[fault][2] in phases:
            self.seeded.add(x.seeded[fault][0], x.detection_delay[fault])

    def figures(self, fault: str) -> dict:
        sizes, delays = self.seeded.arrays()
        found = delays[np.isfinite(delays)]
        large = sizes >= DEFAULT_THRESHOLDS[fault].warn
        return {
            'false_alarm_rate_update': _rate(self.free_alarms, self.free_updates),
            'false_alarm_rate_flight': _rate(self.alarmed_flights, self.free),
            'false_alarm_flight_interval': wilson_interval(self.alarmed_flights, self.free),
            'fault_free_flights': self.free,
            'seeded_flights': len(sizes),
            'missed_detection_rate': _rate(len(sizes) - len(found), len(sizes)),
            'missed_detection_rate_above_warn': _rate(
                int(np.sum(np.isnan(delays[large]))), int(np.sum(large))),
            'detection_delay_median_s': _quantile(found, 0.5),
            'detection_delay_p95_s': _quantile(found, 0.95),
            'by_size': size_bins(sizes, delays),
        }


class SettledStatistics:
    """``flights``, ``aggregate`` (whole flights), ``by_phase``, ``confusion``,
    ``confusion_settled`` and ``false_alarms``: the estimation figures over the settled
    windows, the detection figures from the first alarm of any kind."""

    def __init__(self):
        self.flights = 0
        self.estimation = {(f, p): _Estimation() for f in FAULTS for p in PHASES}
        self.detection = {(f, s): _Detection() for f in FAULTS for s in PHASE_SETS}
        self.confusion: dict[str, dict[str, int]] = {}
        self.confusion_settled: dict[str, dict[str, int]] = {}
        self.free = self.free_alarmed = self.free_updates = self.free_alarmed_updates = 0

    def add(self, record: dict, x: FlightFacts) -> None:
        self.flights += 1
        rows = x.estimation
        for (f, p), part in self.estimation.items():
            part.add(rows[(rows[:, 0] == FAULTS.index(f)) & (rows[:, 1] == PHASES.index(p))])
        for (f, s), part in self.detection.items():
            part.add(x, f, PHASE_SETS[s])
        label = seeded_label(x)
        for table, alarmed in ((self.confusion, set(x.first_alarm)),
                               (self.confusion_settled, x.settled_alarms)):
            row = table.setdefault(label, {'flights': 0, **dict.fromkeys(FAULTS, 0), 'none': 0})
            row['flights'] += 1
            for f in alarmed:
                row[f] += 1
            row['none'] += not alarmed
        if x.fault_free:
            self.free += 1
            self.free_alarmed += x.false_alarm
            self.free_updates += sum(x.updates.values())
            self.free_alarmed_updates += sum(x.any_alarm_updates.values())

    def _per_fault(self, phase_set: str) -> dict[str, dict]:
        return {f: {**_Estimation.figures([self.estimation[f, p] for p in PHASE_SETS[phase_set]]),
                    **self.detection[f, phase_set].figures(f)} for f in FAULTS}

    def result(self) -> dict:
        return {
            'flights': self.flights,
            'aggregate': self._per_fault('aggregate'),
            'by_phase': {p: self._per_fault(p) for p in PHASES},
            'confusion': self.confusion,
            'confusion_settled': self.confusion_settled,
            'false_alarms': {'fault_free_flights': self.free, 'flights_alarmed': self.free_alarmed,
                             'rate_flight': _rate(self.free_alarmed, self.free),
                             'rate_flight_interval': wilson_interval(self.free_alarmed, self.free),
                             'rate_flight_exact_interval': exact_interval(self.free_alarmed,
                                                                          self.free),
                             'rate_update': _rate(self.free_alarmed_updates, self.free_updates),
                             'rate_update_exact_interval': exact_interval(
                                 self.free_alarmed_updates, self.free_updates)},
        }


# ----------------------------------------------------------------------------- onsets
def shape(x: FlightFacts, fault: str) -> str:
    return 'ramp' if x.ramp_s[fault] > 0.0 else 'step'


def _alarmed(u: dict, f: str) -> bool:
    return u['alerts'][f] in ALARM_LEVELS


def correct_alarm(u: dict, fault: str, size: float) -> bool:
    """An alarm on ``fault`` with the seeded sign and at most OVERSIZE times its size."""
    estimate = u['estimate'][fault]
    return (_alarmed(u, fault) and estimate * size > 0.0
            and abs(estimate) <= OVERSIZE * abs(size))


def isolated(u: dict, fault: str) -> bool:
    """The update names ``fault`` alone: no other fault alarmed, and its ambiguity group
    (``isolation``, where the record has one) is that fault or empty."""
    group = u.get('isolation') or [fault]
    return list(group) == [fault] and not any(_alarmed(u, f) for f in FAULTS if f != fault)


def _change_onset(u: dict, fault: str) -> tuple[float, float] | None:
    """(onset_s, onset_sigma_s) of an update that fitted a change of ``fault`` starting
    inside its window, if any (a 'ramp_end' change's break is where the ramp ended)."""
    change = u.get('change')
    if not isinstance(change, dict) or change.get('shape') == 'ramp_end':
        return None
    faults = change.get('faults') or ([change['hypothesis']] if change.get('hypothesis')
                                      in FAULTS else [])
    onset, sigma = change.get('onset_s'), change.get('onset_sigma_s')
    if fault not in faults or onset is None or not math.isfinite(onset):
        return None
    return onset, (sigma if sigma is not None else math.nan)


class _OnsetRow:
    """Running figures of single-fault flights of one fault and shape (step or ramp)."""

    def __init__(self):
        self.flights = self.false_isolation = self.wrong_sign = self.oversize = 0
        self.ambiguous = 0
        self.misdiagnosed = 0
        self.wrongly_named = dict.fromkeys(FAULTS, 0)
        self.correct = Samples()           # size, onset to first correct alarm
        self.isolate = array('d')          # onset to first isolated correct alarm
        self.detect = array('d')           # onset to first alarm of any fault
        self.undetected_above_warn = self.above_warn = 0
        self.onset_err, self.onset_z = array('d'), array('d')
        #: Step flights alarmed correctly: onset to the first correct alarm, and the least
        #: mean delay (least_delay_s) from the first window after the onset.
        self.delay, self.least_delay = array('d'), array('d')

    def add(self, x: FlightFacts, fault: str) -> None:
        size, onset, _ = x.seeded[fault]
        self.flights += 1
        named, wrong_sign, oversize = set(), False, False
        first_correct = first_isolated = first_any = None
        onset_fit = None
        ambiguous = False
        for u in x.all_updates:
            after = u['t'] >= onset
            # An ambiguity group that holds the seeded fault names none of its members
            # alone: its other members are not falsely isolated.
            group = u.get('isolation') or []
            in_group = len(group) > 1 and fault in group
            ambiguous |= in_group and _alarmed(u, fault)
            for f in FAULTS:
                if _alarmed(u, f) and not (in_group and f in group):
                    named.add(f)
            if _alarmed(u, fault):
                est = u['estimate'][fault]
                wrong_sign |= est * size <= 0.0
                oversize |= abs(est) > OVERSIZE * abs(size)
            if after and first_any is None and any(_alarmed(u, f) for f in FAULTS):
                first_any = u['t'] - onset
            if after and first_correct is None and correct_alarm(u, fault, size):
                first_correct = u['t'] - onset
            if (after and first_isolated is None and correct_alarm(u, fault, size)
                    and isolated(u, fault)):
                first_isolated = u['t'] - onset
            if onset_fit is None:
                onset_fit = _change_onset(u, fault)
        others = named - {fault}
        self.false_isolation += bool(others)
        self.ambiguous += ambiguous
        for f in others:
            self.wrongly_named[f] += 1
        self.wrong_sign += wrong_sign
        self.oversize += oversize
        self.misdiagnosed += wrong_sign or oversize
        self.correct.add(size, first_correct)
        if first_isolated is not None:
            self.isolate.append(first_isolated)
        if first_any is not None:
            self.detect.append(first_any)
        if abs(size) >= DEFAULT_THRESHOLDS[fault].warn:
            self.above_warn += 1
            self.undetected_above_warn += first_any is None
        settled = next((u for u in x.all_updates if u['window'][0] >= onset
                        and u['observable'][fault]), None)
        if shape(x, fault) == 'step' and first_correct is not None and settled is not None:
            self.delay.append(first_correct)
            self.least_delay.append(least_delay_s(size, settled['sigma'][fault],
                                                  settled['window'][1] - settled['window'][0]))
        if onset_fit is not None:
            err = onset_fit[0] - onset
            self.onset_err.append(err)
            self.onset_z.append(err / onset_fit[1] if onset_fit[1] > 0 else math.nan)

    def result(self) -> dict:
        sizes, delays = self.correct.arrays()
        found = delays[np.isfinite(delays)]
        err, z = np.frombuffer(self.onset_err), np.frombuffer(self.onset_z)
        z = z[np.isfinite(z)]
        n = self.flights
        return {
            'flights': n,
            'false_isolation_flights': self.false_isolation,
            'false_isolation_rate': _rate(self.false_isolation, n),
            'false_isolation_interval': wilson_interval(self.false_isolation, n),
            'wrongly_named': self.wrongly_named,
            'ambiguous_flights': self.ambiguous,
            'misdiagnosis_flights': self.misdiagnosed,
            'misdiagnosis_rate': _rate(self.misdiagnosed, n),
            'misdiagnosis_interval': wilson_interval(self.misdiagnosed, n),
            'wrong_sign_flights': self.wrong_sign,
            'oversize_flights': self.oversize,
            'correct_alarm_flights': len(found),
            'correct_alarm_delay_median_s': _quantile(found, 0.5),
            'correct_alarm_delay_p95_s': _quantile(found, 0.95),
            'correct_alarm_by_size': size_bins(sizes, delays),
            'least_delay_mean_s': _mean(self.least_delay),
            'delay_over_least': (_mean(self.delay) / _mean(self.least_delay)
                                 if len(self.delay) else None),
            'onset_fits': len(err),
            'onset_error_rms_s': math.sqrt(float(np.mean(err ** 2))) if len(err) else None,
            'onset_nees': _mean(z ** 2),
            'onset_nees_interval': nees_interval(len(z)),
            'dx': {
                'false_positive_rate': None,   # filled by OnsetStatistics (all flights)
                'false_negative_rate': _rate(self.undetected_above_warn, self.above_warn),
                'mean_time_to_detect_s': _mean(self.detect),
                'mean_time_to_isolate_s': _mean(self.isolate),
                'isolated_flights': len(self.isolate),
            },
        }


class OnsetStatistics:
    """``onsets``: per shape (step, ramp) and seeded fault, over single-fault flights and
    every update (windows across the onset and alarm updates included); ``dx``: the
    DX-competition figures per fault in one table."""

    def __init__(self):
        self.rows = {(s, f): _OnsetRow() for s in ('step', 'ramp') for f in FAULTS}
        self.flights = 0
        self.false_positive = dict.fromkeys(FAULTS, 0)

    def add(self, record: dict, x: FlightFacts) -> None:
        self.flights += 1
        if len(x.seeded) == 1:
            (fault,) = x.seeded
            self.rows[shape(x, fault), fault].add(x, fault)
        for f in FAULTS:
            # An alarm on f while f is not present: not seeded, or before its onset.
            onset = x.seeded[f][1] if f in x.seeded else math.inf
            self.false_positive[f] += any(_alarmed(u, f) and u['t'] < onset
                                          for u in x.all_updates)

    def result(self) -> dict:
        onsets = {s: {f: self.rows[s, f].result() for f in FAULTS if self.rows[s, f].flights}
                  for s in ('step', 'ramp')}
        dx = {}
        for f in FAULTS:
            parts = [self.rows[s, f] for s in ('step', 'ramp')]
            above = sum(p.above_warn for p in parts)
            detect = np.concatenate([np.frombuffer(p.detect) for p in parts])
            isolate = np.concatenate([np.frombuffer(p.isolate) for p in parts])
            dx[f] = {'flights': self.flights,
                     'seeded_flights': sum(p.flights for p in parts),
                     'false_positive_rate': _rate(self.false_positive[f], self.flights),
                     'false_positive_interval': wilson_interval(self.false_positive[f],
                                                                self.flights),
                     'false_negative_rate': _rate(sum(p.undetected_above_warn for p in parts),
                                                  above),
                     'mean_time_to_detect_s': _mean(detect),
                     'mean_time_to_isolate_s': _mean(isolate)}
            for s in ('step', 'ramp'):
                if f in onsets[s]:
                    onsets[s][f]['dx']['false_positive_rate'] = dx[f]['false_positive_rate']
        return {'onsets': onsets, 'dx': dx}


# ----------------------------------------------------------------------------- healthy tail
def healthy_z(x: FlightFacts) -> Iterator[tuple[int, float]]:
    """(fault index, f_hat / sigma) of every observable update of a fault-free flight."""
    if not x.fault_free:
        return
    for u in x.all_updates:
        for j, f in enumerate(FAULTS):
            sigma = u['sigma'][f]
            if u['observable'][f] and sigma > 0:
                yield j, u['estimate'][f] / sigma


class HealthyTail:
    """``healthy_tail``: per fault, the observable updates of fault-free flights with
    |f_hat| / sigma above each TAIL_LEVELS level against N(0, 1)'s expectation for as many
    tests, and the largest |f_hat| / sigma."""

    def __init__(self):
        self.tests = np.zeros(len(FAULTS), dtype=int)
        self.above = np.zeros((len(FAULTS), len(TAIL_LEVELS)), dtype=int)
        self.largest = np.zeros(len(FAULTS))

    def add(self, record: dict, x: FlightFacts) -> None:
        for j, z in healthy_z(x):
            self.tests[j] += 1
            self.above[j] += [abs(z) > level for level in TAIL_LEVELS]
            self.largest[j] = max(self.largest[j], abs(z))

    def result(self) -> dict:
        table = {}
        for j, f in enumerate(FAULTS):
            n = int(self.tests[j])
            levels = []
            for k, level in enumerate(TAIL_LEVELS):
                p = 2.0 * stats.norm.sf(level)
                seen = int(self.above[j, k])
                levels.append({'level': level, 'observed': seen, 'expected': n * p,
                               # P(at least this many) for independent N(0, 1) tests
                               'p_value': float(stats.binom.sf(seen - 1, n, p)) if n else None,
                               'rate': _rate(seen, n),
                               'rate_exact_interval': exact_interval(seen, n)})
            table[f] = {'tests': n, 'max_abs_z': float(self.largest[j]) if n else None,
                        'levels': levels}
        return {'healthy_tail': table}


class _ZSums:
    """Running count, sum of z^2 and largest |z| of one fault and part."""

    def __init__(self):
        self.n, self.z2, self.largest = 0, 0.0, 0.0

    def add(self, z: float) -> None:
        self.n += 1
        self.z2 += z * z
        self.largest = max(self.largest, abs(z))

    def result(self) -> dict:
        return {'updates': self.n, 'mean_z2': self.z2 / self.n if self.n else None,
                'max_abs_z': self.largest if self.n else None}


class UpdateConsistency:
    """``consistency``: per fault, z = (f_hat - f) / sigma over every observable update of
    the flights without an unmodelled anomaly (f the seeded value at the update's
    ``seen_until``, what its data can show: after a step, the ramp's value then), split into
    windows across a transition of any fault and windows of constant faults; mean z^2 (1
    if sigma is honest) and max |z|. ``across_onset_now``: the windows across a transition
    with f the seeded value at the update's time."""

    PARTS = ('all', 'across_onset', 'constant', 'across_onset_now')

    def __init__(self):
        self.sums = {(f, part): _ZSums() for f in FAULTS for part in self.PARTS}

    def add(self, record: dict, x: FlightFacts) -> None:
        if x.anomalous:
            return
        for u, constant, seen in zip(x.all_updates, x.constant, x.seen_seeded):
            part = 'constant' if constant else 'across_onset'
            for f in FAULTS:
                sigma = u['sigma'][f]
                if u['observable'][f] and sigma > 0:
                    z = (u['estimate'][f] - seen[f]) / sigma
                    self.sums[f, 'all'].add(z)
                    self.sums[f, part].add(z)
                    if not constant:
                        self.sums[f, 'across_onset_now'].add(
                            (u['estimate'][f] - u['seeded'][f]) / sigma)

    def result(self) -> dict:
        return {'consistency': {f: {part: self.sums[f, part].result() for part in self.PARTS}
                                for f in FAULTS}}


register_statistics(SettledStatistics)
register_statistics(OnsetStatistics)
register_statistics(HealthyTail)
register_statistics(UpdateConsistency)


# ----------------------------------------------------------------------------- a campaign
class CampaignStatistics:
    """Every registered accumulator over all flights and per noise grade."""

    def __init__(self, factories: Iterable[Callable[[], Statistics]] | None = None):
        if factories is None:
            for module in STATISTICS_MODULES:
                importlib.import_module(module)
        self.factories = list(STATISTICS if factories is None else factories)
        self.all = [make() for make in self.factories]
        self.grades: dict[str, list[Statistics]] = {}

    def add(self, record: dict) -> FlightFacts:
        x = flight_facts(record)
        grade = self.grades.setdefault(x.grade, [make() for make in self.factories])
        for part in (*self.all, *grade):
            part.add(record, x)
        return x

    @staticmethod
    def _merge(parts: list[Statistics]) -> dict:
        merged: dict = {}
        for part in parts:
            result = part.result()
            clash = merged.keys() & result.keys()
            if clash:
                raise ValueError(f'{type(part).__name__}: campaign.json key {sorted(clash)[0]!r} '
                                 f'given twice')
            merged.update(result)
        return merged

    def result(self) -> dict:
        return {**self._merge(self.all),
                'by_grade': {g: self._merge(self.grades[g]) for g in sorted(self.grades)}}


def campaign_statistics(records: Iterable[dict]) -> dict:
    """The statistics of the flights ``records`` (fed in the order given: index order for a
    result independent of the order flights finished in)."""
    acc = CampaignStatistics()
    for record in records:
        acc.add(record)
    return acc.result()


def campaign_file_statistics(path: Path, below: int | None = None) -> dict:
    """The statistics of a flights.jsonl (flights with index < ``below``), by one streaming
    pass in index order."""
    return campaign_statistics(records_by_index(path, below))


# ----------------------------------------------------------------------------- text tables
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


def onset_table(summary: dict) -> str:
    """Per grade, shape and seeded fault, the onset figures and the DX figures, as text."""
    columns = (('flights', 'flights', 'd'), ('false iso', 'false_isolation_rate', '.3f'),
               ('ambiguous', 'ambiguous_flights', 'd'), ('misdiag', 'misdiagnosis_rate', '.3f'), ('wrong sign', 'wrong_sign_flights', 'd'),
               ('>2x', 'oversize_flights', 'd'),
               ('corr med', 'correct_alarm_delay_median_s', '.1f'),
               ('corr p95', 'correct_alarm_delay_p95_s', '.1f'),
               ('least', 'least_delay_mean_s', '.2f'), ('ratio', 'delay_over_least', '.1f'),
               ('onset rms', 'onset_error_rms_s', '.2f'), ('onset nees', 'onset_nees', '.2f'))
    dx_columns = (('FP rate', 'false_positive_rate', '.3f'), ('FN rate', 'false_negative_rate',
                                                              '.3f'),
                  ('MTTD', 'mean_time_to_detect_s', '.1f'),
                  ('MTTI', 'mean_time_to_isolate_s', '.1f'))
    head = (f"{'grade':<11} {'shape':<5} {'fault':<20} " + ' '.join(f'{c[0]:>10}' for c in columns)
            + ' ' + ' '.join(f'{c[0]:>8}' for c in dx_columns))
    lines = [head, '-' * len(head)]
    for grade, part in summary['by_grade'].items():
        for s, rows in part['onsets'].items():
            for f, row in rows.items():
                lines.append(f'{grade:<11} {s:<5} {f:<20} ' + ' '.join(
                    _cell(row[key], spec, 10) for _, key, spec in columns) + ' ' + ' '.join(
                    _cell(row['dx'][key], spec, 8) for _, key, spec in dx_columns))
    return '\n'.join(lines)


def tail_table(summary: dict) -> str:
    """Per grade and fault: healthy updates above each |f_hat| / sigma level, observed
    against expected for N(0, 1)."""
    head = f"{'grade':<11} {'fault':<20} {'tests':>8} " + ' '.join(
        f"{'>' + format(level, 'g'):>16}" for level in TAIL_LEVELS) + f" {'max |z|':>8}"
    lines = [head, '-' * len(head)]
    for grade, part in summary['by_grade'].items():
        for f, row in part['healthy_tail'].items():
            cells = ' '.join(f"{l['observed']:>6} / {l['expected']:<8.3g}" for l in row['levels'])
            lines.append(f"{grade:<11} {f:<20} {row['tests']:>8} {cells} "
                         f"{_cell(row['max_abs_z'], '.2f', 8)}")
    return '\n'.join(lines)
