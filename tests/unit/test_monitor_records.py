"""The monitor records (ivhm_common.monitors) and what derives from them: a signature
message's layout decoded sample by sample and over a whole flight alike, the central
estimator's inputs assembled from monitors that sign different faults, and a plug-in
record read from its JSON file."""
from __future__ import annotations

import json

import numpy as np
import pytest

from central_ivhm.inputs import assemble
from ivhm_common import bus, monitors

NEW = monitors.Fault('new_fault', 'NEW FAULT', 'new', 5.0, 1.0, 2.0)
#: A linear monitor of two channels that signs the drag increase and a fault of its own.
LINEAR = monitors.Monitor(
    'linear_hm', 'linear_hm', 'linear_hm.node', ('VEHICLE_STATE',), '/linear/residual',
    '/linear/signature', (monitors.Channel('a', 'rad/s', 1.0, 0.0),
                          monitors.Channel('b', 'rad/s', 1.0, 0.0, white_sigma=1e-5)),
    (monitors.DRAG_INCREASE, NEW))
FAULTS = (*bus.FAULTS, NEW.name)


def test_a_curved_layout_decodes_alike_per_sample_and_per_flight():
    rng = np.random.default_rng(5)
    n, c, k = 7, len(monitors.GNC.residual_channels), len(monitors.GNC.signs)
    half = rng.normal(size=(n, c, k, k))
    samples = (rng.normal(size=(n, c, k)), half + np.swapaxes(half, 2, 3),
               rng.normal(size=(n, c, 1)))
    values = np.array([bus.encode_curved_signature(s, h, o, 0.5) for s, h, o in zip(*samples)])
    residual = rng.normal(size=(n, c))
    flight = monitors.decode_signature(monitors.GNC, residual, values)
    for j in range(n):
        one = monitors.decode_signature(monitors.GNC, residual[j], values[j])
        for got, whole, expected in zip((one.signature, one.curvature, one.offsets),
                                        (flight.signature, flight.curvature, flight.offsets),
                                        samples):
            np.testing.assert_array_equal(got, expected[j])
            np.testing.assert_array_equal(whole[j], expected[j])
        assert one.step_pct == flight.step_pct[j] == 0.5


def test_the_inputs_put_each_monitors_rows_in_its_faults_columns(monkeypatch):
    monkeypatch.setattr(bus, 'FAULTS', FAULTS)
    monkeypatch.setattr(bus, 'RESIDUAL_CHANNELS', (*bus.GNC_RESIDUAL_CHANNELS, 'a', 'b'))
    rng = np.random.default_rng(2)
    gnc = monitors.Samples(rng.normal(size=3), rng.normal(size=(3, 4)),
                           rng.normal(size=(3, 4, 4)), rng.normal(size=(3, 1)), np.float64(1.0))
    linear = monitors.Samples(rng.normal(size=2), rng.normal(size=(2, 2)))
    x = assemble([gnc, linear], [monitors.GNC, LINEAR])
    np.testing.assert_array_equal(x.residual, np.concatenate([gnc.residual, linear.residual]))
    expected = np.zeros((5, 5))
    expected[:3, :4] = gnc.signature
    expected[3:, 1] = linear.signature[:, 0]   # drag_increase
    expected[3:, 4] = linear.signature[:, 1]   # its own fault, last in the fault vector
    np.testing.assert_array_equal(x.signature, expected)
    curvature = np.zeros((5, 5, 5))
    curvature[:3, :4, :4] = gnc.curvature
    np.testing.assert_array_equal(x.curvature, curvature)
    np.testing.assert_array_equal(x.offsets, np.vstack([gnc.offsets, np.zeros((2, 1))]))
    assert x.step_pct == 1.0


def test_without_a_curved_monitor_there_is_no_curvature(monkeypatch):
    monkeypatch.setattr(bus, 'FAULTS', FAULTS)
    monkeypatch.setattr(bus, 'RESIDUAL_CHANNELS', ('a', 'b'))
    x = assemble([monitors.Samples(np.ones(2), np.ones((2, 2)))], [LINEAR])
    assert x.curvature is None and x.step_pct is None
    np.testing.assert_array_equal(x.signature, [[0, 1, 0, 0, 1], [0, 1, 0, 0, 1]])


def test_a_plug_in_record_reads_from_json(tmp_path):
    path = tmp_path / 'linear.json'
    path.write_text(json.dumps({
        'name': 'linear_hm', 'package': 'linear_hm', 'node': 'linear_hm.node',
        'inputs': ['VEHICLE_STATE'], 'residual_topic': '/linear/residual',
        'signature_topic': '/linear/signature',
        'residual_channels': [{'name': 'a', 'unit': 'rad/s', 'scale': 1.0,
                               'model_error_fraction': 0.0},
                              {'name': 'b', 'unit': 'rad/s', 'scale': 1.0,
                               'model_error_fraction': 0.0, 'white_sigma': 1e-5}],
        'signs': ['drag_increase', {'name': 'new_fault', 'label': 'NEW FAULT', 'short': 'new',
                                    'prior_sigma_pct': 5.0, 'warn_pct': 1.0,
                                    'error_pct': 2.0}]}))
    assert monitors._from_json(str(path)) == LINEAR
    assert LINEAR.signature_channels == ('a/drag_increase', 'a/new_fault', 'b/drag_increase',
                                         'b/new_fault')


def test_the_shipped_records_sign_the_paper_faults_in_the_contract_order():
    assert bus.FAULTS == bus.VEHICLE_FAULTS == (
        'thrust_loss', 'drag_increase', 'gimbal_sluggishness', 'pitch_sensor_gain')
    assert [m.name for m in monitors.RESIDUAL_MONITORS] == ['gnc_hm', 'gimbal_hm']
