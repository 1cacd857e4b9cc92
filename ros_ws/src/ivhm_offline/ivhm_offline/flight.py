"""The in-process pipeline: simulator -> subsystem predictors -> central estimator ->
prognosis, with the same ROS-free cores the nodes run, in one process without ROS. It is the reference
the distributed run is checked against (``ivhm.py run --offline``); it takes the central
node's estimator parameters (``--estimator``) to build the same estimator."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from ascent_model.faults import SIGNATURE_STEP_PCT
from ascent_prognosis.prognosis import BusState, Prognosis
from ascent_sim.outcome import flight_outcome
from ascent_sim.scenario import Scenario
from ascent_sim.sensors import SensorSuite, corrupt
from ascent_sim.simulator import FlightData, simulate
from central_ivhm.estimator import RecedingHorizonEstimator, Update
from central_ivhm.inputs import assemble
from central_ivhm.modes import estimator_from_parameters
from central_ivhm.noise_model import NOISE_FREE
from ivhm_common import bus, monitors


@dataclass
class OfflineResult:
    flight: FlightData
    t: np.ndarray                 # (n,) stamps of the residual samples (s)
    residual: np.ndarray          # (n, channels) bus.RESIDUAL_CHANNELS
    signature: np.ndarray         # (n, channels, faults) channels x bus.FAULTS
    curvature: np.ndarray         # (n, channels, faults, faults)
    offsets: np.ndarray           # (n, channels, len(bus.SENSED_OFFSETS)) per unit offset
    updates: list[Update]
    prognosis: list[dict]         # summary.json ``prognosis``, one per update
    outcome: dict | None          # summary.json ``outcome``: the simulator's truth


def sensor_parameters(scenario: Scenario) -> dict[str, str | float]:
    """What the central node is told about the sensors it diagnoses: the scenario's noise
    grade and scale (NOISE_FREE without noise), as estimator parameters (``--estimator``
    options override them)."""
    if scenario.noise_seed is None:
        return {'noise_grade': NOISE_FREE, 'noise_scale': 1.0}
    return {'noise_grade': scenario.noise_grade, 'noise_scale': float(scenario.noise_scale)}


def sensed_flight(flight: FlightData, suite: SensorSuite) -> FlightData:
    """A noise-free flight as ``suite``'s sensors report it: the same bus values as
    simulating with that noise (the vehicle's GN&C flies on the true values, so one
    noise-free flight serves every seed)."""
    state, accel, servo = corrupt(flight.state, flight.accel, flight.servo, suite)
    return replace(flight, state=state, accel=accel, servo=servo)


def subsystem_residuals(flight: FlightData
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stamps, residuals (n, channels), signatures (n, channels, faults), curvatures (n,
    channels, faults, faults) and offset sensitivities (n, channels,
    len(bus.SENSED_OFFSETS)) of the health monitors (each record's offline core, in
    monitors.MONITORS order, on the bus and the topics of those before it) for the samples
    where every residual channel exists (the gimbal residual starts at the second sample)."""
    bus_values = {bus.VEHICLE_STATE.name: flight.state, bus.VEHICLE_ACCEL.name: flight.accel,
                  bus.GIMBAL_SERVO.name: flight.servo}
    outputs = []
    for record in monitors.MONITORS:
        output = record.offline_core()(flight.t, bus_values, record.parameters)
        bus_values.update(output.topics)
        if record.residual_topic:
            outputs.append(output)
    start = max(o.first for o in outputs)
    x = assemble([o.samples.since(start - o.first) for o in outputs])
    curvature = np.zeros(x.signature.shape + x.signature.shape[-1:]) if x.curvature is None \
        else x.curvature
    return flight.t[start:], x.residual, x.signature, curvature, x.offsets


def estimate_flight(flight: FlightData,
                    estimator_options: Mapping[str, object] | None = None) -> OfflineResult:
    """The health monitors and the central estimator on a flight's bus data;
    ``estimator_options``: central-node estimator parameters, default all."""
    samples = subsystem_residuals(flight)
    updates = feed(estimator_from_parameters(estimator_options or {}), *samples)
    return OfflineResult(flight, *samples, updates, flight_prognosis(flight, updates),
                         flight_outcome(flight))


def flight_prognosis(flight: FlightData, updates: list[Update]) -> list[dict]:
    """The prognosis node's entries for the updates of a flight: each flown ahead from
    the bus state at its stamp."""
    prognosis = Prognosis()
    records = []
    for update in updates:
        k = int(np.searchsorted(flight.t, update.t - bus.STAMP_TOLERANCE_S))
        state = BusState.from_state(float(flight.t[k]), flight.state[k])
        records.append(prognosis.update(state, update.estimate, update.sigma, update.fit_ratio))
    return records


def feed(estimator: RecedingHorizonEstimator, t: np.ndarray, residual: np.ndarray,
         signature: np.ndarray, curvature: np.ndarray, offsets: np.ndarray) -> list[Update]:
    """The updates of ``estimator`` fed the health monitors' samples in order (as
    :func:`subsystem_residuals` returns them)."""
    return [u for u in (estimator.add(float(tk), rk, sk, hk, SIGNATURE_STEP_PCT, ok)
                        for tk, rk, sk, hk, ok in zip(t, residual, signature, curvature,
                                                      offsets))
            if u is not None]


def run_offline(scenario: Scenario, duration_s: float | None = None,
                estimator_options: Mapping[str, object] | None = None) -> OfflineResult:
    """Fly the scenario and estimate; ``estimator_options``: central-node estimator
    parameters (:func:`ivhm_cli.estimator_options.parse_estimator_options`), default all
    but the scenario's sensors (:func:`sensor_parameters`)."""
    return estimate_flight(simulate(scenario, duration_s),
                           {**sensor_parameters(scenario), **(estimator_options or {})})
