"""Campaign files (YAML, docs/campaigns.md): a base scenario, the noise grades and groups of
flights with their per-fault and per-anomaly draws, validated field by field
(:class:`ascent_sim.scenario.ScenarioError`); flight ``index`` draws from
``SeedSequence([seed, index])`` alone, the same on any worker."""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ascent_model.anomalies import ANOMALIES
from ascent_sim.scenario import ScenarioError, parse_scenario, read_yaml
from ascent_sim.sensors import DEFAULT_GRADE, GRADES
from ivhm_common.bus import FAULTS


@dataclass(frozen=True)
class Range:
    """A uniform draw in [low, high]; low == high is a fixed value."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        # Always one variate, so that a fixed field keeps the stream of the others in place.
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class FaultDraw:
    value: Range                  # percent
    present: float = 1.0          # probability that the fault is seeded at all
    onset: Range = Range(0.0, 0.0)   # s
    ramp: Range = Range(0.0, 0.0)    # s; 0 = step


@dataclass(frozen=True)
class Group:
    name: str
    weight: int
    faults: dict[str, FaultDraw]
    #: (grade, scale) of the sensor noise; None = noise-free.
    noise: tuple[str, float] | None
    #: Anomalies outside the estimator's model (ascent_model.anomalies), in their units;
    #: drawn after the noise seed, so that a group without them draws as before.
    anomalies: dict[str, FaultDraw] = field(default_factory=dict)


@dataclass(frozen=True)
class Campaign:
    name: str
    seed: int
    flights: int
    base: dict                    # the base scenario, scenario-file schema
    groups: tuple[Group, ...]     # one per (group, grade)

    @property
    def cycle(self) -> tuple[int, ...]:
        """Group index of flight i is cycle[i % len(cycle)]: each group ``weight`` times,
        interleaved so that any run of flights covers the groups evenly."""
        slots = [(k / g.weight, gi) for gi, g in enumerate(self.groups) for k in range(g.weight)]
        return tuple(gi for _, gi in sorted(slots))

    def flight_seed(self, index: int) -> int:
        """The one seed of flight ``index`` (32 bits, exact in any JSON reader)."""
        return int(np.random.SeedSequence([self.seed, index]).generate_state(1)[0])

    def draw(self, index: int) -> tuple[str, dict]:
        """Group name and drawn scenario (scenario-file schema) of flight ``index``."""
        group = self.groups[self.cycle[index % len(self.cycle)]]
        rng = np.random.default_rng(self.flight_seed(index))
        scenario = copy.deepcopy(self.base)
        scenario['name'] = f'{self.name}-{index:06d}'
        scenario['faults'] = _drawn(scenario.get('faults'), FAULTS, group.faults, rng)
        noise_seed = int(rng.integers(2 ** 31))
        if group.noise is not None:
            grade, scale = group.noise
            scenario['noise'] = {'seed': noise_seed, 'grade': grade, 'scale': scale}
        else:
            scenario.pop('noise', None)
        if group.anomalies:
            scenario['anomalies'] = _drawn(scenario.get('anomalies'), ANOMALIES,
                                           group.anomalies, rng)
        return group.name, scenario


def _drawn(base: dict | None, names: tuple[str, ...], draws: dict[str, FaultDraw],
           rng: np.random.Generator) -> dict:
    """The profiles of ``base`` with those of ``draws`` drawn over them, in ``names`` order."""
    profiles = dict(base or {})
    for name in names:
        draw = draws.get(name)
        if draw is None:
            continue
        present = rng.uniform() < draw.present
        value, onset, ramp = draw.value.draw(rng), draw.onset.draw(rng), draw.ramp.draw(rng)
        if present:
            profiles[name] = {'value': value, 'onset': onset, 'ramp': ramp}
        else:
            profiles.pop(name, None)
    return profiles


def _mapping(value: object, where: str, allowed: set[str],
             required: set[str] = frozenset()) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f'{where}: expected a mapping, got {value!r}')
    unknown = sorted(set(map(str, value)) - allowed)
    if unknown:
        raise ScenarioError(f'{where}: unknown field {unknown[0]!r} '
                            f'(allowed: {", ".join(sorted(allowed))})')
    missing = sorted(required - set(value))
    if missing:
        raise ScenarioError(f'{where}.{missing[0]}: missing')
    return value


def _number(value: object, where: str, minimum: float = 0.0, maximum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f'{where}: expected a finite number, got {value!r}')
    if value < minimum or (maximum is not None and value > maximum):
        bounds = f'>= {minimum:g}' if maximum is None else f'in [{minimum:g}, {maximum:g}]'
        raise ScenarioError(f'{where}: must be {bounds}, got {value!r}')
    return float(value)


def _range(value: object, where: str, minimum: float = 0.0) -> Range:
    """A number (fixed) or [low, high] (uniform)."""
    if isinstance(value, list):
        if len(value) != 2:
            raise ScenarioError(f'{where}: expected a number or [low, high], got {value!r}')
        low, high = (_number(v, f'{where}[{i}]', minimum) for i, v in enumerate(value))
        if low > high:
            raise ScenarioError(f'{where}: low {low:g} above high {high:g}')
        return Range(low, high)
    number = _number(value, where, minimum)
    return Range(number, number)


def _fault_draw(value: object, where: str, minimum: float = 0.0) -> FaultDraw:
    """A fault's (or, with ``minimum`` -inf, an anomaly's) draw."""
    if not isinstance(value, dict):
        return FaultDraw(_range(value, where, minimum))
    spec = _mapping(value, where, {'value', 'present', 'onset', 'ramp'}, {'value'})
    return FaultDraw(value=_range(spec['value'], f'{where}.value', minimum),
                     present=_number(spec.get('present', 1.0), f'{where}.present', 0.0, 1.0),
                     onset=_range(spec.get('onset', 0.0), f'{where}.onset'),
                     ramp=_range(spec.get('ramp', 0.0), f'{where}.ramp'))


def _noise(value: object, where: str) -> list[tuple[str, float] | None]:
    """The noise of a group: one entry per grade (a list of grades repeats the groups)."""
    if value is None:
        return [None]
    spec = _mapping(value, where, {'grade', 'scale'})
    grades = spec.get('grade', DEFAULT_GRADE)
    grades = grades if isinstance(grades, list) else [grades]
    if not grades:
        raise ScenarioError(f'{where}.grade: empty list')
    for grade in grades:
        if grade not in GRADES:
            raise ScenarioError(f'{where}.grade: expected one of {", ".join(GRADES)} '
                                f'(or a list of them), got {grade!r}')
    scale = _number(spec.get('scale', 1.0), f'{where}.scale')
    return [(grade, scale) for grade in grades]


def _check_corners(campaign: Campaign, where: str) -> None:
    """Every group's largest draw must be a valid scenario (fault and anomaly limits, onset
    within the duration, the noise schema): the scenario parser decides, as for any scenario
    file. An anomaly's corners are both ends of its range (either sign)."""
    for group in campaign.groups:
        for end in ('low', 'high'):
            corner = copy.deepcopy(campaign.base)
            corner['faults'] = {**(corner.get('faults') or {}), **{
                f: {'value': d.value.high, 'onset': d.onset.high, 'ramp': d.ramp.high}
                for f, d in group.faults.items()}}
            corner['anomalies'] = {**(corner.get('anomalies') or {}), **{
                a: {'value': getattr(d.value, end), 'onset': d.onset.high, 'ramp': d.ramp.high}
                for a, d in group.anomalies.items()}}
            _check_corner(corner, group, where)


def _check_corner(corner: dict, group: Group, where: str) -> None:
    if group.noise is not None:
        corner['noise'] = {'seed': 0, 'grade': group.noise[0], 'scale': group.noise[1]}
    else:
        corner.pop('noise', None)
    parse_scenario(corner, f'{where}: group {group.name}: drawn scenario')


def parse_campaign(data: object, source: str) -> Campaign:
    """A Campaign from the parsed YAML ``data`` of the file ``source`` (the base scenario's
    path is relative to the campaign file)."""
    spec = _mapping(data if data is not None else {}, source,
                    {'name', 'seed', 'flights', 'scenario', 'duration', 'noise', 'faults',
                     'groups'})
    name = spec.get('name', Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f'{source}: name: expected text, got {name!r}')
    seed = spec.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f'{source}: seed: expected a non-negative integer, got {seed!r}')
    flights = spec.get('flights', 100)
    if isinstance(flights, bool) or not isinstance(flights, int) or flights < 1:
        raise ScenarioError(f'{source}: flights: expected a positive integer, got {flights!r}')
    base: dict = {}
    if spec.get('scenario') is not None:
        if not isinstance(spec['scenario'], str):
            raise ScenarioError(f'{source}: scenario: expected a scenario file path, '
                                f'got {spec["scenario"]!r}')
        base_path = Path(source).parent / spec['scenario']
        base = read_yaml(base_path) or {}
        parse_scenario(base, str(base_path))   # validates it, one line on error
    base.pop('name', None)
    if spec.get('duration') is not None:
        base['duration'] = _number(spec['duration'], f'{source}: duration')
    top_noise = spec.get('noise')
    if 'groups' in spec:
        if 'faults' in spec:
            raise ScenarioError(f'{source}: faults: give the draws inside groups, or no groups')
        groups_spec = spec['groups']
        if not isinstance(groups_spec, list) or not groups_spec:
            raise ScenarioError(f'{source}: groups: expected a non-empty list of groups')
    else:
        groups_spec = [{'name': name, 'faults': spec.get('faults') or {}}]
    groups: list[Group] = []
    for k, group_spec in enumerate(groups_spec):
        where = f'{source}: groups[{k}]'
        g = _mapping(group_spec, where, {'name', 'weight', 'faults', 'anomalies', 'noise'},
                     {'name'})
        if not isinstance(g['name'], str) or not g['name']:
            raise ScenarioError(f'{where}.name: expected text, got {g["name"]!r}')
        weight = g.get('weight', 1)
        if isinstance(weight, bool) or not isinstance(weight, int) or weight < 1:
            raise ScenarioError(f'{where}.weight: expected a positive integer, got {weight!r}')
        faults = {str(f): _fault_draw(v, f'{where}.faults.{f}') for f, v in
                  _mapping(g.get('faults') or {}, f'{where}.faults', set(FAULTS)).items()}
        anomalies = {str(a): _fault_draw(v, f'{where}.anomalies.{a}', -math.inf) for a, v in
                     _mapping(g.get('anomalies') or {}, f'{where}.anomalies',
                              set(ANOMALIES)).items()}
        noises = _noise(g['noise'], f'{where}.noise') if 'noise' in g else _noise(
            top_noise, f'{source}: noise')
        for noise in noises:
            label = g['name'] if len(noises) == 1 or noise is None else f'{g["name"]}/{noise[0]}'
            groups.append(Group(label, weight, faults, noise, anomalies))
    labels = [g.name for g in groups]
    if len(set(labels)) != len(labels):
        duplicate = next(x for x in labels if labels.count(x) > 1)
        raise ScenarioError(f'{source}: groups: name {duplicate!r} given twice')
    campaign = Campaign(name=name, seed=seed, flights=flights, base=base, groups=tuple(groups))
    _check_corners(campaign, source)
    return campaign


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file."""
    return parse_campaign(read_yaml(path, 'campaign'), str(path))
