"""The persistent modes on whole flights through the offline pipeline: the paper's
accuracy through the first stage as the window GLS, no estimate below zero, the monotone
tolerance kept, and the information the window GLS drops where its windows are weak."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ascent_sim.scenario import load_scenario
from ascent_sim.sensors import SensorSuite
from ascent_sim.simulator import simulate
from central_ivhm.estimator import FAULT_SIGMA_PRIOR, EstimatorConfig
from central_ivhm.modes import estimator_from_parameters
from helpers import SCENARIOS
from ivhm_common import bus
from ivhm_offline.flight import (estimate_flight, feed, sensed_flight, sensor_parameters,
                              subsystem_residuals)

PERSISTENT_MODES = ('persistent', 'monotone')


def within_tolerance(estimate: float, seeded: float) -> bool:
    """|f_hat - f| <= 0.05 |f| + 0.01 percentage points."""
    return abs(estimate - seeded) <= 0.05 * abs(seeded) + 0.01


@pytest.fixture(scope='module')
def paper():
    """The paper flight (simulated once) estimated by each mode."""
    samples = subsystem_residuals(simulate(load_scenario(SCENARIOS / 'paper.yaml')))
    return {mode: feed(estimator_from_parameters({'mode': mode}), *samples)
            for mode in ('window', *PERSISTENT_MODES)}


@pytest.mark.parametrize('mode', PERSISTENT_MODES)
def test_paper_first_stage_within_5_percent(paper, mode):
    seeded = dict(zip(bus.FAULTS, (1.0, 4.0, 25.0, 0.5)))
    first_stage = [u for u in paper[mode] if u.t <= 150.0]
    assert len(first_stage) == 14          # the 5.0 s alarm and 13 scheduled updates
    for u in first_stage:
        for fault in bus.FAULTS:
            assert within_tolerance(u.estimate[fault], seeded[fault]), (u.t, fault, u.estimate)


@pytest.mark.parametrize('mode', PERSISTENT_MODES)
def test_paper_flags_and_windows_are_the_window_gls(paper, mode):
    for mine, window in zip(paper[mode], paper['window'], strict=True):
        assert (mine.t, mine.window) == (window.t, window.window)
        assert mine.observable == window.observable and mine.held_from == window.held_from
        assert min(mine.estimate.values()) >= 0.0


def test_paper_faults_the_windows_cannot_see_keep_their_accuracy(paper):
    # Drag above the atmosphere and the gimbal after the guidance's terminal freeze: the
    # window GLS holds one window's value; the arrival cost carries every earlier window.
    for fault, seeded, n_unseen in (('drag_increase', 4.0, 10), ('gimbal_sluggishness', 25.0, 2)):
        unseen = [u for u in paper['persistent'] if u.t > 150.0 and not u.observable[fault]]
        assert len(unseen) >= n_unseen, fault
        for u in unseen:
            assert within_tolerance(u.estimate[fault], seeded), (u.t, fault, u.estimate[fault])
    # The sigma of a fault the windows do not see grows by the random walk, as the hold's.
    unseen = [u for u in paper['persistent'] if u.t > 150.0 and not u.observable['drag_increase']]
    first, last = unseen[0], unseen[-1]
    growth = last.sigma['drag_increase'] ** 2 - first.sigma['drag_increase'] ** 2
    expected = FAULT_SIGMA_PRIOR[1] ** 2 * (last.t - first.t) / EstimatorConfig().hold_random_walk_s
    assert growth == pytest.approx(expected, rel=0.1)


@pytest.fixture(scope='module')
def noisy():
    """The paper flight (simulated once) through seeded sensors of both grades, estimated
    by the persistent modes."""
    scenario = load_scenario(SCENARIOS / 'paper_noisy.yaml')
    flight = simulate(replace(scenario, noise_seed=None))
    updates = []
    for grade in ('navigation', 'tactical'):
        for seed in range(3):
            noisy_scenario = replace(scenario, noise_grade=grade, noise_seed=seed)
            sensed = sensed_flight(flight, SensorSuite(grade, 1.0, seed))
            for mode in PERSISTENT_MODES:
                options = {**sensor_parameters(noisy_scenario), 'mode': mode}
                updates.append((mode, options,
                                estimate_flight(sensed, options).updates))
    return updates


def test_noisy_flights_never_estimate_below_zero(noisy):
    assert len(noisy) == 12
    assert min(u.estimate[f] for _, _, updates in noisy for u in updates
               for f in bus.FAULTS) >= 0.0


def test_noisy_monotone_flights_fall_at_most_the_tolerance(noisy):
    F = np.array(FAULT_SIGMA_PRIOR)
    config = EstimatorConfig()
    falls = []
    for mode, _, updates in noisy:
        if mode != 'monotone':
            continue
        for previous, u in zip(updates, updates[1:]):
            for j, f in enumerate(bus.FAULTS):
                allowed = np.sqrt(previous.sigma[f] ** 2
                                  + F[j] ** 2 * (u.t - previous.t) / config.hold_random_walk_s)
                falls.append((previous.estimate[f] - u.estimate[f]) / allowed)
    assert max(falls) <= 1.0 + 1e-9   # monotone_tolerance_sigma = 1
    assert max(falls) > 0.0           # the estimates do fall, within the tolerance
