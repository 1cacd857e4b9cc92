"""Campaign statistics of the unmodeled-anomaly alarm (docs/campaigns.md defines each
figure): each flight record reduced to its :class:`AnomalyFacts`, kept by the registered
accumulator :class:`AnomalyStatistics`."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ascent_model.anomalies import ANOMALIES
from ivhm_cli.campaigns.statistics import FlightFacts, register_statistics, wilson_interval
from ivhm_common.bus import FAULTS, UNMODELED_ANOMALY

ALARM_LEVELS = frozenset({'WARN', 'ERROR'})
#: The time (s) from onset within which a detection counts for the "smallest size detected
#: in 95 % of flights" (issue 22).
DETECTION_HORIZON_S = 20.0
REQUIRED_PROBABILITY = 0.95
#: Size bins per anomaly kind (equal width over the drawn |sizes|).
SIZE_BINS = 6
SEVERAL = 'several'


@dataclass(frozen=True)
class AnomalyFacts:
    """What the anomaly statistics need of one flight."""

    grade: str
    kind: str | None            # the seeded anomaly (None: none; SEVERAL: more than one)
    size: float                 # |value| in the kind's unit (0 without)
    onset_s: float
    faulted: bool               # a modelled fault is seeded too
    #: Delay (s) from the onset to the first anomaly alarm at or after it; None = none.
    delay_s: float | None
    #: A named fault alarmed at or after the onset (for a flight without an anomaly: at all).
    named_alarm: bool
    #: An anomaly alarm before the onset (for a flight without an anomaly: at all).
    early_alarm: bool


def anomaly_facts(record: dict, grade: str) -> AnomalyFacts:
    """The anomaly facts of one flight record (flights.jsonl); ``grade`` its noise grade."""
    scenario = record['scenario']
    seeded = {k: _profile(v) for k, v in (scenario.get('anomalies') or {}).items()
              if _profile(v)[0] != 0.0}
    faulted = any(_profile(v)[0] != 0.0 for v in (scenario.get('faults') or {}).values())
    kind = None if not seeded else next(iter(seeded)) if len(seeded) == 1 else SEVERAL
    value, onset = seeded[kind] if kind in seeded else (0.0, min(
        (o for _, o in seeded.values()), default=float('inf')))
    delay, named, early = None, False, False
    for u in record['updates']:
        alerts = u['alerts']
        anomaly = alerts.get(UNMODELED_ANOMALY, 'OK') in ALARM_LEVELS
        after = u['t'] >= onset
        if anomaly and after and delay is None:
            delay = u['t'] - onset
        early |= anomaly and not after
        named |= after and any(alerts[f] in ALARM_LEVELS for f in FAULTS)
        if not seeded:
            early |= anomaly
            named |= any(alerts[f] in ALARM_LEVELS for f in FAULTS)
    return AnomalyFacts(grade, kind, abs(value), onset if seeded else 0.0, faulted, delay,
                        named, early)


def _profile(value) -> tuple[float, float]:
    """(value, onset s) of a profile in the scenario-file schema."""
    if isinstance(value, dict):
        return float(value['value']), float(value.get('onset', 0.0))
    return float(value), 0.0


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def kind_figures(facts: list[AnomalyFacts], wilson, bins: int = SIZE_BINS) -> dict:
    """The figures of the flights of one anomaly kind (and grade); ``wilson(k, n)``: the
    binomial interval. ``smallest_size_detected_95``: the lower edge of the smallest size bin
    from which every bin has the alarm within the horizon in at least 95 % of its flights;
    ``at_or_above_smallest``: the figures of the flights of that size or more."""
    sizes = np.array([x.size for x in facts])
    edges = (np.linspace(sizes.min(), sizes.max(), bins + 1) if np.ptp(sizes) > 0
             else np.array([sizes.min(), sizes.max()]))
    where = np.clip(np.searchsorted(edges, sizes, side='right') - 1, 0, len(edges) - 2)
    table = []
    for b in range(len(edges) - 1):
        members = [x for x, w in zip(facts, where) if w == b]
        table.append({'size': [float(edges[b]), float(edges[b + 1])], **_detection(members, wilson)})
    smallest = None
    for row in reversed(table):   # the smallest bin from which every larger one passes
        if not row['flights']:
            continue
        if row['detected_within_horizon'] < REQUIRED_PROBABILITY * row['flights']:
            break
        smallest = row['size'][0]
    return {**_detection(facts, wilson), 'by_size': table,
            'smallest_size_detected_95': smallest,
            'at_or_above_smallest': None if smallest is None else _detection(
                [x for x in facts if x.size >= smallest], wilson)}


def _detection(facts: list[AnomalyFacts], wilson) -> dict:
    n = len(facts)
    delays = [x.delay_s for x in facts if x.delay_s is not None]
    within = sum(d <= DETECTION_HORIZON_S for d in delays)
    named = [x for x in facts if x.named_alarm]
    return {
        'flights': n,
        'detected': len(delays),
        'detected_within_horizon': within,
        'detection_probability': _rate(within, n),
        'detection_probability_interval': wilson(within, n),
        'detection_delay_median_s': _quantile(delays, 0.5),
        'detection_delay_p95_s': _quantile(delays, 0.95),
        'named_fault_instead': sum(x.delay_s is None for x in named),
        'named_fault_as_well': sum(x.delay_s is not None for x in named),
        'named_fault_rate': _rate(len(named), n),
        'named_fault_interval': wilson(len(named), n),
        'alarm_before_onset': sum(x.early_alarm for x in facts),
    }


def _false_alarms(facts: list[AnomalyFacts], wilson) -> dict:
    n = len(facts)
    alarmed = sum(x.early_alarm for x in facts)
    return {'flights': n, 'flights_alarmed': alarmed, 'rate_flight': _rate(alarmed, n),
            'rate_flight_interval': wilson(alarmed, n)}


def anomaly_statistics(facts: Iterable[AnomalyFacts], wilson) -> dict:
    """campaign.json ``anomalies``: per grade, per seeded kind the detection figures, and
    the anomaly alarm's false alarms on flights without an anomaly (fault-free, and with
    modelled faults)."""
    facts = list(facts)
    out = {}
    for grade in sorted({x.grade for x in facts}):
        mine = [x for x in facts if x.grade == grade]
        clean = [x for x in mine if x.kind is None]
        out[grade] = {
            'false_alarms': {'fault_free': _false_alarms([x for x in clean if not x.faulted],
                                                         wilson),
                             'faulted': _false_alarms([x for x in clean if x.faulted], wilson)},
            'kinds': {k: kind_figures(kind, wilson) for k in ANOMALIES + (SEVERAL,)
                      if (kind := [x for x in mine if x.kind == k])},
        }
    return out


def anomaly_table(statistics: dict) -> str:
    """Per grade and kind: the smallest size detected in 95 % of flights within the horizon,
    and the figures over all drawn sizes, as text."""
    head = (f"{'grade':<11} {'anomaly':<26} {'flights':>7} {'P(det<=20s)':>12} "
            f"{'delay med':>9} {'delay p95':>9} {'named':>6} {'95 % size':>10}")
    lines = [head, '-' * len(head)]
    for grade, part in statistics.items():
        for kind, k in part['kinds'].items():
            size = k['smallest_size_detected_95']
            lines.append(
                f"{grade:<11} {kind:<26} {k['flights']:>7} "
                f"{_fmt(k['detection_probability'], '.3f'):>12} "
                f"{_fmt(k['detection_delay_median_s'], '.0f'):>9} "
                f"{_fmt(k['detection_delay_p95_s'], '.0f'):>9} "
                f"{k['named_fault_instead'] + k['named_fault_as_well']:>6} "
                f"{_fmt(size, '.3g'):>10}")
        fa = part['false_alarms']['fault_free']
        lines.append(f"{grade:<11} {'(no anomaly, fault-free)':<26} {fa['flights']:>7} "
                     f"anomaly alarms {fa['flights_alarmed']}")
    return '\n'.join(lines)


def _fmt(value: float | None, spec: str) -> str:
    return '-' if value is None else format(value, spec)


@register_statistics
class AnomalyStatistics:
    """The campaign accumulator of campaign.json ``anomalies`` (per grade inside)."""

    def __init__(self):
        self.facts: list[AnomalyFacts] = []

    def add(self, record: dict, facts: FlightFacts) -> None:
        self.facts.append(anomaly_facts(record, facts.grade))

    def result(self) -> dict:
        return {'anomalies': anomaly_statistics(self.facts, wilson_interval)}
