"""The bus contract's own rules: unique names, and the per-update facts of
/ivhm/fault_update and of a curved signature surviving their trip through named values."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ivhm_common import bus


def test_every_topic_name_is_spelled_once():
    names = [t.name for t in bus.ALL_TOPICS]
    assert len(names) == len(set(names))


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
    values = bus.encode_fault_update((150.1, 175.0), 250, 4.4e2, 1.0e6, 0.93, observable,
                                     held_from, alerts, crlb, ('body_accel',))
    assert len(values) == len(bus.FAULT_UPDATE_CHANNELS)
    facts = bus.decode_fault_update(dict(zip(bus.FAULT_UPDATE_CHANNELS, values)))
    assert facts == {
        'window': [150.1, 175.0], 'n_samples': 250, 'condition_number': 4.4e2,
        'condition_number_raw': 1.0e6, 'fit_ratio': 0.93, 'observable': observable,
        'held_from': {f: held_from.get(f) for f in bus.FAULTS}, 'alerts': alerts,
        'crlb': crlb, 'unexplained': ['body_accel'], 'anomaly_since': None, 'kind': 'scheduled',
        'change': {'hypothesis': 'none', 'faults': [], 'shape': None, 'onset_s': None,
                   'onset_sigma_s': None},
        'isolation': [], 'noise_ratio': 1.0}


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
    back = bus.decode_curved_signature(values, channels)
    np.testing.assert_array_equal(back[0], signature)
    np.testing.assert_array_equal(back[1], curvature)
    np.testing.assert_array_equal(back[2], offsets)
    assert back[3] == 1.0
