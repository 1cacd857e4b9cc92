"""``ivhm.py report CAMPAIGN_DIR``: PNG figures of a campaign (its flights.jsonl and
campaign.json), one panel per fault, one colour per noise grade:

- ``detection_probability.png``: detection probability against seeded fault size (bins of
  campaign.json, Wilson 95 % intervals), the WARN threshold marked;
- ``detection_delay.png``: onset to first alarm against fault size, every detected flight
  and the per-bin median;
- ``nees.png``: histogram of the per-update NEES (error / sigma)^2 against the chi-square
  density with one degree of freedom that an honest sigma gives;
- ``error_vs_bound.png``: |error| of every estimate against its Cramer-Rao bound (the
  posterior sigma where the records carry no bound), with the lines 1x and 3x;
- ``false_alarms.png``: alarmed updates per fault-free flight;
- ``anomaly_detection.png`` (a campaign with anomalies): probability of the unmodeled-anomaly
  alarm within 20 s of onset against the anomaly's size, one panel per kind (Wilson 95 %).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy import stats

from ascent_model import anomalies
from central_ivhm.alerts import DEFAULT_THRESHOLDS
from ivhm_app import campaign_anomaly, campaign_stats
from ivhm_app.report import PERCENT, _new_figure, save_figures
from ivhm_common import bus

#: The NEES range drawn (the end bins hold everything beyond; the means are of all values).
NEES_MAX = 30.0


def _fault_axes(title: str):
    figure = _new_figure(11.0, 7.5)
    figure.suptitle(title)
    return figure, dict(zip(bus.FAULTS, figure.subplots(2, 2).ravel()))


def _finish(ax, **settings) -> None:
    ax.set(**settings)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


def _grades(facts: list[campaign_stats.FlightFacts]) -> list[str]:
    return sorted({x.grade for x in facts})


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


def detection_delay_figure(summary: dict, facts: list[campaign_stats.FlightFacts]):
    figure, axes = _fault_axes('Detection delay (onset to first WARN) against fault size')
    for f, ax in axes.items():
        for grade in _grades(facts):
            points = np.array([(x.seeded[f][0], x.detection_delay[f]) for x in facts
                               if x.grade == grade and x.detection_delay.get(f) is not None])
            if not len(points):
                continue
            line = ax.plot(points[:, 0], points[:, 1], '.', alpha=0.4, label=grade)[0]
            bins = [b for b in summary['by_grade'][grade]['aggregate'][f]['by_size']
                    if b['detection_delay_median_s'] is not None]
            ax.plot([np.mean(b['size']) for b in bins],
                    [b['detection_delay_median_s'] for b in bins], '-',
                    color=line.get_color(), label=f'{grade}: median per size bin')
        _finish(ax, title=bus.FAULT_LABELS[f], xlabel=f'seeded size ({PERCENT})',
               ylabel='delay (s)')
    return figure


def _rows(facts: list[campaign_stats.FlightFacts], grade: str, j: int) -> np.ndarray:
    rows = [x.estimation[x.estimation[:, 0] == j] for x in facts if x.grade == grade]
    return np.concatenate(rows) if rows else np.empty((0, 5))


def nees_figure(facts: list[campaign_stats.FlightFacts]):
    figure, axes = _fault_axes('NEES (error / sigma)^2 per update against chi-square(1)')
    edges = np.geomspace(1e-4, NEES_MAX, 40)
    for j, (f, ax) in enumerate(axes.items()):
        for grade in _grades(facts):
            rows = _rows(facts, grade, j)
            if len(rows):
                nees = (rows[:, 2] / rows[:, 3]) ** 2
                ax.hist(np.clip(nees, edges[0], edges[-1]), bins=edges, density=True,
                        histtype='step',
                        label=f'{grade}: mean {nees.mean():.2f} ({len(nees)} updates)')
        x = np.sqrt(edges[1:] * edges[:-1])
        ax.plot(x, stats.chi2.pdf(x, 1), 'k--', label='chi-square, 1 degree of freedom')
        _finish(ax, title=bus.FAULT_LABELS[f], xscale='log', yscale='log', xlabel='NEES',
               ylabel='density')
    return figure


def error_bound_figure(facts: list[campaign_stats.FlightFacts]):
    figure, axes = _fault_axes('|error| against the Cramer-Rao bound (posterior sigma where '
                               'no bound is recorded)')
    for j, (f, ax) in enumerate(axes.items()):
        for grade in _grades(facts):
            rows = _rows(facts, grade, j)
            if len(rows):
                bound = np.where(np.isfinite(rows[:, 4]), rows[:, 4], rows[:, 3])
                ax.loglog(bound, np.abs(rows[:, 2]), '.', alpha=0.3, label=grade)
        low, high = ax.get_xlim()
        for k in (1, 3):
            ax.plot([low, high], [k * low, k * high], 'k--' if k == 1 else 'k:',
                    label=f'{k} x bound')
        _finish(ax, title=bus.FAULT_LABELS[f], xlabel=f'bound ({PERCENT})',
               ylabel=f'|estimate - seeded| ({PERCENT})')
    return figure


def false_alarm_figure(facts: list[campaign_stats.FlightFacts]):
    figure = _new_figure(8.0, 4.5)
    ax = figure.subplots()
    free = [x for x in facts if x.fault_free]
    counts = {g: [sum(x.any_alarm_updates.values()) for x in free if x.grade == g]
              for g in _grades(free)}
    top = max((max(c) for c in counts.values() if c), default=0)
    edges = np.arange(top + 2) - 0.5
    for grade, c in counts.items():
        ax.hist(c, bins=edges, histtype='step', lw=2,
                label=f'{grade}: {sum(n > 0 for n in c)} of {len(c)} flights alarmed')
    _finish(ax, title='False alarms per fault-free flight', xlabel='updates with any WARN or ERROR',
           ylabel='flights')
    return figure


def anomaly_detection_figure(summary: dict):
    """Detection probability of each anomaly kind against its size, per grade."""
    figure = _new_figure(14.0, 4.5)
    figure.suptitle(f'Unmodeled-anomaly alarm within {campaign_anomaly.DETECTION_HORIZON_S:.0f} s '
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
        ax.axhline(campaign_anomaly.REQUIRED_PROBABILITY, color='0.5', ls='--')
        _finish(ax, title=kind, xlabel=f'|size| ({anomalies.UNITS[kind]})',
               ylabel='detection probability', ylim=(-0.05, 1.05))
    return figure


def write_campaign_report(campaign_dir: Path, out_dir: Path) -> list[Path]:
    """The figures of the campaign in ``campaign_dir`` as PNG files in ``out_dir``."""
    summary = json.loads((campaign_dir / 'campaign.json').read_text())
    facts = [campaign_stats.flight_facts(r)
             for r in campaign_stats.read_records(campaign_dir / 'flights.jsonl')
             if r['index'] < summary['flights']]
    figures = {
        'detection_probability': detection_probability_figure(summary),
        'detection_delay': detection_delay_figure(summary, facts),
        'nees': nees_figure(facts),
        'error_vs_bound': error_bound_figure(facts),
        'false_alarms': false_alarm_figure(facts),
    }
    if any(part['kinds'] for part in summary.get('anomalies', {}).values()):
        figures['anomaly_detection'] = anomaly_detection_figure(summary)
    return save_figures(figures, out_dir)
