"""The health monitors, one record each: package, node, topics, residual channels, the
faults each signs and its signature layout, its noise calibration. The bus contract, the
central node, the launcher, the offline pipeline, the report and the live view derive
from these records; a plug-in adds one through ``IVHM_MONITORS`` (docs/architecture.md).
"""
from __future__ import annotations

import importlib
import importlib.util
import json
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

#: Environment variable: JSON files of plug-in monitor records (os.pathsep between them),
#: read by every process at import, so a node started by the launcher sees them too.
PLUGIN_VARIABLE = 'IVHM_MONITORS'
#: The last value of a curved signature message: the step d (percent) of the model copies.
SIGNATURE_STEP = 'signature_step_pct'


@dataclass(frozen=True)
class Fault:
    """One fault of the fault vector f (percent)."""

    name: str
    label: str                    # alerts and figure titles (the paper's Fig. 6)
    short: str                    # the column of the console table
    prior_sigma_pct: float        # F, eq. (3.27): the expected fault intensity
    warn_pct: float               # default alert thresholds on |estimate|
    error_pct: float
    #: The alert text after the label for a positive and a negative estimate ({:.1f} etc.).
    phrases: tuple[str, str] = ('{:.2f} %', '-{:.2f} %')


@dataclass(frozen=True)
class Channel:
    """One residual channel of a monitor."""

    name: str
    unit: str
    scale: float                  # paper full scale (Fig. 3), what "small" is judged by
    #: The relative linearisation error of the monitor's residual model (the model-error
    #: floor of the estimator's V, docs/estimator.md).
    model_error_fraction: float
    #: Residual noise: None, measured per sensor grade in central_ivhm/residual_noise.json
    #: (scripts/calibrate_noise.py); a number, a white 1-sigma (residual unit) at noise scale 1,
    #: the same for every grade, uncorrelated with the other channels.
    white_sigma: float | None = None


@dataclass(frozen=True)
class Monitor:
    """A subsystem health monitor: a node on the vehicle bus that publishes residual
    channels and their signatures (or, like propulsion, a topic another monitor reads)."""

    name: str                     # node name, as bus.NODE_NAMES
    package: str
    #: What the launcher runs: a module (``python -m``) or a Python file (a plug-in).
    node: str
    #: The topics it reads: names of bus.py's Topic constants (e.g. 'VEHICLE_STATE').
    inputs: tuple[str, ...]
    residual_topic: str = ''      # '' without residuals
    signature_topic: str = ''
    residual_channels: tuple[Channel, ...] = ()
    #: The signature's columns: CHANNEL/FAULT for these faults, channel-major.
    signs: tuple[Fault, ...] = ()
    #: Curved layout: after the signature the curvature (CHANNEL/FAULT/FAULT, each pair
    #: once), the sensitivities to the ``offsets`` inputs' biases (CHANNEL/offset/INPUT),
    #: then SIGNATURE_STEP; else the signature alone (linear in the faults).
    curved: bool = False
    offsets: tuple[str, ...] = ()
    #: Other topics it publishes (for other monitors): (name, channels).
    outputs: tuple[tuple[str, tuple[str, ...]], ...] = ()
    #: ``module:function`` (or ``file.py:function``): its ROS-free core over a whole flight,
    #: ``function(t, bus, parameters) -> FlightOutput`` (bus: topic name -> (n, channels)).
    offline: str = ''
    #: Parameters of its node (and of its offline core).
    parameters: Mapping[str, object] = field(default_factory=dict)

    @property
    def fault_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.signs)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.residual_channels)

    @property
    def signature_channels(self) -> tuple[str, ...]:
        """The names of its signature message's values, in order."""
        c = self.channel_names
        names = signature_channels(c, self.fault_names)
        if self.curved:
            names += (curvature_channels(c, self.fault_names) + offset_channels(c, self.offsets)
                      + (SIGNATURE_STEP,))
        return names

    def offline_core(self) -> Callable[..., FlightOutput]:
        """Its offline function (:attr:`offline`)."""
        where, name = self.offline.rsplit(':', 1)
        if where.endswith('.py'):
            spec = importlib.util.spec_from_file_location(Path(where).stem, where)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(where)
        return getattr(module, name)


def signature_channels(channels: tuple[str, ...], faults: tuple[str, ...]) -> tuple[str, ...]:
    """Names ``CHANNEL/FAULT`` of a signature, channel-major (residual unit per percent)."""
    return tuple(f'{c}/{f}' for c in channels for f in faults)


def curvature_channels(channels: tuple[str, ...], faults: tuple[str, ...]) -> tuple[str, ...]:
    """Names ``CHANNEL/FAULT/FAULT`` of a residual's second differences over the model
    copies, channel-major, each pair of faults once (residual unit per percent^2)."""
    return tuple(f'{c}/{f}/{g}' for c in channels
                 for i, f in enumerate(faults) for g in faults[i:])


def offset_channels(channels: tuple[str, ...], offsets: tuple[str, ...]) -> tuple[str, ...]:
    """Names ``CHANNEL/offset/INPUT`` of a residual's sensitivities to input biases."""
    return tuple(f'{c}/offset/{o}' for c in channels for o in offsets)


@dataclass(frozen=True)
class Samples:
    """A monitor's signature samples, any leading shape (a sample, a flight): signature
    (..., channels, signs), and for a curved layout the curvature (..., channels, signs,
    signs), the offset sensitivities (..., channels, offsets) and the step (...)."""

    residual: np.ndarray
    signature: np.ndarray
    curvature: np.ndarray | None = None
    offsets: np.ndarray | None = None
    step_pct: np.ndarray | None = None

    def since(self, k: int) -> Samples:
        """The samples from the k-th on (of the first axis)."""
        return Samples(*(None if a is None else a[k:] for a in (
            self.residual, self.signature, self.curvature, self.offsets, self.step_pct)))


@dataclass(frozen=True)
class FlightOutput:
    """What a monitor's offline core gives for a flight of n stamps: its other topics
    (name -> (n, channels)), and its samples from stamp ``first`` on."""

    topics: Mapping[str, np.ndarray] = field(default_factory=dict)
    samples: Samples | None = None
    first: int = 0


def decode_signature(monitor: Monitor, residual: np.ndarray, values: np.ndarray) -> Samples:
    """The samples of a residual and signature message's values ((..., channels) and
    (..., len(signature_channels)))."""
    values = np.asarray(values, dtype=float)
    lead = values.shape[:-1]
    c, k = len(monitor.residual_channels), len(monitor.signs)
    signature = values[..., :c * k].reshape(lead + (c, k))
    if not monitor.curved:
        return Samples(np.asarray(residual, dtype=float), signature)
    upper = np.triu_indices(k)
    n_pairs, n_offsets = len(upper[0]), len(monitor.offsets)
    pairs = values[..., c * k:c * (k + n_pairs)].reshape(lead + (c, n_pairs))
    curvature = np.zeros(lead + (c, k, k))
    curvature[..., upper[0], upper[1]] = pairs
    curvature[..., upper[1], upper[0]] = pairs
    offsets = values[..., c * (k + n_pairs):c * (k + n_pairs + n_offsets)].reshape(
        lead + (c, n_offsets))
    return Samples(np.asarray(residual, dtype=float), signature, curvature, offsets,
                   values[..., -1])


# ------------------------------------------------------------------- the shipped records
THRUST_LOSS = Fault('thrust_loss', 'ENGINE THRUST', 'thrust', 20.0, 0.5, 2.0,
                    ('{:.1f} % BELOW NOMINAL', '{:.1f} % ABOVE NOMINAL'))
DRAG_INCREASE = Fault('drag_increase', 'AIR DRAG', 'drag', 3.16, 2.0, 5.0,
                      ('{:.1f} % ABOVE NOMINAL', '{:.1f} % BELOW NOMINAL'))
GIMBAL_SLUGGISHNESS = Fault('gimbal_sluggishness', 'GIMBAL ACTUATOR SLUGGISHNESS', 'gimbal',
                            10.0, 10.0, 30.0, ('{:.1f} %', '-{:.1f} %'))
PITCH_SENSOR_GAIN = Fault('pitch_sensor_gain', 'PITCH SENSOR GAIN', 'pitch', 0.71, 0.25, 1.0,
                          ('{:.2f} % LOW', '{:.2f} % HIGH'))
#: The paper's fault vector, eq. (3.13)-(3.17): the faults the vehicle model knows.
PAPER_FAULTS = (THRUST_LOSS, DRAG_INCREASE, GIMBAL_SLUGGISHNESS, PITCH_SENSOR_GAIN)

PROPULSION = Monitor(
    'propulsion_hm', 'propulsion_hm', 'propulsion_hm.propulsion_node', ('VEHICLE_STATE',),
    outputs=(('/propulsion/thrust', ('thrust', 'thrust/thrust_loss')),),
    offline='propulsion_hm.thrust_model:offline_thrust')
GNC = Monitor(
    'gnc_hm', 'gnc_hm', 'gnc_hm.gnc_node',
    ('VEHICLE_STATE', 'VEHICLE_ACCEL', 'GIMBAL_SERVO', 'PROPULSION_THRUST'),
    '/gnc/residual', '/gnc/signature',
    (Channel('velocity_rate', 'ft/s^2', 1.5, 5e-5),
     Channel('flight_path_angle_rate', 'rad/s', 3e-3, 5e-5),
     Channel('body_accel', 'rad/s^2', 1e-3, 3e-5)),
    PAPER_FAULTS, curved=True, offsets=('pitch',), offline='gnc_hm.predictor:offline_gnc')
GIMBAL = Monitor(
    'gimbal_hm', 'gimbal_hm', 'gimbal_hm.gimbal_node', ('GIMBAL_SERVO',),
    '/gimbal/residual', '/gimbal/signature', (Channel('servo_rate', 'rad/s', 5e-3, 2e-5),),
    PAPER_FAULTS, offline='gimbal_hm.residual:offline_gimbal')
SHIPPED: tuple[Monitor, ...] = (PROPULSION, GNC, GIMBAL)


class MonitorRecordError(ValueError):
    """A plug-in record file that cannot be read or has a bad field."""


def _from_json(path: str) -> Monitor:
    """A plug-in record from its JSON file (the Monitor fields; channels and faults as
    objects of their fields, a shipped fault by its name)."""
    try:
        data = json.loads(Path(path).read_text())
        return _record(data)
    except OSError as err:
        raise MonitorRecordError(f'{path}: {err.strerror}') from None
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise MonitorRecordError(f'{path}: {err}') from None


def _record(data: dict) -> Monitor:
    known = {f.name: f for f in PAPER_FAULTS}
    if unknown := set(data) - {f.name for f in fields(Monitor)}:
        raise ValueError(f'unknown monitor field {sorted(unknown)[0]!r}')
    data['inputs'] = tuple(data.get('inputs', ()))
    data['residual_channels'] = tuple(Channel(**c) for c in data.get('residual_channels', ()))
    data['signs'] = tuple(known[f] if isinstance(f, str) else
                          Fault(**{**f, 'phrases': tuple(f.get('phrases', Fault.phrases))})
                          for f in data.get('signs', ()))
    data['offsets'] = tuple(data.get('offsets', ()))
    data['outputs'] = tuple((name, tuple(channels)) for name, channels in data.get('outputs', ()))
    return Monitor(**data)


def registered() -> tuple[Monitor, ...]:
    """The shipped monitors, then those of the plug-in files in ``IVHM_MONITORS``."""
    files = [p for p in os.environ.get(PLUGIN_VARIABLE, '').split(os.pathsep) if p]
    return SHIPPED + tuple(_from_json(p) for p in files)


def checked(make: Callable[[], object]):
    """``make()``; on a bad plug-in record, one line and exit status 2: bad input, in
    every process that reads the records."""
    try:
        return make()
    except MonitorRecordError as bad:
        print(f'{PLUGIN_VARIABLE}: {bad}', file=sys.stderr)
        raise SystemExit(2) from None


#: Every monitor of this process, in the order of the residual vector r.
MONITORS: tuple[Monitor, ...] = checked(registered)
#: The monitors with residuals (what the central node reads).
RESIDUAL_MONITORS: tuple[Monitor, ...] = tuple(m for m in MONITORS if m.residual_topic)
#: The fault vector f: every fault some monitor signs, in the order first signed.
FAULTS: tuple[Fault, ...] = tuple({f.name: f for m in MONITORS for f in m.signs}.values())
