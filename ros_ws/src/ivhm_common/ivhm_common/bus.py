"""The vehicle-bus contract: topic names, channel and fault names, units, QoS settings, run
identity (RUN_ID_FIELD). The only module that spells a topic or channel name; ROS-free
(the ROS conversions: :mod:`ivhm_common.bus_msgs`). Stamps are vehicle time since lift-off;
run identity and foreign samples: docs/data_path.md.
"""
from __future__ import annotations

import math
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from ivhm_common import monitors
from ivhm_common.monitors import SIGNATURE_STEP

#: Bus sample interval (s): the paper logs every 0.1 s; the digital GN&C runs at this rate.
SAMPLE_INTERVAL_S = 0.1
#: Two times (s) closer than this are the same stamp: stamps are whole nanoseconds, while
#: float sums of intervals miss them by rounding (0.2 + 0.1 > 0.3).
STAMP_TOLERANCE_S = 1e-6

#: Where a sample carries the identity of its run.
RUN_ID_FIELD = 'header.frame_id'


def new_run_id() -> str:
    """A run id no other run of any machine shares (64 random bits, hex)."""
    return f'run-{secrets.token_hex(8)}'


# ----------------------------------------------------------------------------- faults
#: Order of the fault vector f (percent), eq. (3.13) of the paper: every fault the health
#: monitors sign (ivhm_common.monitors), the paper's four first.
FAULTS: tuple[str, ...] = tuple(f.name for f in monitors.FAULTS)
#: The faults the vehicle model knows (the simulator's), eq. (3.14)-(3.17).
VEHICLE_FAULTS: tuple[str, ...] = tuple(f.name for f in monitors.PAPER_FAULTS)
THRUST_LOSS, DRAG_INCREASE, GIMBAL_SLUGGISHNESS, PITCH_SENSOR_GAIN = VEHICLE_FAULTS

#: Human-readable fault labels for alerts and figures (the paper's Fig. 6 titles).
FAULT_LABELS: dict[str, str] = {f.name: f.label for f in monitors.FAULTS}

#: The alert of a window no fault hypothesis of the estimator explains (a fault outside
#: the model); with the faults, the alerts of an update.
UNMODELED_ANOMALY = 'unmodeled_anomaly'
ALERTS: tuple[str, ...] = FAULTS + (UNMODELED_ANOMALY,)
ANOMALY_LABEL = 'UNMODELED ANOMALY'

# ----------------------------------------------------------------------------- channels
#: /vehicle/state, eq. (3.1): X = [kappa, h, v, gamma, delta, omega_e, omega, theta].
STATE_CHANNELS: tuple[str, ...] = (
    'downrange_angle',     # kappa, rad
    'altitude',            # h, ft
    'velocity',            # v, ft/s
    'flight_path_angle',   # gamma, rad
    'gimbal_angle',        # delta, rad (engine bell relative to the body)
    'engine_rate',         # omega_e, rad/s (inertial rotation rate of the engine bell)
    'body_rate',           # omega, rad/s (inertial rotation rate of the body, rate gyro)
    'pitch',               # theta, rad (from local horizontal, as the pitch sensor reads it)
)
(DOWNRANGE_ANGLE, ALTITUDE, VELOCITY, FLIGHT_PATH_ANGLE, GIMBAL_ANGLE, ENGINE_RATE, BODY_RATE,
 PITCH) = STATE_CHANNELS
#: /vehicle/accel, eq. (3.2): A = [dv/dt, dgamma/dt, domega/dt].
ACCEL_CHANNELS: tuple[str, ...] = (
    'velocity_rate',           # ft/s^2
    'flight_path_angle_rate',  # rad/s
    'body_accel',              # rad/s^2
)
#: /gimbal/servo: actuator position x_act and servo command x_d (rad).
SERVO_CHANNELS: tuple[str, ...] = ('actuator_position', 'servo_command')
#: /propulsion/thrust: thrust T = F_T(h, t) (lbf) and dT/d(thrust_loss) (lbf per percent).
(_THRUST_TOPIC, THRUST_CHANNELS), = monitors.PROPULSION.outputs
THRUST = THRUST_CHANNELS[0]
#: Residual channels, eq. (3.8) and (3.11); the same names as the accelerations they test.
GNC_RESIDUAL_CHANNELS: tuple[str, ...] = monitors.GNC.channel_names
GIMBAL_RESIDUAL_CHANNELS: tuple[str, ...] = monitors.GIMBAL.channel_names
#: The residual vector r of eq. (3.12), in this order (the rows of one signature block).
RESIDUAL_CHANNELS: tuple[str, ...] = tuple(
    c for m in monitors.RESIDUAL_MONITORS for c in m.channel_names)

UNITS: dict[str, str] = {
    'delta_v_margin': 'ft/s', 'delta_v_margin_sigma': 'ft/s', 'cutoff_time': 's',
    'cutoff_time_sigma': 's', 'perigee': 'nmi', 'apogee': 'nmi', 'time_short': 's',
    'downrange_angle': 'rad', 'altitude': 'ft', 'velocity': 'ft/s',
    'flight_path_angle': 'rad', 'gimbal_angle': 'rad', 'engine_rate': 'rad/s',
    'body_rate': 'rad/s', 'pitch': 'rad',
    'actuator_position': 'rad', 'servo_command': 'rad', 'thrust': 'lbf',
    **{c.name: c.unit for m in monitors.RESIDUAL_MONITORS for c in m.residual_channels},
}

#: Paper scale of each residual channel (Fig. 3 full scale), used to judge "small".
RESIDUAL_SCALE: dict[str, float] = {
    c.name: c.scale for m in monitors.RESIDUAL_MONITORS for c in m.residual_channels}

#: Input channels whose sensor offset (bias) a monitor differentiates its residual by on
#: the flight's own data (residual unit per channel unit): the central estimator
#: marginalises these sensors' biases with them (their effect depends on the trajectory).
SENSED_OFFSETS: tuple[str, ...] = tuple(dict.fromkeys(
    o for m in monitors.RESIDUAL_MONITORS for o in m.offsets))

#: /gnc/signature: the signature, the curvature (the flight dynamics are not linear in the
#: faults), the offset sensitivities and the step d (SIGNATURE_STEP).
GNC_SIGNATURE_CHANNELS = monitors.GNC.signature_channels
GIMBAL_SIGNATURE_CHANNELS = monitors.GIMBAL.signature_channels


def encode_curved_signature(signature, curvature, offsets, step_pct: float) -> list[float]:
    """The values of a curved signature message (monitors.Monitor.curved): signature
    (channels x signed faults), curvature (channels x faults x faults, symmetric), offset
    sensitivities (channels x offsets), step (percent)."""
    n = len(signature[0])
    upper = [(i, j) for i in range(n) for j in range(i, n)]
    return ([float(v) for row in signature for v in row]
            + [float(h[i][j]) for h in curvature for i, j in upper]
            + [float(v) for row in offsets for v in row] + [float(step_pct)])


#: /ivhm/fault_update: the facts of one estimate update besides the estimate and sigma, as
#: named values. Times in s (vehicle time); ``observable/FAULT`` 1 or 0; ``held_from/FAULT``
#: the window end (s) a not-observable fault's estimate is carried forward from, or
#: NOT_HELD when it is this window's; ``alert/FAULT`` the index of the level in
#: ALERT_LEVELS (the diagnostic_msgs levels OK 0, WARN 1, ERROR 2); condition numbers of the
#: whitened, prior-scaled signature matrix and of the raw one; ``fit_ratio`` the accepted
#: window model's fit residual chi^2 / dof (about 1 when it explains the window);
#: ``crlb/FAULT`` the window's Cramer-Rao bound (percent); ``alert/unmodeled_anomaly`` the
#: level of the anomaly alert, ``anomaly_since`` the update time (s) of the flight's first
#: anomaly alarm (NOT_HELD: none) and ``unexplained/CHANNEL`` 1 for a residual channel the
#: alert names as not explained, else 0. The change model: ``kind`` the index in
#: UPDATE_KINDS; ``change_shape`` 0 for no change, else 1 + the index in CHANGE_SHAPES;
#: ``changed/FAULT`` 1 for a fault whose change is fitted; ``onset`` and ``onset_sigma``
#: the change's tau and its sigma (s; NO_CHANGE without one); ``isolation/FAULT`` the rank
#: (1 = first) of the fault in the ambiguity group an alarm names, 0 outside it;
#: ``noise_ratio`` the measured noise level over the stated one; ``seen_until/FAULT`` the
#: latest onset (s) a change of the fault's detected size would have shown by, NOT_HELD
#: where not observable.
ALERT_LEVELS: tuple[str, ...] = ('OK', 'WARN', 'ERROR')
NOT_HELD = -1.0
NO_CHANGE = -1.0
#: 'scheduled': the receding-horizon updates; 'alarm': a change accepted between them.
UPDATE_KINDS: tuple[str, ...] = ('scheduled', 'alarm')
#: The time shapes of a fault change the central estimator fits (docs/estimator.md).
CHANGE_SHAPES: tuple[str, ...] = ('step', 'ramp', 'ramp_end', 'ramp_between')
FAULT_UPDATE_CHANNELS: tuple[str, ...] = (
    ('window_start', 'window_end', 'n_samples', 'condition_number', 'condition_number_raw',
     'fit_ratio')
    + tuple(f'observable/{f}' for f in FAULTS)
    + tuple(f'held_from/{f}' for f in FAULTS)
    + tuple(f'alert/{f}' for f in ALERTS)
    + tuple(f'crlb/{f}' for f in FAULTS)
    + ('anomaly_since',)
    + tuple(f'unexplained/{c}' for c in RESIDUAL_CHANNELS)
    + ('kind', 'change_shape', 'onset', 'onset_sigma', 'noise_ratio')
    + tuple(f'changed/{f}' for f in FAULTS)
    + tuple(f'isolation/{f}' for f in FAULTS)
    + tuple(f'seen_until/{f}' for f in FAULTS))


def encode_fault_update(window: tuple[float, float], n_samples: int, condition_number: float,
                        condition_number_raw: float, fit_ratio: float,
                        observable: Mapping[str, bool],
                        held_from: Mapping[str, float | None],
                        alerts: Mapping[str, str], crlb: Mapping[str, float],
                        unexplained: Sequence[str] = (),
                        anomaly_since: float | None = None, *,
                        kind: str = 'scheduled', changed: Sequence[str] = (),
                        change_shape: str = '', onset_s: float | None = None,
                        onset_sigma_s: float | None = None, isolation: Sequence[str] = (),
                        noise_ratio: float = 1.0,
                        seen_until: Mapping[str, float | None] | None = None) -> list[float]:
    """The values of FAULT_UPDATE_CHANNELS for one update (``alerts``: per ALERTS; the
    anomaly OK when absent; onset None or NaN: no change; seen_until None: not seen)."""
    def held(f: str) -> float:
        value = held_from.get(f)
        return NOT_HELD if value is None else value

    def seen(f: str) -> float:
        value = (seen_until or {}).get(f)
        return NOT_HELD if value is None else value

    def onset(value: float | None) -> float:
        return NO_CHANGE if value is None or math.isnan(value) else value
    return ([window[0], window[1], float(n_samples), condition_number, condition_number_raw,
             fit_ratio]
            + [1.0 if observable[f] else 0.0 for f in FAULTS]
            + [held(f) for f in FAULTS]
            + [float(ALERT_LEVELS.index(alerts.get(f, 'OK'))) for f in ALERTS]
            + [crlb[f] for f in FAULTS]
            + [NOT_HELD if anomaly_since is None else anomaly_since]
            + [1.0 if c in unexplained else 0.0 for c in RESIDUAL_CHANNELS]
            + [float(UPDATE_KINDS.index(kind)),
               float(CHANGE_SHAPES.index(change_shape) + 1) if changed else 0.0,
               onset(onset_s), onset(onset_sigma_s), noise_ratio]
            + [1.0 if f in changed else 0.0 for f in FAULTS]
            + [float(list(isolation).index(f) + 1) if f in isolation else 0.0 for f in FAULTS]
            + [seen(f) for f in FAULTS])


def decode_fault_update(values: Mapping[str, float]) -> dict:
    """The fields of one summary.json update that /ivhm/fault_update carries: window,
    n_samples, condition numbers, fit ratio, observable, held_from (None when not held),
    alerts (per ALERTS), crlb (the window's Cramer-Rao bound per fault, percent), unexplained
    (the residual channels the anomaly alert names), anomaly_since (s, None: no anomaly so
    far), kind, change (hypothesis 'none' / a fault / 'several', the faults, shape, onset_s
    and onset_sigma_s, None without a change), isolation (the ambiguity group, best first),
    noise_ratio, seen_until (per fault, None: not observable). A recording from before the
    anomaly alert or the change model reads as OK with none named, scheduled, with no
    change, seen until None."""
    changed = [f for f in FAULTS if values.get(f'changed/{f}', 0.0) != 0.0]
    shape = int(values.get('change_shape', 0.0))
    hypothesis = 'none' if not changed else changed[0] if len(changed) == 1 else 'several'
    return {
        'window': [values['window_start'], values['window_end']],
        'n_samples': int(values['n_samples']),
        'condition_number': values['condition_number'],
        'condition_number_raw': values['condition_number_raw'],
        'fit_ratio': values['fit_ratio'],
        'observable': {f: values[f'observable/{f}'] != 0.0 for f in FAULTS},
        'held_from': {f: None if values[f'held_from/{f}'] < 0.0 else values[f'held_from/{f}']
                      for f in FAULTS},
        'alerts': {f: ALERT_LEVELS[int(values.get(f'alert/{f}', 0.0))] for f in ALERTS},
        'crlb': {f: values[f'crlb/{f}'] for f in FAULTS},
        'unexplained': [c for c in RESIDUAL_CHANNELS if values.get(f'unexplained/{c}', 0.0)],
        'anomaly_since': (None if values.get('anomaly_since', NOT_HELD) < 0.0
                          else values['anomaly_since']),
        'kind': UPDATE_KINDS[int(values.get('kind', 0.0))],
        'change': {'hypothesis': hypothesis, 'faults': changed,
                   'shape': CHANGE_SHAPES[shape - 1] if shape else None,
                   'onset_s': values['onset'] if changed else None,
                   'onset_sigma_s': values['onset_sigma'] if changed else None},
        'isolation': sorted((f for f in FAULTS if values.get(f'isolation/{f}', 0.0) > 0.0),
                            key=lambda f: values[f'isolation/{f}']),
        'noise_ratio': values.get('noise_ratio', 1.0),
        'seen_until': {f: None if values.get(f'seen_until/{f}', NOT_HELD) < 0.0
                       else values[f'seen_until/{f}'] for f in FAULTS},
    }


#: /ivhm/prognosis: per estimate update, the rest of the ascent flown ahead under the
#: estimated faults (ascent_prognosis). ``cutoff_time`` (s): engine cut-off on the target
#: energy, or the time the propellant runs out first; ``delta_v_margin`` (ft/s): the ideal
#: delta-v of the propellant left at cut-off (> 0) or the speed missing for the target
#: energy at depletion (< 0); ``*_sigma`` their 1-sigma; ``perigee``, ``apogee`` (nmi) of
#: the orbit at the end; ``p_orbit`` the probability of reaching the target orbit;
#: ``advisory`` the index in ADVISORIES; ``consistent`` 1 when the update's window fit its
#: data (a window across a fault onset does not), else 0; ``time_short`` (s) the burn
#: time the missing speed is worth (0 with a margin); ``cpu`` the CPU seconds the
#: prediction took.
ADVISORIES: tuple[str, ...] = ('NOMINAL', 'MARGIN LOW', 'ORBIT NOT REACHABLE')
NOMINAL_ADVISORY, MARGIN_LOW, ORBIT_NOT_REACHABLE = ADVISORIES
PROGNOSIS_FIELDS: dict[str, str] = {
    'cutoff_time': 'cutoff_time_s', 'cutoff_time_sigma': 'cutoff_time_sigma_s',
    'delta_v_margin': 'delta_v_margin_ft_s', 'delta_v_margin_sigma': 'delta_v_margin_sigma_ft_s',
    'perigee': 'perigee_nmi', 'apogee': 'apogee_nmi', 'p_orbit': 'p_orbit',
    'advisory': 'advisory', 'consistent': 'consistent', 'time_short': 'time_short_s',
    'cpu': 'cpu_s'}
PROGNOSIS_CHANNELS: tuple[str, ...] = tuple(PROGNOSIS_FIELDS)


def encode_prognosis(record: Mapping[str, object]) -> list[float]:
    """The values of PROGNOSIS_CHANNELS from a summary.json ``prognosis`` entry."""
    return [float(ADVISORIES.index(record[key]) if channel == 'advisory' else record[key])
            for channel, key in PROGNOSIS_FIELDS.items()]


def decode_prognosis(t_s: float, values: Mapping[str, float]) -> dict:
    """A summary.json ``prognosis`` entry (without its message) from a /ivhm/prognosis
    sample stamped ``t_s``."""
    record: dict[str, object] = {'t': t_s}
    for channel, key in PROGNOSIS_FIELDS.items():
        value = values[channel]
        if channel == 'advisory':
            record[key] = ADVISORIES[int(value)]
        elif channel == 'consistent':
            record[key] = value != 0.0
        else:
            record[key] = value
    return record


# ----------------------------------------------------------------------------- topics
@dataclass(frozen=True)
class Topic:
    """A contract topic: name, ROS type ('pkg/msg/Type'), channel names, QoS class."""

    name: str
    type: str
    channels: tuple[str, ...] = ()
    qos: str = 'bus'   # 'bus' (RELIABLE, VOLATILE, deep) or 'latched' (TRANSIENT_LOCAL)


JOINT_STATE = 'sensor_msgs/msg/JointState'
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock')
VEHICLE_STATE = Topic('/vehicle/state', JOINT_STATE, STATE_CHANNELS)
VEHICLE_ACCEL = Topic('/vehicle/accel', JOINT_STATE, ACCEL_CHANNELS)
GIMBAL_SERVO = Topic('/gimbal/servo', JOINT_STATE, SERVO_CHANNELS)


@dataclass(frozen=True)
class MonitorTopics:
    """The topics of one health monitor (monitors.Monitor): what it reads, its residual
    and signature (None without residuals) and its other outputs."""

    monitor: monitors.Monitor
    inputs: tuple[Topic, ...]
    residual: Topic | None
    signature: Topic | None
    outputs: tuple[Topic, ...]

    @property
    def published(self) -> tuple[Topic, ...]:
        return self.outputs + tuple(t for t in (self.residual, self.signature) if t)


def _monitor_topics() -> tuple[MonitorTopics, ...]:
    """Each monitor's topics, its inputs looked up among the vehicle bus's and the outputs
    of the monitors before it."""
    known = {'VEHICLE_STATE': VEHICLE_STATE, 'VEHICLE_ACCEL': VEHICLE_ACCEL,
             'GIMBAL_SERVO': GIMBAL_SERVO}
    result = []
    for m in monitors.MONITORS:
        outputs = tuple(Topic(name, JOINT_STATE, channels) for name, channels in m.outputs)
        # An output is an input of later monitors by its constant's name: /a/b -> A_B.
        known.update({t.name.strip('/').replace('/', '_').upper(): t for t in outputs})
        missing = [i for i in m.inputs if i not in known]
        if missing:
            raise monitors.MonitorRecordError(
                f'monitor {m.name}: input {missing[0]!r} is no topic before it')
        result.append(MonitorTopics(
            m, tuple(known[i] for i in m.inputs),
            Topic(m.residual_topic, JOINT_STATE, m.channel_names) if m.residual_topic else None,
            (Topic(m.signature_topic, JOINT_STATE, m.signature_channels)
             if m.residual_topic else None), outputs))
    return tuple(result)


#: Per health monitor (monitors.MONITORS order): its topics.
MONITOR_TOPICS: tuple[MonitorTopics, ...] = monitors.checked(_monitor_topics)
_BY_NAME = {t.monitor.name: t for t in MONITOR_TOPICS}
PROPULSION_THRUST = _BY_NAME[monitors.PROPULSION.name].outputs[0]
GNC_RESIDUAL = _BY_NAME[monitors.GNC.name].residual
GNC_SIGNATURE = _BY_NAME[monitors.GNC.name].signature
GIMBAL_RESIDUAL = _BY_NAME[monitors.GIMBAL.name].residual
GIMBAL_SIGNATURE = _BY_NAME[monitors.GIMBAL.name].signature
#: The monitors the central node reads: their residual and signature topics.
RESIDUAL_MONITOR_TOPICS: tuple[MonitorTopics, ...] = tuple(
    t for t in MONITOR_TOPICS if t.residual is not None)
FAULT_ESTIMATE = Topic('/ivhm/fault_estimate', JOINT_STATE, FAULTS, qos='latched')
FAULT_SIGMA = Topic('/ivhm/fault_sigma', JOINT_STATE, FAULTS, qos='latched')
FAULT_UPDATE = Topic('/ivhm/fault_update', JOINT_STATE, FAULT_UPDATE_CHANNELS, qos='latched')
PROGNOSIS = Topic('/ivhm/prognosis', JOINT_STATE, PROGNOSIS_CHANNELS, qos='latched')
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')

#: The topics the simulator (or a replayed bag) provides: the vehicle bus proper.
BUS_TOPICS: tuple[Topic, ...] = (CLOCK, VEHICLE_STATE, VEHICLE_ACCEL, GIMBAL_SERVO)
#: Everything of the contract, in the order of its table (what the recorder records).
ALL_TOPICS: tuple[Topic, ...] = (
    CLOCK, VEHICLE_STATE, VEHICLE_ACCEL, GIMBAL_SERVO,
    *(t for m in MONITOR_TOPICS for t in m.published),
    FAULT_ESTIMATE, FAULT_SIGMA, FAULT_UPDATE, PROGNOSIS, DIAGNOSTICS,
)

#: The data path: which node (NODE_NAMES key) consumes which topic, besides the recorder,
#: which records every topic. A replayed flight has the same consumers.
CONSUMERS: dict[str, tuple[str, ...]] = {
    **{topic.name: tuple(m.monitor.name for m in MONITOR_TOPICS if topic in m.inputs)
       + (('ascent_prognosis',) if topic is VEHICLE_STATE else ())
       for topic in (VEHICLE_STATE, VEHICLE_ACCEL, GIMBAL_SERVO)},
    **{topic.name: tuple(m.monitor.name for m in MONITOR_TOPICS if topic in m.inputs)
       for t in MONITOR_TOPICS for topic in t.outputs},
    **{topic.name: ('central_ivhm',)
       for t in RESIDUAL_MONITOR_TOPICS for topic in (t.residual, t.signature)},
    FAULT_ESTIMATE.name: ('ascent_prognosis',),
    FAULT_SIGMA.name: ('ascent_prognosis',),
    FAULT_UPDATE.name: ('ascent_prognosis',),
}
#: Who publishes the derived topics (the bus topics come from the simulator or a replay).
PRODUCERS: dict[str, str] = {
    **{topic.name: t.monitor.name for t in MONITOR_TOPICS for topic in t.published},
    FAULT_ESTIMATE.name: 'central_ivhm', FAULT_SIGMA.name: 'central_ivhm',
    FAULT_UPDATE.name: 'central_ivhm',
    PROGNOSIS.name: 'ascent_prognosis',
}

#: History depth of bus, residual and signature topics: more than a whole flight
#: (3,700 samples), so that a slow subscriber can never have a sample overwritten.
BUS_QOS_DEPTH = 10000
#: History depth of the latched estimate topics (contract: >= 100).
LATCHED_QOS_DEPTH = 100

#: Stable node names (also usable as SROS2 enclave names).
NODE_NAMES: dict[str, str] = {
    'ascent_sim': 'ascent_sim',
    **{m.name: m.name for m in monitors.MONITORS},
    'central_ivhm': 'central_ivhm',
    'ascent_prognosis': 'ascent_prognosis',
    'recorder': 'ivhm_recorder',
    'replay': 'ivhm_replay',
    'live_view': 'ivhm_live_view',
}
