"""The ascent prognosis against independent expectations: the simulator's outcome of the
issue's measured thrust losses (orbits and margins restated from the rocket equation and
the energy of the target orbit), the propagation under the true faults against the
simulator within its calibrated model error, the advisory's persistence rule, the
/ivhm/prognosis facts, and the per-flight campaign reduction."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ascent_prognosis import prognosis as pg
from ascent_prognosis.prognosis import BusState, ModelError, Prognosis
from ascent_sim.outcome import flight_outcome
from ascent_sim.scenario import parse_scenario
from ascent_sim.simulator import MASS, simulate
from ivhm_cli.campaigns.prognosis import flight_facts, summarize
from ivhm_common import bus

# Public vehicle data (docs/vehicle_model.md), restated
MU = 1.4076539e16            # ft^3/s^2
R_EARTH = 20_902_900.0       # ft
G0 = 32.174
NMI = 6076.11549
STAGE2_FLOW_SLUG_S = 3_827.0 / G0
STAGE2_VACUUM_THRUST_LBF = 1.74e6
# Lift-off weight less the first stage's 153.54 s of propellant and its 180,000 lb dry
# mass, less the second stage's 230 s of propellant.
STAGE2_BURNOUT_SLUG = (3.2e6 - 12_159.0 * 153.54 - 180_000.0) / G0 - 230.0 * STAGE2_FLOW_SLUG_S
BURNOUT_S = 153.54 + 230.0
TARGET_ENERGY = -MU / (2.0 * (R_EARTH + 0.5 * (80.0 + 150.0) * NMI))


def thrust_loss_flight(percent: float, onset_s: float = 0.0):
    return simulate(parse_scenario(
        {'name': 'loss', 'faults': {'thrust_loss': {'value': percent, 'onset': onset_s}}}))


@pytest.fixture(scope='module')
def loss_6_5():
    return thrust_loss_flight(6.5)


@pytest.fixture(scope='module')
def loss_7_5():
    return thrust_loss_flight(7.5)


def test_a_loss_that_still_makes_orbit_keeps_the_ideal_delta_v_of_its_propellant(loss_6_5):
    outcome = flight_outcome(loss_6_5)
    left_slug = loss_6_5.final_state[MASS] - STAGE2_BURNOUT_SLUG
    assert outcome['reached_orbit']
    assert 40.0 < left_slug < 80.0                  # the issue: 59 slug left
    exhaust = 0.935 * STAGE2_VACUUM_THRUST_LBF / STAGE2_FLOW_SLUG_S    # vacuum at 80 nmi
    expected = exhaust * math.log(loss_6_5.final_state[MASS] / STAGE2_BURNOUT_SLUG)
    assert outcome['delta_v_margin_ft_s'] == pytest.approx(expected, rel=1e-6)
    assert outcome['perigee_nmi'] == pytest.approx(80.0, abs=0.5)
    assert outcome['apogee_nmi'] == pytest.approx(150.0, abs=0.5)
    assert outcome['cutoff_time_s'] < BURNOUT_S


def test_a_loss_that_runs_the_propellant_out_misses_the_target_energy(loss_7_5):
    outcome = flight_outcome(loss_7_5)
    y = loss_7_5.final_state
    h, v = y[1], y[2]
    needed = math.sqrt(2.0 * (TARGET_ENERGY + MU / (R_EARTH + h)))
    assert not outcome['reached_orbit']
    assert outcome['cutoff_time_s'] == pytest.approx(BURNOUT_S, abs=1e-6)
    assert outcome['delta_v_margin_ft_s'] == pytest.approx(v - needed, rel=1e-9)
    assert outcome['delta_v_margin_ft_s'] < -100.0
    assert outcome['perigee_nmi'] == pytest.approx(6.0, abs=1.0)    # the issue: 6 x 80 nmi
    assert outcome['apogee_nmi'] == pytest.approx(80.0, abs=1.0)


def test_a_flight_cut_short_has_no_outcome():
    flight = simulate(parse_scenario({'name': 'short', 'faults': {}}), duration_s=50.0)
    assert flight_outcome(flight) is None


@pytest.mark.parametrize('faults', [
    {'thrust_loss': {'value': 5.0, 'onset': 50.0}, 'drag_increase': 2.0},
    {'thrust_loss': {'value': 9.0, 'onset': 180.0}},
])
def test_flown_ahead_with_the_true_faults_the_margin_is_the_simulators(faults):
    """Exact faults, no estimation sigma: what is left is the calibrated model error."""
    scenario = parse_scenario({'name': 'truth', 'faults': faults})
    flight = simulate(scenario)
    truth = flight_outcome(flight)
    onset = max(p.onset_s for p in scenario.profiles)
    prognosis, table = Prognosis(), ModelError.load()
    for t in np.arange(25.0, flight.t[-1], 10.0):
        k = int(round(t / 0.1))
        record = prognosis.update(BusState.from_state(t, flight.state[k]),
                                  dict(zip(bus.FAULTS, flight.fault[k])),
                                  dict.fromkeys(bus.FAULTS, 0.0), 1.0)
        if t < onset:
            continue
        model_sigma = table.at(t)[1]
        assert record['delta_v_margin_sigma_ft_s'] == pytest.approx(model_sigma)
        assert abs(record['delta_v_margin_ft_s'] - truth['delta_v_margin_ft_s']) \
            <= 3.0 * model_sigma + 2.0, t
        assert (record['delta_v_margin_ft_s'] > 0.0) == truth['reached_orbit']


def test_the_thrust_sigma_spreads_the_margin_by_the_loss_sensitivity(loss_7_5):
    """0.1 % of thrust costs ~20-30 ft/s of margin (the issue: 6.5 % reaches, 7.0 % does
    not, 180 ft/s apart): the margin's sigma from a 0.1 % thrust sigma is in that range."""
    k = int(round(175.0 / 0.1))
    state = BusState.from_state(175.0, loss_7_5.state[k])
    estimate = dict(zip(bus.FAULTS, loss_7_5.fault[k]))
    sigma = {**dict.fromkeys(bus.FAULTS, 0.0), bus.THRUST_LOSS: 0.1}
    record = Prognosis(ModelError.none()).update(state, estimate, sigma, 1.0)
    assert 15.0 < record['delta_v_margin_sigma_ft_s'] < 35.0
    assert record['p_orbit'] < 1e-6
    assert record['message'].startswith('PROPELLANT RUNS OUT ')
    assert 'ft/s SHORT (p_orbit' in record['message']


def test_orbit_not_reachable_is_called_and_withdrawn_only_on_consistent_updates():
    prognosis = Prognosis(ModelError.none())
    low, mid, high = 1e-9, 0.5, 0.999
    steps = [(low, False, bus.MARGIN_LOW),            # an onset window: no call
             (low, False, bus.MARGIN_LOW),            # nor two of them in a row
             (low, True, bus.ORBIT_NOT_REACHABLE),    # a consistent one calls it
             (high, False, bus.ORBIT_NOT_REACHABLE),  # an onset window does not withdraw it
             (mid, True, bus.ORBIT_NOT_REACHABLE),    # nor a consistent doubt
             (high, True, bus.NOMINAL_ADVISORY),      # a consistent margin does
             (mid, True, bus.MARGIN_LOW)]
    for p_orbit, consistent, advisory in steps:
        assert prognosis._advise(p_orbit, consistent) == advisory


def test_the_thresholds_are_the_documented_ones():
    assert pg.P_MARGIN_LOW == 0.99 and pg.P_NOT_REACHABLE == 1e-4
    assert pg.CONSISTENT_FIT_RATIO == 2.0


def test_prognosis_facts_round_trip_through_the_bus():
    record = {'t': 125.0, 'cutoff_time_s': 383.54, 'cutoff_time_sigma_s': 0.01,
              'delta_v_margin_ft_s': -150.0, 'delta_v_margin_sigma_ft_s': 9.0,
              'perigee_nmi': 6.0, 'apogee_nmi': 80.0, 'p_orbit': 1e-3,
              'advisory': bus.ORBIT_NOT_REACHABLE, 'consistent': True, 'time_short_s': 2.4,
              'cpu_s': 0.01}
    values = bus.encode_prognosis(record)
    assert len(values) == len(bus.PROGNOSIS_CHANNELS)
    assert bus.decode_prognosis(125.0, dict(zip(bus.PROGNOSIS_CHANNELS, values))) == record
    assert pg.advisory_message(record) == \
        'PROPELLANT RUNS OUT 2.4 s BEFORE ORBIT: 150 +- 9 ft/s SHORT (p_orbit 0.001)'


def _entry(t: float, margin: float, sigma: float, p_orbit: float, advisory: str) -> dict:
    return {'t': t, 'delta_v_margin_ft_s': margin, 'delta_v_margin_sigma_ft_s': sigma,
            'p_orbit': p_orbit, 'advisory': advisory, 'cpu_s': 0.01}


def test_one_flights_campaign_facts_and_their_summary():
    record = {
        'index': 3, 'scenario': {'faults': {'thrust_loss': {'value': 9.0, 'onset': 100.0},
                                            'drag_increase': 2.0}},
        'outcome': {'reached_orbit': False, 'cutoff_time_s': 383.54,
                    'delta_v_margin_ft_s': -500.0},
        'prognosis': [_entry(95.0, 2300.0, 6.0, 1.0, bus.NOMINAL_ADVISORY),
                      _entry(105.0, -9000.0, 6.0, 0.0, bus.MARGIN_LOW),
                      _entry(125.0, -510.0, 5.0, 0.0, bus.ORBIT_NOT_REACHABLE),
                      _entry(135.0, -497.0, 5.0, 0.0, bus.ORBIT_NOT_REACHABLE),
                      _entry(145.0, -500.0, 5.0, 0.0, bus.ORBIT_NOT_REACHABLE)]}
    facts = flight_facts(record, 'navigation')
    assert facts.onset_s == 100.0 and facts.settled_s == 100.0
    assert facts.first_call_s == 125.0 and not facts.withdrawn
    assert facts.judged.tolist() == [[3.0, 5.0, 0.0], [0.0, 5.0, 0.0]]   # from 130 s
    figures = summarize([facts])
    assert figures['not_reaching']['called_within_30_s'] == 1.0
    assert figures['not_reaching']['lead_time_median_s'] == pytest.approx(383.54 - 125.0)
    assert figures['margin']['mean_z2'] == pytest.approx((3.0 / 5.0) ** 2 / 2)
    assert figures['margin']['within_band'] == 1.0
    assert figures['brier'] == 0.0
    assert flight_facts({**record, 'prognosis': []}, 'navigation') is None
