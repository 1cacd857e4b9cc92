"""The bus contract module against the contract's topic table (CONTRACT.md, "Topics"):
every topic's name, ROS type, channels with their units and QoS; its own rules (unique
names); and the per-update facts of /ivhm/fault_update and of a curved signature
surviving their trip through named values."""
from __future__ import annotations

import ast
import importlib
import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from helpers import ROOT
from ivhm_common import bus, monitors
from ivhm_common.bus_msgs import qos_for

JOINT_STATE = 'sensor_msgs/msg/JointState'
CONTRACT_FAULTS = ('thrust_loss', 'drag_increase', 'gimbal_sluggishness', 'pitch_sensor_gain')
ACCEL = {'velocity_rate': 'ft/s^2', 'flight_path_angle_rate': 'rad/s', 'body_accel': 'rad/s^2'}
#: The contract's table, written out here as the independent expectation: topic -> (type,
#: QoS class or None where the contract names none, channels with their units (None: the
#: unit is a ratio the table gives in words), whether the channels listed are all of them).
CONTRACT = {
    '/clock': ('rosgraph_msgs/msg/Clock', None, {}, True),
    '/vehicle/state': (JOINT_STATE, 'bus', {
        'downrange_angle': 'rad', 'altitude': 'ft', 'velocity': 'ft/s',
        'flight_path_angle': 'rad', 'gimbal_angle': 'rad', 'engine_rate': 'rad/s',
        'body_rate': 'rad/s', 'pitch': 'rad'}, True),
    '/vehicle/accel': (JOINT_STATE, 'bus', ACCEL, True),
    '/gimbal/servo': (JOINT_STATE, 'bus', {'actuator_position': 'rad', 'servo_command': 'rad'},
                      True),
    '/propulsion/thrust': (JOINT_STATE, 'bus', {'thrust': 'lbf', 'thrust/thrust_loss': None},
                           True),
    '/gnc/residual': (JOINT_STATE, 'bus', ACCEL, True),   # r = A - F_A: the units of A
    # The 3 x 4 signature, channel-major; the curvature and offsets follow it.
    '/gnc/signature': (JOINT_STATE, 'bus', {f'{c}/{f}': None for c in ACCEL
                                            for f in CONTRACT_FAULTS}, False),
    '/gimbal/residual': (JOINT_STATE, 'bus', {'servo_rate': 'rad/s'}, True),
    '/gimbal/signature': (JOINT_STATE, 'bus', {f'servo_rate/{f}': None for f in CONTRACT_FAULTS},
                          True),
    '/ivhm/fault_estimate': (JOINT_STATE, 'latched', dict.fromkeys(CONTRACT_FAULTS), True),
    '/ivhm/fault_sigma': (JOINT_STATE, 'latched', dict.fromkeys(CONTRACT_FAULTS), True),
    '/ivhm/fault_update': (JOINT_STATE, 'latched', {}, False),
    '/ivhm/prognosis': (JOINT_STATE, 'latched', {}, False),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', None, {}, True),
}
#: A whole flight of bus samples (370 s at 10 Hz): "deep enough that nothing is lost".
FLIGHT_SAMPLES = 3700
TOPICS = {t.name: t for t in bus.ALL_TOPICS}


def test_the_bus_module_has_exactly_the_contracts_topics():
    assert set(TOPICS) == set(CONTRACT), set(TOPICS) ^ set(CONTRACT)
    assert bus.FAULTS == CONTRACT_FAULTS


@pytest.mark.parametrize('name', sorted(set(CONTRACT) & set(TOPICS)))
def test_topic_type_channels_and_units_are_the_contracts(name):
    ros_type, _, units, complete = CONTRACT[name]
    topic = TOPICS[name]
    assert topic.type == ros_type
    package, _, message = ros_type.split('/')
    assert hasattr(importlib.import_module(f'{package}.msg'), message)   # a real ROS type
    channels = topic.channels if complete else topic.channels[:len(units)]
    assert channels == tuple(units)
    for channel, unit in units.items():
        if unit is not None:
            assert bus.UNITS[channel] == unit, channel


@pytest.mark.parametrize('name', sorted(n for n in set(CONTRACT) & set(TOPICS)
                                        if CONTRACT[n][1] is not None))
def test_topic_qos_is_the_contracts(name):
    qos = qos_for(TOPICS[name])
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.history == HistoryPolicy.KEEP_LAST
    if CONTRACT[name][1] == 'latched':
        assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert qos.depth >= 100
    else:
        assert qos.durability == DurabilityPolicy.VOLATILE
        assert qos.depth >= FLIGHT_SAMPLES


def test_fault_update_carries_what_the_contract_lists():
    # "per update: window start/end, observable, held_from, alerts, condition numbers"
    required = {'window_start', 'window_end', 'condition_number',
                *(f'{what}/{f}' for what in ('observable', 'held_from', 'alert')
                  for f in CONTRACT_FAULTS)}
    assert required <= set(bus.FAULT_UPDATE.channels), required - set(bus.FAULT_UPDATE.channels)


def _docstrings(tree: ast.AST) -> set[int]:
    return {id(node.body[0].value) for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and node.body and isinstance(node.body[0], ast.Expr)
            and isinstance(node.body[0].value, ast.Constant)}


def test_every_topic_name_is_spelled_once():
    names = [t.name for t in bus.ALL_TOPICS]
    assert len(names) == len(set(names))
    # ... and only in the bus module or, a monitor's topics, in its record: no other source
    # of the workspace or scripts/ holds a string literal with a contract topic's name
    # (docstrings aside), and the two owners spell each name once between them.
    owners = {Path(bus.__file__).resolve(), Path(monitors.__file__).resolve()}
    spelled, owned = [], []
    sources = [*(ROOT / 'ros_ws' / 'src').rglob('*.py'), *(ROOT / 'scripts').rglob('*.py')]
    for path in sources:
        tree = ast.parse(path.read_text(), str(path))
        docstrings = _docstrings(tree)
        found = [(str(path.relative_to(ROOT)), node.lineno, name) for node in ast.walk(tree)
                 if isinstance(node, ast.Constant) and isinstance(node.value, str)
                 and id(node) not in docstrings for name in names if name in node.value]
        (owned if path.resolve() in owners else spelled).extend(found)
    assert len(sources) > 50 and not spelled, spelled
    assert sorted(name for *_, name in owned) == sorted(names), owned


def test_every_channel_of_a_topic_is_unique():
    for topic in bus.ALL_TOPICS:
        assert len(topic.channels) == len(set(topic.channels)), topic.name


def test_the_outputs_of_a_health_node_share_their_consumers():
    # The launcher waits for one subscriber count per producer before it feeds it.
    consumers: dict[str, set[tuple[str, ...]]] = {}
    for topic, producer in bus.PRODUCERS.items():
        if topic in bus.CONSUMERS:
            consumers.setdefault(producer, set()).add(bus.CONSUMERS[topic])
    assert consumers and all(len(c) == 1 for c in consumers.values())


@pytest.mark.parametrize('held_from, observable', [
    (dict.fromkeys(bus.FAULTS), dict.fromkeys(bus.FAULTS, True)),
    ({'drag_increase': 185.0}, {**dict.fromkeys(bus.FAULTS, True), 'drag_increase': False}),
    ({'thrust_loss': 0.0}, {**dict.fromkeys(bus.FAULTS, True), 'thrust_loss': False}),
])
def test_fault_update_round_trip(held_from, observable):
    alerts = dict(zip(bus.ALERTS, ('OK', 'WARN', 'ERROR', 'OK', 'WARN')))
    crlb = dict(zip(bus.FAULTS, (1e-3, 0.05, 1.8, 4e-3)))
    seen_until = {f: 170.25 if observable[f] else None for f in bus.FAULTS}
    values = bus.encode_fault_update((150.1, 175.0), 250, 4.4e2, 1.0e6, 0.93, observable,
                                     held_from, alerts, crlb, ('body_accel',),
                                     seen_until=seen_until)
    assert len(values) == len(bus.FAULT_UPDATE_CHANNELS)
    facts = bus.decode_fault_update(dict(zip(bus.FAULT_UPDATE_CHANNELS, values)))
    assert facts == {
        'window': [150.1, 175.0], 'n_samples': 250, 'condition_number': 4.4e2,
        'condition_number_raw': 1.0e6, 'fit_ratio': 0.93, 'observable': observable,
        'held_from': {f: held_from.get(f) for f in bus.FAULTS}, 'alerts': alerts,
        'crlb': crlb, 'unexplained': ['body_accel'], 'anomaly_since': None, 'kind': 'scheduled',
        'change': {'hypothesis': 'none', 'faults': [], 'shape': None, 'onset_s': None,
                   'onset_sigma_s': None},
        'isolation': [], 'noise_ratio': 1.0, 'seen_until': seen_until}


@pytest.mark.parametrize('changed, isolation, hypothesis', [
    (('drag_increase',), ('drag_increase', 'thrust_loss'), 'drag_increase'),
    (tuple(bus.FAULTS), (), 'several'),
])
def test_fault_update_round_trip_of_a_change(changed, isolation, hypothesis):
    values = bus.encode_fault_update(
        (150.1, 175.0), 250, 4.4e2, 1.0e6, 0.93, dict.fromkeys(bus.FAULTS, True),
        {}, dict.fromkeys(bus.FAULTS, 'OK'), dict.fromkeys(bus.FAULTS, 1.0), kind='alarm',
        changed=changed, change_shape='ramp', onset_s=160.25, onset_sigma_s=0.3,
        isolation=isolation, noise_ratio=1.7)
    assert all(math.isfinite(v) for v in values)
    facts = bus.decode_fault_update(dict(zip(bus.FAULT_UPDATE_CHANNELS, values)))
    assert facts['kind'] == 'alarm' and facts['noise_ratio'] == 1.7
    assert facts['change'] == {'hypothesis': hypothesis, 'faults': list(changed),
                               'shape': 'ramp', 'onset_s': 160.25, 'onset_sigma_s': 0.3}
    assert facts['isolation'] == list(isolation)



def test_curved_signature_round_trip_by_name():
    n, channels = len(bus.FAULTS), len(bus.GNC_RESIDUAL_CHANNELS)
    rng = np.random.default_rng(3)
    signature = rng.normal(size=(channels, n))
    half = rng.normal(size=(channels, n, n))
    curvature = half + np.transpose(half, (0, 2, 1))
    offsets = rng.normal(size=(channels, len(bus.SENSED_OFFSETS)))
    values = bus.encode_curved_signature(signature, curvature, offsets, 1.0)
    assert len(values) == len(bus.GNC_SIGNATURE_CHANNELS)
    named = dict(zip(bus.GNC_SIGNATURE_CHANNELS, values))
    assert named['body_accel/thrust_loss'] == signature[2, 0]
    assert named['velocity_rate/drag_increase/pitch_sensor_gain'] == curvature[0, 1, 3]
    assert named['flight_path_angle_rate/offset/pitch'] == offsets[1, 0]
    assert named[bus.SIGNATURE_STEP] == 1.0
    residual = rng.normal(size=channels)
    back = monitors.decode_signature(monitors.GNC, residual, values)
    np.testing.assert_array_equal(back.residual, residual)
    np.testing.assert_array_equal(back.signature, signature)
    np.testing.assert_array_equal(back.curvature, curvature)
    np.testing.assert_array_equal(back.offsets, offsets)
    assert back.step_pct == 1.0
