"""Parametric alerts from the fault estimates, in the paper's style ("ENGINE THRUST IS 5%
BELOW THE NOMINAL", Section 1), and the unmodeled-anomaly alert. ROS-free. The decision
(large and significant at a stated false-alarm probability), held and unobservable faults
and anomaly windows: docs/estimator.md, "Alerts" and "Unmodeled anomalies".
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from scipy.special import ndtri

from central_ivhm.estimator import ALARM_LEVELS, EstimatorConfig, Update
from ivhm_common import bus, monitors


@dataclass(frozen=True)
class Thresholds:
    """Alert thresholds of one fault on |estimate| (percent)."""

    warn: float
    error: float

    def __post_init__(self):
        if not 0.0 < self.warn <= self.error:
            raise ValueError(f'thresholds need 0 < warn <= error, not {self.warn}, {self.error}')


#: Each fault's record's thresholds (the paper's faults: WARN at 40 to 50 % of the paper's
#: seeded fault, so that the paper scenario warns on every fault; ERROR at or beyond the
#: top of the fault's Fig. 6 axis).
DEFAULT_THRESHOLDS: dict[str, Thresholds] = {
    f.name: Thresholds(warn=f.warn_pct, error=f.error_pct) for f in monitors.FAULTS}
#: The flight the false-alarm probability is per: the paper's ascent, lift-off to engine
#: cut-off (s).
PAPER_FLIGHT_S = 370.0


def scheduled_updates(flight_s: float, config: EstimatorConfig = EstimatorConfig()) -> int:
    """The receding-horizon updates of a flight of ``flight_s``: the first once the window
    is full, then one every update period."""
    first_s = config.window_samples * bus.SAMPLE_INTERVAL_S
    return math.floor((flight_s - first_s) / config.update_period_s + 1e-9) + 1


def alert_tests_per_flight(flight_s: float, config: EstimatorConfig = EstimatorConfig()) -> int:
    """The per-fault alert tests of a flight: its scheduled updates and the change tests
    of the filling first window (whose constant faults are judged), times the faults."""
    return (scheduled_updates(flight_s, config) + config.filling_tests) * config.n_faults


#: The per-flight false-alarm probability the significance is designed for, over the
#: alert tests of the paper's flight.
FALSE_ALARM_PER_FLIGHT = 1e-3
TESTS_PER_FLIGHT = alert_tests_per_flight(PAPER_FLIGHT_S)


def significance_for(false_alarm_per_flight: float, tests_per_flight: int) -> float:
    """z such that tests_per_flight two-sided tests |f_hat| >= z sigma of a healthy
    vehicle (f_hat ~ N(0, sigma^2)) raise an alert with at most that probability per
    flight (Bonferroni: it holds however the tests are correlated)."""
    return float(-ndtri(false_alarm_per_flight / tests_per_flight / 2.0))


#: |estimate| / sigma required for WARN or ERROR.
DEFAULT_SIGNIFICANCE = significance_for(FALSE_ALARM_PER_FLIGHT, TESTS_PER_FLIGHT)

# The text after the label for a positive and a negative estimate, formatted with |estimate|.
_PHRASES: dict[str, tuple[str, str]] = {f.name: f.phrases for f in monitors.FAULTS}


@dataclass(frozen=True)
class Alert:
    """The alert of one fault: level OK, WARN or ERROR, and its message."""

    fault: str
    level: str
    message: str


def fault_alert(fault: str, estimate: float, sigma: float, observable: bool,
                thresholds: Thresholds, significance: float = DEFAULT_SIGNIFICANCE,
                held_from: float | None = None) -> Alert:
    """The alert for one fault estimate and its sigma (percent). ``held_from``: the window
    end (s) a not-observable fault's estimate is carried forward from, None if none."""
    label = bus.FAULT_LABELS[fault]
    if not observable and held_from is None:
        return Alert(fault, 'OK', f'{label} NOT OBSERVABLE IN THIS WINDOW')
    suffix = '' if observable else f' (held since {held_from:.1f} s, not observable)'
    size = abs(estimate)
    significant = size >= significance * sigma
    if significant and size >= thresholds.error:
        level = 'ERROR'
    elif significant and size >= thresholds.warn:
        level = 'WARN'
    elif observable or size < thresholds.warn:
        return Alert(fault, 'OK', f'{label} WITHIN LIMITS{suffix}')
    else:
        level = 'OK'
    positive, negative = _PHRASES[fault]
    text = (positive if estimate > 0 else negative).format(size)
    return Alert(fault, level, f'{label} {text}{suffix}')


def anomaly_alert(update: Update) -> Alert:
    """The unmodeled-anomaly alert of an update."""
    if update.anomaly_level == 'OK':
        return Alert(bus.UNMODELED_ANOMALY, 'OK', f'NO {bus.ANOMALY_LABEL}')
    since = update.anomaly_since
    held = f' since {since:.1f} s' if since is not None and since < update.t else ''
    return Alert(bus.UNMODELED_ANOMALY, update.anomaly_level,
                 f'{bus.ANOMALY_LABEL}: {", ".join(update.anomaly_channels)} not explained'
                 f'{held}, fit chi^2/dof {update.fit_ratio:.3g}')


def update_alerts(update: Update,
                  thresholds: Mapping[str, Thresholds] = DEFAULT_THRESHOLDS,
                  significance: float = DEFAULT_SIGNIFICANCE) -> dict[str, Alert]:
    """The alert of every fault of an update, in FAULTS order, then the unmodeled-anomaly
    alert. Where the update's change could not be isolated to one fault
    (``Update.isolation``, best first), an alarm of its best fault names the whole group,
    each member at its level: "ENGINE THRUST OR GIMBAL ACTUATOR ..."; in an anomaly
    window every fault is OK, its message marked."""
    alerts = {f: fault_alert(f, update.estimate[f], update.sigma[f], update.observable[f],
                             thresholds[f], significance, update.held_from.get(f))
              for f in bus.FAULTS}
    group = update.isolation
    if len(group) > 1 and alerts[group[0]].level in ALARM_LEVELS:
        best = alerts[group[0]]
        named = ' OR '.join(bus.FAULT_LABELS[f] for f in group)
        message = named + best.message[len(bus.FAULT_LABELS[group[0]]):] + ' (AMBIGUOUS)'
        for f in group:
            alerts[f] = Alert(f, best.level, message)
    anomaly = anomaly_alert(update)
    if anomaly.level != 'OK':
        alerts = {f: Alert(f, 'OK', f'{a.message} (not judged: {bus.ANOMALY_LABEL.lower()})')
                  for f, a in alerts.items()}
    return {**alerts, bus.UNMODELED_ANOMALY: anomaly}


def update_levels(update: Update) -> dict[str, str]:
    """The alert level of every fault of an update, and of the unmodeled anomaly, with the
    default thresholds."""
    return {f: a.level for f, a in update_alerts(update).items()}
