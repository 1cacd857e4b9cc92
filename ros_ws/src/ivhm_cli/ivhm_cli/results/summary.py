"""summary.json and the estimate table, from offline updates, the central node's updates
file or a bag."""
from __future__ import annotations

import json
import math
from pathlib import Path

from ascent_sim.scenario import Scenario
from central_ivhm.alerts import update_alerts
from central_ivhm.estimator import Update
from ivhm_bag.bag import Bag
from ivhm_common import bus, monitors
from ivhm_cli.results import traffic


def update_record(update: Update, scenario: Scenario,
                  levels: dict[str, str] | None = None) -> dict:
    """One entry of summary.json ``updates`` from an estimator Update, with the central
    node's alert levels (``levels``; by default those of its default thresholds, as the
    offline path has no node)."""
    if levels is None:
        levels = {f: a.level for f, a in update_alerts(update).items()}
    values = update.fault_update_values(levels)
    return _record(update.t, dict(update.estimate), dict(update.sigma), scenario,
                   bus.decode_fault_update(dict(zip(bus.FAULT_UPDATE_CHANNELS, values))))


def _record(t: float, estimate: dict, sigma: dict, scenario: Scenario, facts: dict) -> dict:
    return {'t': t, 'window': facts.get('window'), 'estimate': estimate, 'sigma': sigma,
            'seeded': dict(zip(bus.FAULTS, scenario.fault_vector(t).tolist())),
            **{k: v for k, v in facts.items() if k != 'window'}}


def read_update_line(line: str) -> tuple[Update, dict[str, str]]:
    """One line of the central node's ``updates_file``: the Update and its alert levels."""
    fields = json.loads(line)
    levels = fields.pop('alerts')
    tuples = {name: tuple(fields[name]) for name in
              ('window', 'changed', 'isolation', 'anomaly_channels') if name in fields}
    return Update(**{**fields, **tuples}), levels


def updates_from_file(path: Path, scenario: Scenario) -> tuple[list[dict], int]:
    """The estimate updates the central node appended to its ``updates_file`` (one JSON
    line per update, the Update fields), as summary records, and how many lines could not
    be read (a write cut short by a full disk)."""
    records, unreadable = [], 0
    try:
        lines = path.read_text(encoding='utf-8', errors='replace').splitlines()
    except FileNotFoundError:
        return [], 0
    for line in lines:
        try:
            update, levels = read_update_line(line)
        except (ValueError, TypeError, KeyError):
            unreadable += 1
            continue
        records.append(update_record(update, scenario, levels))
    return records, unreadable


def updates_from_bag(recording: Bag, scenario: Scenario) -> list[dict]:
    """The estimate updates recorded in a bag (as :func:`ivhm_bag.bag.read_bag` returns
    it, so that one read serves every use): /ivhm/fault_estimate, /ivhm/fault_sigma and
    /ivhm/fault_update matched by stamp. An update not whole in the bag (one of its three
    messages in a chunk that was lost) is left out."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from ivhm_common.bus_msgs import time_to_ns

    by_topic: dict[str, dict[int, dict]] = {
        t.name: {} for t in (bus.FAULT_ESTIMATE, bus.FAULT_SIGMA, bus.FAULT_UPDATE)}
    for msg in recording:
        if msg.topic in by_topic:
            js = deserialize_message(msg.data, JointState)
            by_topic[msg.topic][time_to_ns(js.header.stamp)] = dict(zip(js.name, js.position))
    estimates, sigmas, facts = (by_topic[t.name] for t in
                                (bus.FAULT_ESTIMATE, bus.FAULT_SIGMA, bus.FAULT_UPDATE))
    return [_record(stamp_ns / 1e9, estimates[stamp_ns], sigmas[stamp_ns], scenario,
                    bus.decode_fault_update(facts[stamp_ns]))
            for stamp_ns in sorted(estimates) if stamp_ns in sigmas and stamp_ns in facts]


def prognosis_from_bag(recording: Bag) -> list[dict]:
    """summary.json ``prognosis``: the /ivhm/prognosis samples of a bag in stamp order,
    with their messages."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from ascent_prognosis.prognosis import advisory_message
    from ivhm_common.bus_msgs import time_to_ns

    by_stamp = {}
    for msg in recording:
        if msg.topic == bus.PROGNOSIS.name:
            js = deserialize_message(msg.data, JointState)
            by_stamp[time_to_ns(js.header.stamp)] = dict(zip(js.name, js.position))
    records = []
    for stamp_ns in sorted(by_stamp):
        record = bus.decode_prognosis(stamp_ns / 1e9, by_stamp[stamp_ns])
        records.append({**record, 'message': advisory_message(record)})
    return records


def prognosis_table(prognosis: list[dict], outcome: dict | None) -> str:
    """Every prognosis: t, cut-off, margin +- sigma, p_orbit, advisory; then the truth."""
    head = (f"{'t (s)':>7} {'cut-off (s)':>16} {'margin (ft/s)':>17} {'orbit (nmi)':>15} "
            f"{'p_orbit':>9}  advisory")
    lines = [head, '-' * len(head)]
    for p in prognosis:
        lines.append(
            f"{p['t']:7.1f} {p['cutoff_time_s']:8.2f} +- {p['cutoff_time_sigma_s']:4.2f} "
            f"{p['delta_v_margin_ft_s']:8.0f} +- {p['delta_v_margin_sigma_ft_s']:5.0f} "
            f"{p['perigee_nmi']:6.1f} x {p['apogee_nmi']:5.1f} {p['p_orbit']:9.3g}  "
            f"{p['advisory']}")
    if outcome is not None:
        lines.append(f"truth: {'reached orbit' if outcome['reached_orbit'] else 'orbit not reached'}, "
                     f"engine stopped at {outcome['cutoff_time_s']:.2f} s, margin "
                     f"{outcome['delta_v_margin_ft_s']:.0f} ft/s, orbit "
                     f"{outcome['perigee_nmi']:.1f} x {outcome['apogee_nmi']:.1f} nmi")
    return '\n'.join(lines)


def input_events_from_bag(recording: Bag) -> list[dict]:
    """The central node's input STALE transitions recorded in a bag, in stamp order:
    ``{"event": "input stale" | "input resumed", "topic": ..., "t": s, "last_stamp": s}``
    (``t``: the newest input stamp when the node noticed; ``last_stamp``: the input's last
    sample)."""
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    prefix = f"{bus.NODE_NAMES['central_ivhm']}/input"
    stale: dict[str, bool] = {}
    events = []
    for msg in recording:
        if msg.topic != bus.DIAGNOSTICS.name:
            continue
        for status in deserialize_message(msg.data, DiagnosticArray).status:
            if not status.name.startswith(prefix):
                continue
            topic = status.name[len(prefix):]
            is_stale = status.level == DiagnosticStatus.STALE
            if is_stale == stale.get(topic, False):
                continue
            stale[topic] = is_stale
            last = {kv.key: kv.value for kv in status.values}.get('last_stamp', '')
            events.append({'event': 'input stale' if is_stale else 'input resumed',
                           'topic': topic, 't': msg.log_time_ns / 1e9,
                           'last_stamp': float(last) if last not in ('', 'None') else None})
    return events


def event_lines(events: list[dict]) -> list[str]:
    """The console's lines of a run's events: each node's death and restart, each STALE
    spell of an input of the central node (from when to when, in vehicle time)."""
    lines, stale_from = [], {}
    for event in events:
        kind = event['event']
        if kind == 'died':
            lines.append(f"event: {event['node']} died (exit status {event['exit_status']}) "
                         f"at {event['wall_s']:.1f} s wall time")
        elif kind == 'restarted':
            lines.append(f"event: {event['node']} restarted at {event['wall_s']:.1f} s wall time")
        elif kind == 'input stale':
            stale_from[event['topic']] = event
        elif kind == 'input resumed' and event['topic'] in stale_from:
            began = stale_from.pop(event['topic'])
            lines.append(f"event: input {event['topic']} STALE from t = "
                         f"{_last_or_t(began):.1f} s to {event['t']:.1f} s")
    lines += [f"event: input {topic} STALE from t = {_last_or_t(began):.1f} s to the end"
              for topic, began in stale_from.items()]
    return lines


def _last_or_t(event: dict) -> float:
    """When a STALE spell began: the input's last sample, else when it was noticed."""
    return event['t'] if event.get('last_stamp') is None else event['last_stamp']


def write_summary(path: Path, scenario: Scenario, duration_s: float, updates: list[dict],
                  topics: dict[str, dict], wall_s: float, interrupted: bool = False,
                  **extra) -> dict:
    """Write summary.json; ``interrupted``: the flight was stopped (SIGINT or SIGTERM)
    before its end, ``updates`` are those so far."""
    summary = {'scenario': scenario.name, 'duration_s': duration_s, 'updates': updates,
               'interrupted': interrupted, 'topics': topics, 'lost': traffic.lost(topics), 'wall_s': wall_s, **extra}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.json.partial')
    tmp.write_text(json.dumps(summary, indent=1, allow_nan=False))
    tmp.replace(path)   # never leave a half-written summary that looks good
    return summary


def estimate_table(updates: list[dict]) -> str:
    """Every update: t, then per fault seeded / estimate +- sigma (percent) and its source
    flag, cond. Flags: 'held <t>' = not observable in this window, the estimate and sigma
    are carried forward from the update at <t> s; 'unobs.' = not observable, nothing to
    hold (the prior); none = estimated from this window's data."""
    short = {f.name: f.short for f in monitors.FAULTS}
    width = 36
    head = f"{'t (s)':>7} " + ' '.join(f'{short[f] + " seeded / est +- sigma %":<{width}}'
                                       for f in bus.FAULTS) + ' cond'
    lines = [head, '-' * len(head)]
    for u in updates:
        cells = []
        for f in bus.FAULTS:
            est, sig = u['estimate'].get(f, math.nan), u['sigma'].get(f, math.nan)
            held = (u.get('held_from') or {}).get(f)
            if u.get('observable', {}).get(f, True):
                flag = ''
            elif held is not None:
                flag = f'held {held:.0f}'
            else:
                flag = 'unobs.'
            cell = f"{u['seeded'][f]:6.2f} / {est:7.3f} +- {sig:6.3f} {flag}"
            cells.append(cell.ljust(width))
        cond = u.get('condition_number')
        lines.append(f"{u['t']:7.1f} " + ' '.join(cells) + (f' {cond:.1e}' if cond else ''))
    return '\n'.join(lines)
