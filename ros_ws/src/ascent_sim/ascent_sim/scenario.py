"""Scenario files (YAML, see the README): seeded faults with constant, step and ramp
profiles, anomalies outside the estimator's model (same profiles, for the simulator
alone), flight duration, optional sensor noise. Loading validates every field and raises
:class:`ScenarioError` with one line naming the field."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ascent_model import anomalies as anomaly_kinds
from ascent_model.faults import (SERVO_BANDWIDTH_NOMINAL, SERVO_BANDWIDTH_PER_PERCENT, FaultProfile,
                                 fault_vector)
from ascent_sim.sensors import DEFAULT_GRADE, GRADES
from ivhm_common.bus import FAULTS, GIMBAL_SLUGGISHNESS, THRUST_LOSS, VEHICLE_FAULTS

#: Largest fault values (percent) the fault models admit: 100 % thrust loss is an engine
#: out (no thrust, eq. 3.14), ~250.7 % sluggishness a servo with no bandwidth left (eq.
#: 3.16). Beyond, thrust or bandwidth would turn negative: the simulator would fail
#: half-way instead of rejecting the file.
FAULT_LIMITS: dict[str, float] = {
    THRUST_LOSS: 100.0,
    GIMBAL_SLUGGISHNESS: SERVO_BANDWIDTH_NOMINAL / SERVO_BANDWIDTH_PER_PERCENT,
}


class ScenarioError(ValueError):
    """A scenario that does not follow the contract; the message names the field."""


@dataclass(frozen=True)
class Scenario:
    name: str
    faults: dict[str, FaultProfile] = field(default_factory=dict)
    #: Flight length (s); None = fly to engine cut-off.
    duration_s: float | None = None
    #: Seed of the optional sensor noise; None = noise-free, as in the paper.
    noise_seed: int | None = None
    #: Sensor grade (ascent_sim.sensors.GRADES) of a noisy flight.
    noise_grade: str = DEFAULT_GRADE
    #: Multiplier of the grade's sensor sigmas (white and bias).
    noise_scale: float = 1.0
    #: Seeded anomalies (ascent_model.anomalies.ANOMALIES, in their units): the simulator's
    #: alone, no health monitor nor the central node is told.
    anomalies: dict[str, FaultProfile] = field(default_factory=dict)

    def fault_vector(self, t_s: float) -> np.ndarray:
        """The true fault vector f(t) (percent) in the order of bus.FAULTS."""
        return fault_vector(self.profiles, t_s)

    @property
    def profiles(self) -> tuple[FaultProfile, ...]:
        """The seeded fault profiles in the order of bus.FAULTS (absent = 0)."""
        return tuple(self.faults.get(f, FaultProfile(0.0)) for f in FAULTS)

    @property
    def vehicle_profiles(self) -> tuple[FaultProfile, ...]:
        """The profiles of the faults the vehicle model knows (bus.VEHICLE_FAULTS), which
        the simulator flies; a plug-in monitor's fault is its own plant's."""
        return tuple(self.faults.get(f, FaultProfile(0.0)) for f in VEHICLE_FAULTS)

    def anomaly(self, kind: str) -> FaultProfile:
        """The seeded profile of anomaly ``kind`` (absent = 0)."""
        return self.anomalies.get(kind, FaultProfile(0.0))


def _number(value: object, where: str, minimum: float | None = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f'{where}: expected a number, got {value!r}')
    number = float(value)
    if not math.isfinite(number):
        raise ScenarioError(f'{where}: expected a finite number, got {value!r}')
    if minimum is not None and number < minimum:
        raise ScenarioError(f'{where}: must be >= {minimum:g}, got {number:g}')
    return number


def _mapping(value: object, where: str, allowed: set[str]) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f'{where}: expected a mapping, got {value!r}')
    unknown = sorted(set(map(str, value)) - allowed)
    if unknown:
        raise ScenarioError(f'{where}: unknown field {unknown[0]!r} (allowed: {", ".join(sorted(allowed))})')
    return value


def _fault(value: object, where: str, minimum: float | None = 0.0) -> FaultProfile:
    """A profile: a number from lift-off, or value / onset / ramp (``minimum``: of the value)."""
    if isinstance(value, dict):
        spec = _mapping(value, where, {'value', 'onset', 'ramp'})
        if 'value' not in spec:
            raise ScenarioError(f'{where}.value: missing')
        return FaultProfile(_number(spec['value'], f'{where}.value', minimum),
                            _number(spec.get('onset', 0.0), f'{where}.onset'),
                            _number(spec.get('ramp', 0.0), f'{where}.ramp'))
    return FaultProfile(_number(value, where, minimum))


def _anomalies(value: object, source: str, duration: float | None) -> dict[str, FaultProfile]:
    """The ``anomalies:`` block: either sign, |value| within the kind's limit."""
    spec = _mapping(value or {}, f'{source}: anomalies', set(anomaly_kinds.ANOMALIES))
    out = {}
    for kind, item in spec.items():
        where = f'{source}: anomalies.{kind}'
        profile = _fault(item, where, minimum=None)
        limit = anomaly_kinds.LIMITS[kind]
        if abs(profile.value) > limit:
            raise ScenarioError(f'{where}: |value| must be <= {limit:g} '
                                f'{anomaly_kinds.UNITS[kind]}, got {profile.value:g}')
        if duration is not None and profile.onset_s > duration:
            raise ScenarioError(f'{where}.onset: {profile.onset_s:g} s is beyond the '
                                f'duration {duration:g} s')
        out[str(kind)] = profile
    return out


def parse_scenario(data: object, source: str = 'scenario') -> Scenario:
    """A Scenario from the parsed YAML document ``data``."""
    if data is None:
        data = {}
    spec = _mapping(data, source, {'name', 'duration', 'faults', 'anomalies', 'noise'})
    name = spec.get('name', Path(source).stem)
    if not isinstance(name, str):
        raise ScenarioError(f'{source}: name: expected text, got {name!r}')
    duration = spec.get('duration')
    if duration is not None:
        duration = _number(duration, f'{source}: duration')
        if duration <= 0.0:
            raise ScenarioError(f'{source}: duration: must be > 0, got {duration:g}')
    faults_spec = _mapping(spec.get('faults') or {}, f'{source}: faults', set(FAULTS))
    faults = {str(k): _fault(v, f'{source}: faults.{k}') for k, v in faults_spec.items()}
    for k, profile in faults.items():
        limit = FAULT_LIMITS.get(k)
        if limit is not None and profile.value > limit:
            raise ScenarioError(f'{source}: faults.{k}: must be <= {limit:.4g} % (the fault model '
                                f'has no meaning beyond), got {profile.value:g}')
        if duration is not None and profile.onset_s > duration:
            raise ScenarioError(f'{source}: faults.{k}.onset: {profile.onset_s:g} s is beyond the '
                                f'duration {duration:g} s')
    anomalies = _anomalies(spec.get('anomalies'), source, duration)
    noise_seed, noise_grade, noise_scale = None, DEFAULT_GRADE, 1.0
    if spec.get('noise') is not None:
        noise = _mapping(spec['noise'], f'{source}: noise', {'seed', 'grade', 'scale'})
        if 'seed' not in noise:
            raise ScenarioError(f'{source}: noise.seed: missing (noise needs a seed; leave '
                                f'noise out for a noise-free flight)')
        seed = noise['seed']
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f'{source}: noise.seed: expected a non-negative integer, got {seed!r}')
        noise_seed = seed
        noise_scale = _number(noise.get('scale', 1.0), f'{source}: noise.scale')
        noise_grade = noise.get('grade', DEFAULT_GRADE)
        if not isinstance(noise_grade, str) or noise_grade not in GRADES:
            raise ScenarioError(f'{source}: noise.grade: expected one of {", ".join(GRADES)}, '
                                f'got {noise_grade!r}')
    return Scenario(name=name, faults=faults, duration_s=duration, noise_seed=noise_seed,
                    noise_grade=noise_grade, noise_scale=noise_scale, anomalies=anomalies)


def read_yaml(path: str | Path, kind: str = 'scenario') -> object:
    """The parsed YAML document of a ``kind`` file (scenario, campaign); ScenarioError with
    one line if it cannot be read or is not YAML."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ScenarioError(f'{path}: cannot read {kind} file ({err.strerror})') from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise ScenarioError(f'{path}: malformed YAML{where}') from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    return parse_scenario(read_yaml(path), str(path))
