"""The one-page report.html beside a flight's figures: what flew (from the bag's own
records), the last estimates against the seeded faults, the alert changes, every update
and the figures; plain HTML and CSS, nothing fetched, it opens from the disk."""
from __future__ import annotations

import html
import math
from pathlib import Path

from ascent_sim.scenario import Scenario
from ivhm_common import bus
from ivhm_cli.results import provenance

FILE_NAME = 'report.html'
#: Figures in the page's order (file stem, caption); others follow by name.
FIGURE_CAPTIONS = {
    'fig6_estimates': 'Fault estimates with 1-sigma bands against the seeded faults (paper Fig. 6)',
    'fig3_residuals': 'Residuals (paper Fig. 3)',
    'fig2_bus': 'Vehicle bus and thrust (paper Fig. 2)',
    'fig5_signatures': 'Fault signatures (paper Fig. 5)',
    'trajectory': 'Trajectory',
}
LEVEL_COLOURS = {'OK': '#d9f2d9', 'WARN': '#ffe8a3', 'ERROR': '#f7b2b2'}
STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; max-width: 1500px; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.15em; margin-top: 1.4em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; }
td, th { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f0f0f0; }
td.text, th.text { text-align: left; }
.facts td { text-align: left; border: none; padding: 1px 8px 1px 0; vertical-align: top; }
.warning { background: #f7b2b2; padding: 0.4em; }
.figures { display: grid; grid-template-columns: repeat(auto-fill, minmax(640px, 1fr)); gap: 1em; }
figure { margin: 0; } figure img { width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
"""


def _e(value: object) -> str:
    return html.escape(str(value))


def _number(value: object, digits: int = 3) -> str:
    return f'{value:.{digits}f}' if isinstance(value, (int, float)) and math.isfinite(value) else '-'


def _level_cell(level: str | None) -> str:
    if not level:
        return '<td class="text">-</td>'
    return f'<td class="text" style="background:{LEVEL_COLOURS.get(level, "#eee")}">{_e(level)}</td>'


def _facts(bag, scenario: Scenario | None) -> str:
    run = bag.metadata.get(provenance.RUN_RECORD, {})
    recorded = bag.metadata.get(provenance.SCENARIO_RECORD, {})
    rows = [('bag', str(bag.path)),
            ('scenario', f'{scenario.name} ({recorded.get("source") or "given to report"})'
             if scenario is not None else 'unknown: no seeded faults drawn'),
            ('command line', provenance.command_line(bag) or 'not recorded'),
            ('project version', run.get('version', 'not recorded')),
            ('started (UTC)', run.get('started_utc', 'not recorded'))]
    body = ''.join(f'<tr><td><b>{_e(k)}</b></td><td>{_e(v)}</td></tr>' for k, v in rows)
    scenario_yaml = recorded.get('yaml')
    if scenario_yaml:
        body += (f'<tr><td><b>scenario as flown</b></td><td><pre>{_e(scenario_yaml.strip())}'
                 f'</pre></td></tr>')
    return f'<table class="facts">{body}</table>'


def _last_estimates(updates: list[dict], scenario: Scenario | None) -> str:
    if not updates:
        return f'<p>No estimates on {bus.FAULT_ESTIMATE.name}.</p>'
    last = updates[-1]
    seeded = dict(zip(bus.FAULTS, scenario.fault_vector(last['t']))) if scenario else {}
    rows = ''.join(
        f'<tr><td class="text">{_e(bus.FAULT_LABELS[f])} ({_e(f)})</td>'
        f'<td>{_number(seeded.get(f))}</td><td>{_number(last["estimate"].get(f))}</td>'
        f'<td>{_number(last["sigma"].get(f))}</td>'
        f'{_level_cell((last.get("alerts") or {}).get(f))}</tr>'
        for f in bus.FAULTS)
    return (f'<p>At t = {last["t"]:.1f} s, the last of {len(updates)} updates (percent):</p>'
            '<table><tr><th class="text">fault</th><th>seeded</th><th>estimate</th>'
            f'<th>1 sigma</th><th class="text">alert</th></tr>{rows}</table>')


def alert_changes(updates: list[dict]) -> list[tuple[float, str, str, str]]:
    """(t, fault, from level, to level) for every change of a fault's alert level, the
    first update's non-OK levels counted as changes from OK."""
    changes, levels = [], dict.fromkeys(bus.ALERTS, 'OK')
    for update in updates:
        for fault, level in (update.get('alerts') or {}).items():
            if level != levels.get(fault):
                changes.append((update['t'], fault, levels.get(fault, 'OK'), level))
                levels[fault] = level
    return changes


def _alerts(updates: list[dict]) -> str:
    if not any(u.get('alerts') for u in updates):
        return '<p>No alert levels recorded.</p>'
    changes = alert_changes(updates)
    if not changes:
        return '<p>Every fault OK at every update.</p>'
    unexplained = {u['t']: u.get('unexplained') or [] for u in updates}
    rows = ''.join(f'<tr><td>{t:.1f}</td><td class="text">{_e(f)}</td>{_level_cell(a)}'
                   f'{_level_cell(b)}<td class="text">{_e(_anomaly_note(f, unexplained[t]))}'
                   '</td></tr>' for t, f, a, b in changes)
    return ('<table><tr><th>t (s)</th><th class="text">fault</th><th class="text">from</th>'
            f'<th class="text">to</th><th class="text">not explained</th></tr>{rows}</table>')


def _anomaly_note(alert: str, unexplained: list[str]) -> str:
    return ', '.join(unexplained) if alert == bus.UNMODELED_ANOMALY else ''


def _anomalous(update: dict) -> bool:
    return (update.get('alerts') or {}).get(bus.UNMODELED_ANOMALY, 'OK') != 'OK'


def _update_table(updates: list[dict], scenario: Scenario | None) -> str:
    head = ''.join(f'<th colspan="3">{_e(f)} (%)</th>' for f in bus.FAULTS)
    head += f'<th colspan="2">{_e(bus.UNMODELED_ANOMALY)}</th>'
    sub = ('<th>seeded</th><th>est. &plusmn; 1 sigma</th><th class="text">alert</th>'
           * len(bus.FAULTS) + '<th class="text">alert</th><th class="text">not explained</th>')
    rows = []
    for u in updates:
        seeded = dict(zip(bus.FAULTS, scenario.fault_vector(u['t']))) if scenario else {}
        cells = []
        for f in bus.FAULTS:
            note = '' if (u.get('observable') or {}).get(f, True) else ' (held)'
            note += ' (anomaly)' if _anomalous(u) else ''
            cells.append(f'<td>{_number(seeded.get(f), 2)}</td>'
                         f'<td>{_number(u["estimate"].get(f))} &plusmn; '
                         f'{_number(u["sigma"].get(f))}{note}</td>'
                         f'{_level_cell((u.get("alerts") or {}).get(f))}')
        cells.append(f'{_level_cell((u.get("alerts") or {}).get(bus.UNMODELED_ANOMALY))}'
                     f'<td class="text">{_e(", ".join(u.get("unexplained") or []))}</td>')
        window = u.get('window') or ['-', '-']
        rows.append(f'<tr><td>{u["t"]:.1f}</td><td>{_number(window[0], 1)}..'
                    f'{_number(window[1], 1)}</td>{"".join(cells)}</tr>')
    return (f'<table><tr><th rowspan="2">t (s)</th><th rowspan="2">window (s)</th>{head}</tr>'
            f'<tr>{sub}</tr>{"".join(rows)}</table>')


def _figures(paths: list[Path]) -> str:
    order = {stem: k for k, stem in enumerate(FIGURE_CAPTIONS)}
    items = sorted(paths, key=lambda p: (order.get(p.stem, len(order)), p.name))
    return '<div class="figures">' + ''.join(
        f'<figure><a href="{_e(p.name)}"><img src="{_e(p.name)}" alt="{_e(p.stem)}"></a>'
        f'<figcaption>{_e(FIGURE_CAPTIONS.get(p.stem, p.stem))}</figcaption></figure>'
        for p in items) + '</div>'


def _prognosis(prognosis: list[dict]) -> str:
    """The advisory at its first prognosis and at every change, then the last one."""
    if not prognosis:
        return '<p>No prognosis in the recording.</p>'
    shown, last = [], None
    for p in prognosis:
        if p['advisory'] != last:
            shown.append(p)
            last = p['advisory']
    if shown[-1] is not prognosis[-1]:
        shown.append(prognosis[-1])
    rows = ''.join(f"<tr><td>{p['t']:.1f}</td><td>{_e(p['advisory'])}</td>"
                   f"<td>{_e(p['message'])}</td></tr>" for p in shown)
    return ('<table><tr><th>t (s)</th><th>advisory</th><th>prognosis</th></tr>'
            f'{rows}</table>')


def html_page(bag, updates: list[dict], scenario: Scenario | None,
              figure_paths: list[Path], prognosis: list[dict] = ()) -> str:
    """The page's text; ``figure_paths``: the PNG files in the page's directory;
    ``prognosis``: the summary.json ``prognosis`` entries."""
    title = f'IVHM flight report: {scenario.name if scenario else bag.path.name}'
    warning = (f'<p class="warning">Incomplete bag: {_e("; ".join(bag.problems))}</p>'
               if not bag.complete else '')
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<title>{_e(title)}</title><style>{STYLE}</style></head><body>'
            f'<h1>{_e(title)}</h1>{warning}{_facts(bag, scenario)}'
            f'<h2>Estimates</h2>{_last_estimates(updates, scenario)}'
            f'<h2>Alerts</h2>{_alerts(updates)}'
            f'<h2>Prognosis: the orbit</h2>{_prognosis(list(prognosis))}'
            f'<h2>Figures</h2>{_figures(figure_paths)}'
            f'<h2>Every update</h2>{_update_table(updates, scenario)}'
            '</body></html>\n')


def write_html(bag, updates: list[dict], scenario: Scenario | None, figure_paths: list[Path],
               out_dir: Path, prognosis: list[dict] = ()) -> Path:
    """Write ``out_dir/report.html``; returns its path."""
    path = out_dir / FILE_NAME
    path.write_text(html_page(bag, updates, scenario, figure_paths, prognosis),
                    encoding='utf-8')
    return path
