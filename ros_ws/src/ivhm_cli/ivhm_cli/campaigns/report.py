"""``ivhm report CAMPAIGN_DIR``: PNG figures of a campaign (flights.jsonl in one streaming
pass, and campaign.json), one panel per fault and one colour per noise grade; what each
figure shows: docs/campaigns.md, "Figures"."""
from __future__ import annotations

import json
from array import array
from collections import Counter
from pathlib import Path

import numpy as np
from scipy import stats

from central_ivhm.alerts import DEFAULT_SIGNIFICANCE, DEFAULT_THRESHOLDS
from ascent_model import anomalies
from ivhm_cli.campaigns import anomaly, statistics
from ivhm_cli.campaigns.statistics import FlightFacts, Samples
from ivhm_cli.results.report import PERCENT, _new_figure, save_figures
from ivhm_common import bus

#: The NEES range drawn (the end bins hold everything beyond; the means are of all values).
NEES_MAX = 30.0
NEES_EDGES = np.geomspace(1e-4, NEES_MAX, 40)
#: Most points of one scatter (per panel and grade).
MAX_POINTS = 20_000
#: The QQ figure's body: f_hat / sigma counted in bins of QQ_BIN within +-QQ_BODY; values
#: beyond are kept exactly (the tail is where the figure is read).
QQ_BODY = 3.0
QQ_BIN = 0.01


class Thinned:
    """At most ``cap`` (x, y) points of a stream, every stride-th one: the stride doubles
    (and every second kept point goes) whenever the cap is reached."""

    def __init__(self, cap: int = MAX_POINTS):
        self.cap, self.stride, self.seen = cap, 1, 0
        self.x, self.y = array('d'), array('d')

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        for xi, yi in zip(x, y):
            if self.seen % self.stride == 0:
                self.x.append(xi)
                self.y.append(yi)
                if len(self.x) >= self.cap:
                    self.x, self.y = self.x[::2], self.y[::2]
                    self.stride *= 2
            self.seen += 1

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.frombuffer(self.x), np.frombuffer(self.y)


class Quantiles:
    """The distribution of a stream of values: counts in fine bins over the body, the tails
    exactly; enough for a QQ figure whose tail points are the values themselves."""

    def __init__(self, body: float = QQ_BODY, width: float = QQ_BIN):
        self.edges = np.linspace(-body, body, int(round(2 * body / width)) + 1)
        self.counts = np.zeros(len(self.edges) - 1, dtype=np.int64)
        self.low, self.high = array('d'), array('d')

    def add(self, values: np.ndarray) -> None:
        inside = (values >= self.edges[0]) & (values < self.edges[-1])
        self.counts += np.histogram(values[inside], self.edges)[0]
        self.low.extend(values[values < self.edges[0]])
        self.high.extend(values[values >= self.edges[-1]])

    @property
    def n(self) -> int:
        return int(self.counts.sum()) + len(self.low) + len(self.high)

    def qq(self) -> tuple[np.ndarray, np.ndarray]:
        """(normal quantile, sample quantile) points: every tail value, and the upper edge of
        every occupied bin of the body, at the plotting position (k - 1/2) / n of the k-th
        smallest value (for an edge: k values at or below it)."""
        n = self.n
        low, high = np.sort(self.low), np.sort(self.high)
        occupied = self.counts > 0
        k = np.concatenate([np.arange(len(low)) + 1,
                            (len(low) + np.cumsum(self.counts))[occupied],
                            n - len(high) + np.arange(len(high)) + 1])
        q = np.concatenate([low, self.edges[1:][occupied], high])
        return stats.norm.ppf((k - 0.5) / n), q



class ReportData:
    """What the figures draw, accumulated flight by flight (per grade and fault)."""

    def __init__(self):
        self.delays: dict[tuple[str, str], Samples] = {}
        self.nees: dict[tuple[str, str], np.ndarray] = {}
        self.nees_sum: Counter = Counter()
        self.error_bound: dict[tuple[str, str], Thinned] = {}
        self.alarmed_updates: dict[str, Counter] = {}
        self.healthy: dict[tuple[str, str], Quantiles] = {}

    def add(self, record: dict, x: FlightFacts) -> None:
        for f in x.seeded:
            if x.detection_delay[f] is not None:
                self.delays.setdefault((x.grade, f), Samples()).add(x.seeded[f][0],
                                                                    x.detection_delay[f])
        for j, f in enumerate(bus.FAULTS):
            rows = x.estimation[x.estimation[:, 0] == j]
            if len(rows):
                nees = (rows[:, 2] / rows[:, 3]) ** 2
                counts = np.histogram(np.clip(nees, NEES_EDGES[0], NEES_EDGES[-1]), NEES_EDGES)[0]
                key = (x.grade, f)
                self.nees[key] = self.nees.get(key, 0) + counts
                self.nees_sum[key, 'sum'] += float(nees.sum())
                self.nees_sum[key, 'n'] += len(nees)
                bound = np.where(np.isfinite(rows[:, 4]), rows[:, 4], rows[:, 3])
                self.error_bound.setdefault(key, Thinned()).add(bound, np.abs(rows[:, 2]))
        if x.fault_free:
            self.alarmed_updates.setdefault(x.grade, Counter())[
                sum(x.any_alarm_updates.values())] += 1
            z = np.array(list(statistics.healthy_z(x))).reshape(-1, 2)
            for j, f in enumerate(bus.FAULTS):
                self.healthy.setdefault((x.grade, f), Quantiles()).add(z[z[:, 0] == j, 1])

    def grades(self) -> list[str]:
        return sorted({g for g, _ in (*self.nees, *self.delays)} | set(self.alarmed_updates))


def _fault_axes(title: str):
    figure = _new_figure(11.0, 7.5)
    figure.suptitle(title)
    return figure, dict(zip(bus.FAULTS, figure.subplots(2, 2).ravel()))


def _finish(ax, **settings) -> None:
    ax.set(**settings)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


def detection_probability_figure(summary: dict):
    figure, axes = _fault_axes('Detection probability against fault size (Wilson 95 %)')
    for f, ax in axes.items():
        for grade, part in summary['by_grade'].items():
            bins = [b for b in part['aggregate'][f]['by_size'] if b['flights']]
            if not bins:
                continue
            centre = np.array([np.mean(b['size']) for b in bins])
            p = np.array([b['detection_probability'] for b in bins])
            low, high = np.array([b['detection_probability_interval'] for b in bins]).T
            # clipped: rounding can put a bound a hair inside p = 0 or 1
            ax.errorbar(centre, p, yerr=np.clip([p - low, high - p], 0.0, None), marker='o',
                        capsize=3, label=grade)
        ax.axvline(DEFAULT_THRESHOLDS[f].warn, color='0.5', ls='--', label='WARN threshold')
        _finish(ax, title=bus.FAULT_LABELS[f], xlabel=f'seeded size ({PERCENT})',
               ylabel='detection probability', ylim=(-0.05, 1.05))
    return figure


def detection_delay_figure(summary: dict, data: ReportData):
    figure, axes = _fault_axes('Detection delay (onset to first WARN) against fault size')
    for f, ax in axes.items():
        for grade in data.grades():
            if (grade, f) not in data.delays:
                continue
            size, delay = data.delays[grade, f].arrays()
            line = ax.plot(size, delay, '.', alpha=0.4, label=grade)[0]
            bins = [b for b in summary['by_grade'][grade]['aggregate'][f]['by_size']
                    if b['detection_delay_median_s'] is not None]
            ax.plot([np.mean(b['size']) for b in bins],
                    [b['detection_delay_median_s'] for b in bins], '-',
                    color=line.get_color(), label=f'{grade}: median per size bin')
        _finish(ax, title=bus.FAULT_LABELS[f], xlabel=f'seeded size ({PERCENT})',
               ylabel='delay (s)')
    return figure


def nees_figure(data: ReportData):
    figure, axes = _fault_axes('NEES (error / sigma)^2 per update against chi-square(1)')
    widths = np.diff(NEES_EDGES)
    for f, ax in axes.items():
        for grade in data.grades():
            key = (grade, f)
            if key in data.nees:
                n = data.nees_sum[key, 'n']
                ax.stairs(data.nees[key] / (n * widths), NEES_EDGES,
                          label=f"{grade}: mean {data.nees_sum[key, 'sum'] / n:.2f} "
                                f"({n} updates)")
        x = np.sqrt(NEES_EDGES[1:] * NEES_EDGES[:-1])
        ax.plot(x, stats.chi2.pdf(x, 1), 'k--', label='chi-square, 1 degree of freedom')
        _finish(ax, title=bus.FAULT_LABELS[f], xscale='log', yscale='log', xlabel='NEES',
               ylabel='density')
    return figure


def error_bound_figure(data: ReportData):
    figure, axes = _fault_axes('|error| against the Cramer-Rao bound (posterior sigma where '
                               'no bound is recorded)')
    for f, ax in axes.items():
        for grade in data.grades():
            if (grade, f) in data.error_bound:
                bound, error = data.error_bound[grade, f].arrays()
                ax.loglog(bound, error, '.', alpha=0.3, label=grade)
        low, high = ax.get_xlim()
        for k in (1, 3):
            ax.plot([low, high], [k * low, k * high], 'k--' if k == 1 else 'k:',
                    label=f'{k} x bound')
        _finish(ax, title=bus.FAULT_LABELS[f], xlabel=f'bound ({PERCENT})',
               ylabel=f'|estimate - seeded| ({PERCENT})')
    return figure


def false_alarm_figure(data: ReportData):
    figure = _new_figure(8.0, 4.5)
    ax = figure.subplots()
    top = max((max(c) for c in data.alarmed_updates.values()), default=0)
    edges = np.arange(top + 2) - 0.5
    for grade, counts in sorted(data.alarmed_updates.items()):
        values = np.arange(top + 1)
        weights = np.array([counts[v] for v in values])
        ax.hist(values, bins=edges, weights=weights, histtype='step', lw=2,
                label=f'{grade}: {weights[1:].sum()} of {weights.sum()} flights alarmed')
    _finish(ax, title='False alarms per fault-free flight', xlabel='updates with any WARN or ERROR',
           ylabel='flights')
    return figure


def healthy_qq_figure(data: ReportData):
    figure, axes = _fault_axes('f_hat / sigma of fault-free flights against N(0, 1) '
                               '(observable updates)')
    for f, ax in axes.items():
        top = DEFAULT_SIGNIFICANCE
        for grade in data.grades():
            q = data.healthy.get((grade, f))
            if q is None or not q.n:
                continue
            normal, sample = q.qq()   # n > 0: at least one point
            ax.plot(normal, sample, '.', ms=3, label=f'{grade} ({q.n} updates)')
            top = max(top, float(np.max(np.abs(sample))), float(np.max(np.abs(normal))))
        ax.plot([-top, top], [-top, top], 'k--', lw=1, label='N(0, 1)')
        for sign in (-1, 1):
            ax.axhline(sign * DEFAULT_SIGNIFICANCE, color='tab:red', ls=':', lw=1,
                       label='alert significance' if sign > 0 else None)
        _finish(ax, title=bus.FAULT_LABELS[f], xlabel='normal quantile',
               ylabel='f_hat / sigma quantile')
    return figure


def anomaly_detection_figure(summary: dict):
    """Detection probability of each anomaly kind against its size, per grade."""
    figure = _new_figure(14.0, 4.5)
    figure.suptitle(f'Unmodeled-anomaly alarm within {anomaly.DETECTION_HORIZON_S:.0f} s '
                    'of onset against anomaly size (Wilson 95 %)')
    for kind, ax in zip(anomalies.ANOMALIES, figure.subplots(1, len(anomalies.ANOMALIES))):
        for grade, part in summary['anomalies'].items():
            bins = [b for b in part['kinds'].get(kind, {}).get('by_size', []) if b['flights']]
            if not bins:
                continue
            centre = np.array([np.mean(b['size']) for b in bins])
            p = np.array([b['detection_probability'] for b in bins])
            low, high = np.array([b['detection_probability_interval'] for b in bins]).T
            line = ax.errorbar(centre, p, yerr=np.clip([p - low, high - p], 0.0, None),
                               marker='o', capsize=3, label=grade)
            smallest = part['kinds'][kind]['smallest_size_detected_95']
            if smallest is not None:
                ax.axvline(smallest, color=line[0].get_color(), ls=':',
                           label=f'{grade}: 95 % from {smallest:.3g}')
        ax.axhline(anomaly.REQUIRED_PROBABILITY, color='0.5', ls='--')
        _finish(ax, title=kind, xlabel=f'|size| ({anomalies.UNITS[kind]})',
               ylabel='detection probability', ylim=(-0.05, 1.05))
    return figure


def write_campaign_report(campaign_dir: Path, out_dir: Path) -> list[Path]:
    """The figures of the campaign in ``campaign_dir`` as PNG files in ``out_dir``."""
    summary = json.loads((campaign_dir / 'campaign.json').read_text())
    data = ReportData()
    for record in statistics.records_by_index(campaign_dir / 'flights.jsonl',
                                                  below=summary['flights']):
        data.add(record, statistics.flight_facts(record))
    figures = {
        'detection_probability': detection_probability_figure(summary),
        'detection_delay': detection_delay_figure(summary, data),
        'nees': nees_figure(data),
        'error_vs_bound': error_bound_figure(data),
        'false_alarms': false_alarm_figure(data),
        'healthy_qq': healthy_qq_figure(data),
    }
    if any(part['kinds'] for part in summary.get('anomalies', {}).values()):
        figures['anomaly_detection'] = anomaly_detection_figure(summary)
    return save_figures(figures, out_dir)
