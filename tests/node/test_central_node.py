"""The central node as a real process: synthetic residuals and signatures of a known fault
(Y = -S f_true) in; fault estimates, sigmas, late joining, /diagnostics and STALE out."""
from types import SimpleNamespace

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ivhm_common import bus
from ivhm_common.bus_msgs import joint_state, qos_for, stamp_to_time, time_to_ns
from helpers import RosSession
from ivhm_cli.flight import processes


NODE = bus.NODE_NAMES['central_ivhm']
INPUTS = (bus.GNC_RESIDUAL, bus.GNC_SIGNATURE, bus.GIMBAL_RESIDUAL, bus.GIMBAL_SIGNATURE)
F_TRUE = np.array([1.0, 4.0, 25.0, 0.5])   # the paper scenario, percent
F_PRIOR = np.array([20.0, 3.16, 10.0, 0.71])
NOISE_FRACTION = 1e-6   # the noise floor of V, far below the model-error floor
#: Per channel, set as a node parameter: V gets the model-error floor N (eps rms_c)^2 of the
#: window's residuals (the estimate stays f_true to ~1e-7: the data are exactly -S f).
MODEL_ERROR = [5e-4, 1e-2, 5e-3, 1e-5]   # half the default: the parameter is applied
N_SAMPLES = 60          # 0.1 .. 6.0 s; window 20 samples, an update every 1 s: 2, 3, .. 6 s
UPDATE_TIMES = [2.0, 3.0, 4.0, 5.0, 6.0]
#: STALE: an input's last sample more than STALE_TIMEOUT_S of vehicle time behind the
#: newest input AND nothing on it for STALE_WALL_S of wall time. Both set here, not left to
#: the node's defaults: with the wall criterion off (any wall time at all since the input's
#: last sample), vehicle time alone decides, and the node reports STALE on the very sample
#: that takes it past the timeout, which the STALE test's bound on ``received`` checks.
STALE_TIMEOUT_S = 1.0
STALE_WALL_S = 0.0


def signature_block(k: int) -> np.ndarray:
    """Sample k's signature block s (4 x 4): random, rows at the channels' paper scales."""
    scale = np.array([bus.RESIDUAL_SCALE[c] for c in bus.RESIDUAL_CHANNELS])
    return np.random.default_rng(k).normal(size=(4, 4)) * scale[:, None]


@pytest.fixture(scope='module')
def domain():
    """A ROS domain no other test session holds, for the whole module."""
    with processes.allocate_domain() as lease:
        yield lease.domain_id


@pytest.fixture(scope='module')
def flight(domain, tmp_path_factory):
    """Runs the whole exchange with one central node and records what came back."""
    rec = SimpleNamespace(estimates=[], sigmas=[], updates=[], late=[], diagnostics=[])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        mp.setenv('RMW_IMPLEMENTATION', processes.RMW_IMPLEMENTATION)
        ros = RosSession(domain)
        try:
            proc = processes.start_node(
                'central_ivhm.central_node', domain_id=domain,
                log_dir=tmp_path_factory.mktemp('central_node'),
                params={'window_samples': 20, 'update_period_s': 1.0, 'use_sim_time': True,
                        'residual_noise_fraction': NOISE_FRACTION,
                        'model_error_fraction': MODEL_ERROR,
                        'stale_timeout_s': STALE_TIMEOUT_S, 'stale_wall_s': STALE_WALL_S})
            try:
                _exchange(ros, proc, rec)
            finally:
                rec.stopped_by = proc.stop()
        finally:
            ros.shutdown()
    rec.returncode, rec.output = proc.returncode, proc.log_tail()
    return rec


def _exchange(ros, proc, rec):
    node = ros.node('test_central_node')
    clock = node.create_publisher(Clock, bus.CLOCK.name, qos_for(bus.CLOCK))
    pubs = {t.name: node.create_publisher(JointState, t.name, qos_for(t)) for t in INPUTS}
    node.create_subscription(JointState, bus.FAULT_ESTIMATE.name, rec.estimates.append,
                             qos_for(bus.FAULT_ESTIMATE))
    node.create_subscription(JointState, bus.FAULT_SIGMA.name, rec.sigmas.append,
                             qos_for(bus.FAULT_SIGMA))
    node.create_subscription(JointState, bus.FAULT_UPDATE.name, rec.updates.append,
                             qos_for(bus.FAULT_UPDATE))
    node.create_subscription(DiagnosticArray, bus.DIAGNOSTICS.name, rec.diagnostics.append,
                             qos_for(bus.DIAGNOSTICS))
    ros.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values())
                   and clock.get_subscription_count()
                   and node.count_publishers(bus.DIAGNOSTICS.name), 'the central node',
                   watch=[proc])

    for k in range(1, N_SAMPLES + 1):
        t, s = k / 10, signature_block(k)
        r = -s @ F_TRUE
        clock.publish(Clock(clock=stamp_to_time(t)))
        pubs[bus.GNC_RESIDUAL.name].publish(joint_state(t, bus.GNC_RESIDUAL.channels, r[:3]))
        pubs[bus.GNC_SIGNATURE.name].publish(joint_state(
            t, bus.GNC_SIGNATURE.channels, bus.encode_curved_signature(
                s[:3], np.zeros((3, 4, 4)), np.zeros((3, len(bus.SENSED_OFFSETS))), 1.0)))
        pubs[bus.GIMBAL_RESIDUAL.name].publish(
            joint_state(t, bus.GIMBAL_RESIDUAL.channels, r[3:]))
        pubs[bus.GIMBAL_SIGNATURE.name].publish(
            joint_state(t, bus.GIMBAL_SIGNATURE.channels, s[3]))
        ros.executor.spin_once(timeout_sec=0)
    ros.spin_until(lambda: len(rec.estimates) == len(rec.sigmas) == len(rec.updates)
                   == len(UPDATE_TIMES),
                   'the updates', watch=[proc])

    late = node.create_subscription(JointState, bus.FAULT_ESTIMATE.name, rec.late.append,
                                    qos_for(bus.FAULT_ESTIMATE))
    ros.spin_until(lambda: len(rec.late) == len(UPDATE_TIMES), 'the late estimates',
                   watch=[proc])
    node.destroy_subscription(late)

    # One bad GN&C sample (NaN), then the GN&C inputs stop while the gimbal inputs go on
    # for 3 s of stamps: the GN&C inputs go STALE once they are more than STALE_TIMEOUT_S
    # (1 s, 10 samples) of stamps behind the newest input.
    bad = joint_state(N_SAMPLES / 10 + 0.1, bus.GNC_RESIDUAL.channels, [0.0, np.nan, 0.0])
    pubs[bus.GNC_RESIDUAL.name].publish(bad)
    for k in range(N_SAMPLES + 1, N_SAMPLES + 31):
        t, s = k / 10, signature_block(k)
        clock.publish(Clock(clock=stamp_to_time(t)))
        pubs[bus.GIMBAL_RESIDUAL.name].publish(
            joint_state(t, bus.GIMBAL_RESIDUAL.channels, (-s @ F_TRUE)[3:]))
        pubs[bus.GIMBAL_SIGNATURE.name].publish(
            joint_state(t, bus.GIMBAL_SIGNATURE.channels, s[3]))
        ros.executor.spin_once(timeout_sec=0)
    for tick in range(20):
        n = len(rec.diagnostics)
        ros.spin_until(lambda: len(rec.diagnostics) > n, 'a diagnostics tick', watch=[proc])
        status = _node_status(rec.diagnostics[-1])
        if status.level == DiagnosticStatus.STALE and \
                _values(status)['dropped_bad_samples'] == '1':
            return
    pytest.fail('no STALE node status with the bad sample counted')


def _node_status(array: DiagnosticArray) -> DiagnosticStatus:
    return next(s for s in array.status if s.name == NODE)


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_estimate_is_the_seeded_fault_at_every_update(flight):
    assert [time_to_ns(m.header.stamp) / 1e9 for m in flight.estimates] == UPDATE_TIMES
    for msg in flight.estimates:
        assert list(msg.name) == list(bus.FAULTS)
        np.testing.assert_allclose(msg.position, F_TRUE, rtol=0, atol=1e-6)


def test_sigma_is_the_closed_form_posterior_sigma(flight):
    # Last window: samples 41 .. 60; P = (R^-1 + S^T V^-1 S)^-1, V from the paper scales
    # plus the model-error floor 20 (eps_c rms_c)^2 of the window's residuals r = -s f.
    blocks = [signature_block(k) for k in range(41, N_SAMPLES + 1)]
    S = np.concatenate(blocks)
    rms = np.sqrt(np.mean([(-s @ F_TRUE) ** 2 for s in blocks], axis=0))
    scale = np.array([bus.RESIDUAL_SCALE[c] for c in bus.RESIDUAL_CHANNELS])
    V = np.tile((NOISE_FRACTION * scale) ** 2 + 20 * (np.array(MODEL_ERROR) * rms) ** 2, 20)
    P = np.linalg.inv(np.diag(F_PRIOR ** -2.0) + S.T @ (S / V[:, None]))
    assert list(flight.sigmas[-1].name) == list(bus.FAULTS)
    np.testing.assert_allclose(flight.sigmas[-1].position, np.sqrt(np.diag(P)), rtol=1e-6)


def test_late_subscriber_gets_the_recent_estimates(flight):
    assert [time_to_ns(m.header.stamp) / 1e9 for m in flight.late] == UPDATE_TIMES
    for msg in flight.late:
        np.testing.assert_allclose(msg.position, F_TRUE, rtol=0, atol=1e-6)


def test_each_update_carries_its_window_observability_and_alerts(flight):
    facts = [bus.decode_fault_update(dict(zip(m.name, m.position))) for m in flight.updates]
    assert [time_to_ns(m.header.stamp) / 1e9 for m in flight.updates] == UPDATE_TIMES
    last = facts[-1]
    assert last['window'] == pytest.approx([4.1, 6.0], abs=1e-9)
    assert last['n_samples'] == 20
    assert last['observable'] == dict.fromkeys(bus.FAULTS, True)
    assert last['held_from'] == dict.fromkeys(bus.FAULTS)
    assert last['alerts'] == {**dict.fromkeys(bus.FAULTS, 'WARN'), bus.UNMODELED_ANOMALY: 'OK'}
    assert (last['unexplained'], last['anomaly_since']) == ([], None)
    assert 1.0 <= last['condition_number'] and 1.0 <= last['condition_number_raw']


def test_diagnostics_give_each_fault_its_alert(flight):
    last_update = next(a for a in reversed(flight.diagnostics)
                       if any(s.name == f'{NODE}/thrust_loss' for s in a.status))
    by_name = {s.name: s for s in last_update.status}
    expected = {
        'thrust_loss': 'ENGINE THRUST 1.0 % BELOW NOMINAL',
        'drag_increase': 'AIR DRAG 4.0 % ABOVE NOMINAL',
        'gimbal_sluggishness': 'GIMBAL ACTUATOR SLUGGISHNESS 25.0 %',
        'pitch_sensor_gain': 'PITCH SENSOR GAIN 0.50 % LOW',
    }
    for fault, f_true in zip(bus.FAULTS, F_TRUE):
        status = by_name[f'{NODE}/{fault}']
        values = _values(status)
        assert (status.level, status.message) == (DiagnosticStatus.WARN, expected[fault])
        assert float(values['estimate']) == pytest.approx(f_true, abs=1e-6)
        assert (values['observable'], values['held_from']) == ('True', 'None')
    anomaly = by_name[f'{NODE}/{bus.UNMODELED_ANOMALY}']
    assert (anomaly.level, anomaly.message) == (DiagnosticStatus.OK, 'NO UNMODELED ANOMALY')
    node_values = _values(by_name[NODE])
    assert by_name[NODE].level == DiagnosticStatus.OK
    assert (node_values['received'], node_values['updates']) == (str(4 * N_SAMPLES), '5')


def test_inputs_that_stop_go_stale_while_the_others_run_on(flight):
    last = flight.diagnostics[-1]
    by_name = {s.name: s for s in last.status}
    for topic in INPUTS:
        expected = DiagnosticStatus.STALE if topic.name.startswith('/gnc') else DiagnosticStatus.OK
        assert by_name[f'{NODE}/input{topic.name}'].level == expected, topic.name
    node_values = _values(by_name[NODE])
    assert 4 * N_SAMPLES + 1 < int(node_values['received']) <= 4 * N_SAMPLES + 1 + 2 * 30
    assert node_values['incomplete_stamps'] == '0'


def test_stale_comes_with_the_first_stamp_past_the_timeout(flight):
    # The GN&C inputs' last stamp is 6.0 s; the gimbal's stamps go on in 0.1 s steps. The
    # node checks on every sample, and with the wall criterion off vehicle time alone
    # decides: at 7.0 s the GN&C inputs are STALE_TIMEOUT_S behind (not STALE: the test is
    # "more than"), at 7.1 s past it. So the first STALE status, stamped with the newest
    # input's stamp, is stamped 7.1 s, however the samples were scheduled.
    last_gnc_s = N_SAMPLES / 10
    first = next(a for a in flight.diagnostics if time_to_ns(a.header.stamp) > last_gnc_s * 1e9
                 and _node_status(a).level == DiagnosticStatus.STALE)
    assert time_to_ns(first.header.stamp) == time_to_ns(
        stamp_to_time(last_gnc_s + STALE_TIMEOUT_S + 0.1))
    by_name = {s.name: s for s in first.status}
    assert _node_status(first).message == 'stale input: ' + ', '.join(
        t.name for t in INPUTS if t.name.startswith('/gnc'))
    for topic in INPUTS:
        if topic.name.startswith('/gnc'):
            assert _values(by_name[f'{NODE}/input{topic.name}'])['last_stamp'] == str(last_gnc_s)


def test_node_stops_cleanly_on_sigint(flight):
    assert (flight.stopped_by, flight.returncode) == ('SIGINT', 0), flight.output


def test_held_from_reaches_the_summary_through_a_bag(flight, tmp_path):
    # The node's last update as published, then the same with drag marked held: the
    # summary's bag reader gives held_from (None where the estimate is the window's own).
    from ascent_sim.scenario import Scenario
    from ivhm_cli.results.summary import updates_from_bag
    from ivhm_bag.bag import BagWriter, QosOffer, read_bag
    from rclpy.serialization import serialize_message

    last = flight.updates[-1]
    held = JointState(header=last.header, name=list(last.name), position=[
        {'held_from/drag_increase': 3.0, 'observable/drag_increase': 0.0}.get(n, v)
        for n, v in zip(last.name, last.position)])
    records = []
    for name, facts in (('as_published', last), ('held', held)):
        path = tmp_path / f'{name}.mcap'
        with BagWriter(path) as writer:
            for topic, msg in ((bus.FAULT_ESTIMATE, flight.estimates[-1]),
                               (bus.FAULT_SIGMA, flight.sigmas[-1]), (bus.FAULT_UPDATE, facts)):
                writer.add_topic(topic.name, topic.type, [QosOffer()])
                writer.write(topic.name, time_to_ns(msg.header.stamp), serialize_message(msg))
        records.append(updates_from_bag(read_bag(path), Scenario(name='synthetic')))
    (published,), (with_held,) = records
    assert published['held_from'] == dict.fromkeys(bus.FAULTS)
    assert published['observable'] == dict.fromkeys(bus.FAULTS, True)
    assert published['alerts'] == {**dict.fromkeys(bus.FAULTS, 'WARN'),
                                   bus.UNMODELED_ANOMALY: 'OK'}
    assert with_held['held_from'] == dict(dict.fromkeys(bus.FAULTS), drag_increase=3.0)
    assert with_held['observable']['drag_increase'] is False
