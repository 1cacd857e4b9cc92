"""What the estimated faults mean for the mission: at every estimate update the rest of the
ascent flown ahead at three sigma points of the thrust-loss posterior (cut-off time,
delta-v margin with its 1-sigma, perigee, apogee, p_orbit, the advisory). Why these sigma
points, the model-error table, the thresholds: docs/prognosis.md.
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ascent_model import faults, vehicle
from ascent_prognosis.propagation import EndOfBurn, GuidanceStart, fly_ahead
from ivhm_common import bus

#: The 3-point Gauss-Hermite rule: abscissae in sigmas and weights (exact for a Gaussian
#: on polynomials up to degree 5).
SIGMA_POINTS = (0.0, math.sqrt(3.0), -math.sqrt(3.0))
SIGMA_WEIGHTS = (2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0)
#: p_orbit below which the advisory is MARGIN LOW, and ORBIT NOT REACHABLE.
P_MARGIN_LOW = 0.99
P_NOT_REACHABLE = 1e-4
#: A window whose fit chi^2 / dof exceeds this saw the faults change (the persistent
#: estimator's consistency ratio): its estimate does not call ORBIT NOT REACHABLE.
CONSISTENT_FIT_RATIO = 2.0
#: Fault values (percent) the vehicle is flown ahead with are held to these: a window
#: across an onset can estimate anything (a thrust loss above 100 %).
FAULT_DOMAIN: dict[str, tuple[float, float]] = {
    bus.THRUST_LOSS: (-20.0, 50.0), bus.DRAG_INCREASE: (-50.0, 200.0),
    bus.PITCH_SENSOR_GAIN: (-20.0, 20.0)}
#: The propagation's error against the simulator by update time (model_error.json,
#: written by scripts/calibrate_prognosis.py).
MODEL_ERROR_FILE = Path(__file__).with_name('model_error.json')


@dataclass(frozen=True)
class ModelError:
    """Mean and scatter of (propagated - simulated) delta-v margin (ft/s) and cut-off
    time (s) against the update time (s), from the calibration flights."""

    t_s: np.ndarray
    margin_bias_ft_s: np.ndarray
    margin_sigma_ft_s: np.ndarray
    cutoff_bias_s: np.ndarray
    cutoff_sigma_s: np.ndarray

    @classmethod
    def load(cls, path: Path = MODEL_ERROR_FILE) -> ModelError:
        data = json.loads(path.read_text(encoding='utf-8'))
        return cls(**{k: np.asarray(data[k], dtype=float) for k in
                      ('t_s', 'margin_bias_ft_s', 'margin_sigma_ft_s', 'cutoff_bias_s',
                       'cutoff_sigma_s')})

    @classmethod
    def none(cls) -> ModelError:
        zero = np.zeros(1)
        return cls(zero, zero, zero, zero, zero)

    def at(self, t_s: float) -> tuple[float, float, float, float]:
        return tuple(float(np.interp(t_s, self.t_s, v)) for v in (
            self.margin_bias_ft_s, self.margin_sigma_ft_s, self.cutoff_bias_s,
            self.cutoff_sigma_s))


@dataclass(frozen=True)
class BusState:
    """What the prognosis reads of the vehicle bus at the update time (bus units)."""

    t_s: float
    altitude_ft: float
    velocity_ft_s: float
    flight_path_angle_rad: float
    pitch_rad: float

    @classmethod
    def from_state(cls, t_s: float, values) -> BusState:
        """From a /vehicle/state sample's values (bus.STATE_CHANNELS order)."""
        at = dict(zip(bus.STATE_CHANNELS, values))
        return cls(t_s, at[bus.ALTITUDE], at[bus.VELOCITY], at[bus.FLIGHT_PATH_ANGLE],
                   at[bus.PITCH])


def _fly(state: BusState, estimate: Mapping[str, float], thrust_loss: float,
         start: GuidanceStart) -> tuple[EndOfBurn, np.ndarray]:
    def held(fault: str, value: float) -> float:
        low, high = FAULT_DOMAIN[fault]
        return min(max(value, low), high)
    return fly_ahead(state.t_s, state.altitude_ft, state.velocity_ft_s,
                     state.flight_path_angle_rad, state.pitch_rad,
                     faults.faulty_thrust(1.0, held(bus.THRUST_LOSS, thrust_loss)),
                     faults.drag_factor(held(bus.DRAG_INCREASE, estimate[bus.DRAG_INCREASE])),
                     faults.true_pitch(1.0, held(bus.PITCH_SENSOR_GAIN,
                                                 estimate[bus.PITCH_SENSOR_GAIN])), start)


def speed_to_time(margin_ft_s: float, end: EndOfBurn) -> float:
    """The burn time (s) a speed (ft/s) is worth at the end of the burn."""
    stage = vehicle.STAGE_2
    acceleration = stage.vacuum_thrust_lbf * end.thrust_factor / end.mass_slug
    return abs(margin_ft_s) / acceleration


def advisory_message(record: Mapping[str, object]) -> str:
    """The operator's line for a summary.json ``prognosis`` entry."""
    margin, sigma = record['delta_v_margin_ft_s'], record['delta_v_margin_sigma_ft_s']
    p = f"(p_orbit {record['p_orbit']:.3g})"
    if margin < 0.0:
        return (f"PROPELLANT RUNS OUT {record['time_short_s']:.1f} s BEFORE ORBIT: "
                f"{-margin:.0f} +- {sigma:.0f} ft/s SHORT {p}")
    return f"CUT-OFF AT {record['cutoff_time_s']:.1f} s: {margin:.0f} +- {sigma:.0f} ft/s MARGIN {p}"


def warm_up() -> None:
    """Load the compiled propagation (a flight ahead from the end of the pitch-over of
    the nominal ascent, roughly)."""
    Prognosis(ModelError.none()).update(BusState(20.0, 3_100.0, 325.0, 1.51, 1.45),
                                        dict.fromkeys(bus.FAULTS, 0.0),
                                        dict.fromkeys(bus.FAULTS, 0.0), 1.0)


@dataclass
class Prognosis:
    """The prognosis of one flight: call :meth:`update` with each estimate update in
    order; it keeps the guidance warm starts and the advisory's persistence."""

    model_error: ModelError = field(default_factory=ModelError.load)
    start: GuidanceStart = field(default_factory=GuidanceStart)
    _called: bool = False           # ORBIT NOT REACHABLE stands

    def update(self, state: BusState, estimate: Mapping[str, float],
               sigma: Mapping[str, float], fit_ratio: float) -> dict:
        """The summary.json ``prognosis`` entry of the update at ``state.t_s``: the
        facts of bus.PROGNOSIS_FIELDS and the ``message``."""
        cpu_start = time.process_time()
        thrust_loss, thrust_sigma = estimate[bus.THRUST_LOSS], sigma[bus.THRUST_LOSS]
        ends = []
        for k, x in enumerate(SIGMA_POINTS):
            end, raw = _fly(state, estimate, thrust_loss + x * thrust_sigma, self.start)
            if k == 0:
                centre_raw = raw
            ends.append(end)
        consistent = bool(fit_ratio <= CONSISTENT_FIT_RATIO)
        if consistent:   # a nonsense estimate's plans would lead the next shooting astray
            self.start.advance(centre_raw)
        bias, model_sigma, cutoff_bias, cutoff_model_sigma = self.model_error.at(state.t_s)
        margins = np.array([e.delta_v_margin_ft_s for e in ends]) - bias
        # Depletion comes at a known time: only a cut-off carries the model's error.
        cutoffs = np.array([e.time_s - (cutoff_bias if e.reached_orbit else 0.0) for e in ends])
        w = np.array(SIGMA_WEIGHTS)
        margin = float(w @ margins)
        margin_sigma = math.sqrt(float(w @ (margins - margin) ** 2) + model_sigma ** 2)
        cutoff = float(w @ cutoffs)
        cutoff_sigma = math.sqrt(float(w @ (cutoffs - cutoff) ** 2) + cutoff_model_sigma ** 2)
        p_orbit = 0.5 * math.erfc(-margin / (max(margin_sigma, 1e-9) * math.sqrt(2.0)))
        record = {
            't': state.t_s, 'cutoff_time_s': cutoff, 'cutoff_time_sigma_s': cutoff_sigma,
            'delta_v_margin_ft_s': margin, 'delta_v_margin_sigma_ft_s': margin_sigma,
            'perigee_nmi': ends[0].perigee_nmi, 'apogee_nmi': ends[0].apogee_nmi,
            'p_orbit': p_orbit, 'advisory': self._advise(p_orbit, consistent),
            'consistent': consistent,
            'time_short_s': speed_to_time(min(margin, 0.0), ends[0]),
        }
        record['message'] = advisory_message(record)
        record['cpu_s'] = time.process_time() - cpu_start
        return record

    def _advise(self, p_orbit: float, consistent: bool) -> str:
        """ORBIT NOT REACHABLE on a consistent update below P_NOT_REACHABLE (the windows
        across an onset, two or three in a row, estimate nonsense: they can neither call
        it nor withdraw it); withdrawn only by a consistent update back above
        P_MARGIN_LOW."""
        if consistent and p_orbit < P_NOT_REACHABLE:
            self._called = True
        elif consistent and p_orbit >= P_MARGIN_LOW:
            self._called = False
        if self._called:
            return bus.ORBIT_NOT_REACHABLE
        return bus.MARGIN_LOW if p_orbit < P_MARGIN_LOW else bus.NOMINAL_ADVISORY
