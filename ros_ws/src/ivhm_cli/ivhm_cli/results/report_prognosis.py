"""Fig. 7 of the report (our own, ``fig7_prognosis.png``): the predicted delta-v margin
with its 1-sigma band against time, the true margin (the scenario flown again, when the
scenario is known), the fault onsets and where the advisory changes."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ascent_sim.scenario import Scenario
from ivhm_common import bus

MARGIN_LABEL = 'predicted delta-v margin'
BAND_LABEL = 'predicted +- 1 sigma'
TRUTH_LABEL = 'true margin (simulator)'
ONSET_LABEL = 'fault onset'
INCONSISTENT_LABEL = ('window across a change (fit chi^2/dof > 2): cannot call the orbit '
                      '(may be off the axis)')
ADVISORY_COLOURS = {bus.NOMINAL_ADVISORY: 'tab:green', bus.MARGIN_LOW: 'tab:orange',
                    bus.ORBIT_NOT_REACHABLE: 'tab:red'}


def true_outcome(scenario: Scenario | None) -> dict | None:
    """The simulator's outcome of the scenario (None without one)."""
    if scenario is None:
        return None
    from ascent_sim.outcome import flight_outcome
    from ascent_sim.simulator import simulate
    return flight_outcome(simulate(scenario))


def advisory_changes(prognosis: list[dict]) -> list[tuple[float, str]]:
    """(t, advisory) of the first prognosis and of every one whose advisory differs from
    the one before."""
    changes, last = [], None
    for p in prognosis:
        if p['advisory'] != last:
            changes.append((p['t'], p['advisory']))
            last = p['advisory']
    return changes


def prognosis_figure(prognosis: list[dict], scenario: Scenario | None, outcome: dict | None,
                     figure: Figure) -> Figure:
    """Draw Fig. 7 on ``figure``."""
    ax = figure.subplots()
    if prognosis:
        t = np.array([p['t'] for p in prognosis])
        margin = np.array([p['delta_v_margin_ft_s'] for p in prognosis])
        sigma = np.array([p['delta_v_margin_sigma_ft_s'] for p in prognosis])
        ax.fill_between(t, margin - sigma, margin + sigma, color='tab:blue', alpha=0.25,
                        linewidth=0, label=BAND_LABEL)
        ax.plot(t, margin, '-', color='tab:blue', linewidth=1.4, label=MARGIN_LABEL)
        consistent = np.array([p['consistent'] for p in prognosis], dtype=bool)
        ax.plot(t[consistent], margin[consistent], 'o', color='tab:blue', markersize=4)
        ax.plot(t[~consistent], margin[~consistent], 'o', markerfacecolor='white',
                markeredgecolor='tab:blue', markersize=7, label=INCONSISTENT_LABEL)
        changes = advisory_changes(prognosis)
        for k, (t_change, advisory) in enumerate(changes):
            y = margin[np.searchsorted(t, t_change)]
            first = advisory not in [a for _, a in changes[:k]]
            ax.plot(t_change, y, 'D', color=ADVISORY_COLOURS[advisory], markersize=9,
                    label=f'advisory becomes {advisory}' if first else None)
            ax.annotate(advisory, (t_change, y), textcoords='offset points', xytext=(6, 8),
                        fontsize=8, color=ADVISORY_COLOURS[advisory])
    else:
        ax.text(0.5, 0.5, f'no prognosis on {bus.PROGNOSIS.name}', transform=ax.transAxes,
                ha='center', va='center', color='gray')
    if outcome is not None:
        ax.axhline(outcome['delta_v_margin_ft_s'], color='black', linestyle='--', linewidth=1.3,
                   label=f"{TRUTH_LABEL}: {outcome['delta_v_margin_ft_s']:.0f} ft/s, "
                         f"{'orbit' if outcome['reached_orbit'] else 'no orbit'}")
    ax.axhline(0.0, color='gray', linewidth=0.8)
    if prognosis and consistent.any():
        # Scaled to the consistent predictions and the truth: a window across an onset
        # can predict anything (off the axis).
        shown = [*(margin - sigma)[consistent], *(margin + sigma)[consistent], 0.0,
                 *([outcome['delta_v_margin_ft_s']] if outcome is not None else [])]
        pad = 0.1 * (max(shown) - min(shown)) or 100.0
        ax.set_ylim(min(shown) - pad, max(shown) + pad)
    if scenario is not None:
        onsets = sorted({p.onset_s for p in scenario.profiles if p.value != 0.0})
        for k, onset in enumerate(onsets):
            ax.axvline(onset, color='tab:purple', linestyle=':', linewidth=1.2,
                       label=ONSET_LABEL if k == 0 else None)
    ax.set_xlim(left=0.0)
    ax.set_xlabel('time since lift-off (s); prognosis stamp = the estimate update it is of')
    ax.set_ylabel('delta-v margin (ft/s): > 0 propellant left, < 0 speed missing')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    return figure
