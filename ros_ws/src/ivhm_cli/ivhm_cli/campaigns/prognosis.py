"""Campaign figures of the prognosis per noise grade (docs/prognosis.md defines each):
:func:`flight_facts` reduces one flight record to what they need, :func:`summarize`
aggregates any number of them."""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from ivhm_common import bus
from ivhm_cli.campaigns.statistics import FlightFacts, register_statistics

#: The call must come within this of the onset (s); the margin and p_orbit are judged from
#: this long after it.
CALL_WITHIN_S = 30.0
#: A margin is within its band when |error| <= max(BAND_SIGMAS sigma, BAND_FLOOR_FT_S).
BAND_SIGMAS = 3.0
BAND_FLOOR_FT_S = 30.0
#: p_orbit at the last update a flight that reaches orbit should have at least.
LAST_P_ORBIT = 0.99


@dataclass
class PrognosisFacts:
    """What the prognosis figures need of one flight."""

    index: int
    grade: str
    reached_orbit: bool                 # the simulator's truth
    end_s: float                        # cut-off or depletion (truth)
    onset_s: float                      # the thrust loss's onset, else the first fault's, else 0
    settled_s: float                    # when the last fault has settled (0 fault-free)
    predicted_reached: bool             # p_orbit > 0.5 at the last update
    last_p_orbit: float
    first_call_s: float | None          # first ORBIT NOT REACHABLE
    withdrawn: bool                     # a later update not ORBIT NOT REACHABLE
    #: From settled_s + CALL_WITHIN_S: margin error (ft/s), its sigma, p_orbit.
    judged: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))


def _onsets(scenario: dict) -> tuple[float, float]:
    """The onset the orbit call is timed from (the thrust loss's, else the first fault's,
    0 fault-free) and when the last fault has settled (onset + ramp)."""
    faults = {name: spec if isinstance(spec, dict) else {'value': spec}
              for name, spec in (scenario.get('faults') or {}).items()}
    faults = {name: spec for name, spec in faults.items() if spec.get('value', 0.0) > 0.0}
    onsets = {name: float(spec.get('onset', 0.0)) for name, spec in faults.items()}
    settled = max((onsets[n] + float(s.get('ramp', 0.0)) for n, s in faults.items()),
                  default=0.0)
    if bus.THRUST_LOSS in onsets:
        return onsets[bus.THRUST_LOSS], settled
    return min(onsets.values(), default=0.0), settled


def flight_facts(record: dict, grade: str) -> PrognosisFacts | None:
    """The facts of one flight record; None without prognosis or outcome."""
    prognosis, outcome = record.get('prognosis'), record.get('outcome')
    if not prognosis or not outcome:
        return None
    onset, settled = _onsets(record['scenario'])
    calls = [p['t'] for p in prognosis if p['advisory'] == bus.ORBIT_NOT_REACHABLE]
    first_call = calls[0] if calls else None
    truth = outcome['delta_v_margin_ft_s']
    judged = np.array([(p['delta_v_margin_ft_s'] - truth, p['delta_v_margin_sigma_ft_s'],
                        p['p_orbit']) for p in prognosis if p['t'] >= settled + CALL_WITHIN_S])
    return PrognosisFacts(
        index=record['index'], grade=grade, reached_orbit=bool(outcome['reached_orbit']),
        end_s=outcome['cutoff_time_s'], onset_s=onset, settled_s=settled,
        predicted_reached=prognosis[-1]['p_orbit'] > 0.5,
        last_p_orbit=prognosis[-1]['p_orbit'], first_call_s=first_call,
        withdrawn=first_call is not None and any(
            p['advisory'] != bus.ORBIT_NOT_REACHABLE for p in prognosis if p['t'] > first_call),
        judged=judged.reshape(-1, 3))


def _quantile(values, q: float) -> float | None:
    return float(np.quantile(values, q)) if len(values) else None


def _fraction(k: int, n: int) -> float | None:
    return k / n if n else None


def summarize(facts: Iterable[PrognosisFacts]) -> dict:
    """The prognosis figures of a set of flights."""
    from ivhm_cli.campaigns.statistics import wilson_interval
    facts = list(facts)
    short = [x for x in facts if not x.reached_orbit]
    made = [x for x in facts if x.reached_orbit]
    in_time = [x for x in short if x.first_call_s is not None
               and x.first_call_s - x.onset_s <= CALL_WITHIN_S]
    lead = [x.end_s - x.first_call_s for x in short if x.first_call_s is not None]
    false_calls = sum(x.first_call_s is not None for x in made)
    rows = np.concatenate([x.judged for x in facts]) if facts else np.empty((0, 3))
    truth = np.concatenate([np.full(len(x.judged), float(x.reached_orbit)) for x in facts]) \
        if facts else np.empty(0)
    error, sigma, p_orbit = rows.T
    return {
        'flights': len(facts),
        'outcome_predicted_right': _fraction(
            sum(x.predicted_reached == x.reached_orbit for x in facts), len(facts)),
        'not_reaching': {
            'flights': len(short),
            'called_within_30_s': _fraction(len(in_time), len(short)),
            'called_within_30_s_interval': wilson_interval(len(in_time), len(short)),
            'never_called': sum(x.first_call_s is None for x in short),
            'withdrawn': sum(x.withdrawn for x in short),
            'lead_time_median_s': _quantile(lead, 0.5),
            'lead_time_p5_s': _quantile(lead, 0.05),
        },
        'reaching': {
            'flights': len(made),
            'called_not_reachable': false_calls,
            'called_not_reachable_interval': wilson_interval(false_calls, len(made)),
            'last_p_orbit_at_least_0_99': _fraction(
                sum(x.last_p_orbit >= LAST_P_ORBIT for x in made), len(made)),
        },
        'margin': {
            'updates': len(error),
            'mean_z2': float(np.mean((error / sigma) ** 2)) if len(error) else None,
            'within_band': _fraction(int(np.sum(np.abs(error) <= np.maximum(
                BAND_SIGMAS * sigma, BAND_FLOOR_FT_S))), len(error)),
            'rmse_ft_s': float(math.sqrt(np.mean(error ** 2))) if len(error) else None,
        },
        'brier': float(np.mean((p_orbit - truth) ** 2)) if len(error) else None,
    }


def campaign_figures(facts: Iterable[PrognosisFacts | None]) -> dict:
    """All flights' figures, and per grade (``by_grade``); empty without prognosis."""
    facts = [x for x in facts if x is not None]
    if not facts:
        return {}
    grades = sorted({x.grade for x in facts})
    return {**summarize(facts),
            'by_grade': {g: summarize([x for x in facts if x.grade == g]) for g in grades}}


@register_statistics
class PrognosisStatistics:
    """The campaign accumulator of campaign.json ``prognosis`` (per grade inside)."""

    def __init__(self):
        self.facts: list[PrognosisFacts | None] = []

    def add(self, record: dict, facts: FlightFacts) -> None:
        self.facts.append(flight_facts(record, facts.grade))

    def result(self) -> dict:
        return {'prognosis': campaign_figures(self.facts)}
