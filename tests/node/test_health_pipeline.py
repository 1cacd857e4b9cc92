"""The three health nodes as real processes on a simulated 30 s paper flight: one residual
and one signature message per bus sample, stamped with the bus stamps, equal to the
offline cores."""
from __future__ import annotations


import numpy as np
from sensor_msgs.msg import JointState

from helpers import ROOT
from ascent_model.faults import SIGNATURE_STEP_PCT
from ascent_sim.scenario import load_scenario
from ascent_sim.simulator import simulate
from gimbal_hm.residual import gimbal_residuals
from gnc_hm.predictor import PITCH_OFFSET_STEP_RAD, gnc_residuals
from ivhm_common import bus
from ivhm_common.bus_msgs import qos_for, time_to_ns
from ivhm_cli.flight import processes
from ivhm_offline.flight import subsystem_residuals
from propulsion_hm.thrust_model import thrust_and_sensitivity

PAPER = (ROOT / 'scenarios' / 'paper.yaml').resolve()
DURATION_S = 30.0
N_SAMPLES = 300          # stamps 0.0 .. 29.9 s
TOPICS = (bus.VEHICLE_STATE, bus.VEHICLE_ACCEL, bus.GIMBAL_SERVO, bus.PROPULSION_THRUST,
          bus.GNC_RESIDUAL, bus.GNC_SIGNATURE, bus.GIMBAL_RESIDUAL, bus.GIMBAL_SIGNATURE)
EXPECTED_COUNT = {bus.VEHICLE_STATE.name: 300, bus.VEHICLE_ACCEL.name: 300,
                  bus.GIMBAL_SERVO.name: 300, bus.PROPULSION_THRUST.name: 300,
                  bus.GNC_RESIDUAL.name: 300, bus.GNC_SIGNATURE.name: 300,
                  bus.GIMBAL_RESIDUAL.name: 299, bus.GIMBAL_SIGNATURE.name: 299}


def test_health_nodes_match_the_offline_cores(node_process, ros, ros_domain, tmp_path):
    node = ros.node('test_health_pipeline')
    received = {t.name: [] for t in TOPICS}
    subs = [node.create_subscription(JointState, t.name, received[t.name].append, qos_for(t))
            for t in TOPICS]
    # Each health node subscribes to its inputs only once each of its outputs has that many
    # subscriptions matched, and the simulator waits for its bus readers: so the whole chain
    # is matched before the first sample, however late a node is scheduled. Thrust: the
    # GN&C node and this test; the GN&C and gimbal outputs: this test.
    health = [node_process(module, use_sim_time=True, output_subscribers=n)
              for module, n in (('propulsion_hm.propulsion_node', 2), ('gnc_hm.gnc_node', 1),
                                ('gimbal_hm.gimbal_node', 1))]
    # This test's readers matched too (from their side) before the first sample.
    ros.spin_until(lambda: all(s.get_publisher_count() > 0 for s in subs[3:]),
                   'health node outputs matched', watch=health)

    # state: propulsion, gnc, test; accel: gnc, test; servo: gnc, gimbal, test.
    # Started directly, not through node_process: the simulator exits by itself after the
    # flight, which the fixture's teardown would report as a node that died.
    sim = processes.start_node('ascent_sim.sim_node', domain_id=ros_domain,
                               log_dir=tmp_path / 'logs',
                               params={'scenario': str(PAPER), 'duration': DURATION_S,
                                       'rate': 0.0, 'expected_subscribers': [3, 2, 3],
                                       'use_sim_time': True})
    try:
        ros.spin_until(lambda: all(len(received[n]) >= c for n, c in EXPECTED_COUNT.items()),
                       'every sample on every topic', watch=health)
        ros.spin_until(lambda: sim.returncode is not None, 'simulator exit', watch=health)
        for _ in range(10):          # anything extra (duplicates) would be queued by now
            ros.executor.spin_once(timeout_sec=0.05)
    finally:
        sim.stop()
    assert sim.returncode == 0, sim.log_tail()

    counts = {n: len(m) for n, m in received.items()}
    assert counts == EXPECTED_COUNT

    # Offline reference: the same cores in one process.
    flight = simulate(load_scenario(PAPER), duration_s=DURATION_S)
    assert len(flight.t) == N_SAMPLES
    bus_ns = [k * 100_000_000 for k in range(N_SAMPLES)]
    for t in (bus.VEHICLE_STATE, bus.VEHICLE_ACCEL, bus.GIMBAL_SERVO):
        assert [time_to_ns(m.header.stamp) for m in received[t.name]] == bus_ns
    np.testing.assert_array_equal([m.position for m in received[bus.VEHICLE_STATE.name]],
                                  flight.state)

    thrust = np.array([thrust_and_sensitivity(s[1], t) for t, s in zip(flight.t, flight.state)])
    r_gnc, s_gnc, h_gnc, o_gnc = gnc_residuals(flight.t, flight.state, flight.accel,
                                               flight.servo[:, 0], thrust[:, 0], thrust[:, 1])
    gnc_signature = np.array([bus.encode_curved_signature(*sample, SIGNATURE_STEP_PCT)
                              for sample in zip(s_gnc, h_gnc, o_gnc)])
    r_gim, s_gim = gimbal_residuals(flight.servo[:, 0], flight.servo[:, 1])
    t_off, r_off, s_off, *_ = subsystem_residuals(flight)
    np.testing.assert_array_equal(r_off, np.column_stack([r_gnc[1:], r_gim]))
    np.testing.assert_array_equal(s_off[:, :3], s_gnc[1:])

    for topic, names, stamps, expected in (
            (bus.PROPULSION_THRUST, bus.THRUST_CHANNELS, bus_ns, thrust),
            (bus.GNC_RESIDUAL, bus.GNC_RESIDUAL_CHANNELS, bus_ns, r_gnc),
            (bus.GNC_SIGNATURE, bus.GNC_SIGNATURE_CHANNELS, bus_ns, gnc_signature),
            (bus.GIMBAL_RESIDUAL, bus.GIMBAL_RESIDUAL_CHANNELS, bus_ns[1:], r_gim[:, None]),
            (bus.GIMBAL_SIGNATURE, bus.GIMBAL_SIGNATURE_CHANNELS, bus_ns[1:], s_gim)):
        msgs = received[topic.name]
        assert all(tuple(m.name) == names for m in msgs), topic.name
        assert [time_to_ns(m.header.stamp) for m in msgs] == stamps, topic.name
        values = np.array([m.position for m in msgs])
        if topic in (bus.GNC_SIGNATURE, bus.GIMBAL_SIGNATURE):
            # A signature is a difference of two residual evaluations (cancellation), and
            # the node's time is stamp_ns / 1e9 (6.6) where the simulator's is k * 0.1
            # (6.6000000000000005): one ulp of t in mass_at moves a signature by ~1e-15
            # ft/s^2 absolute. Tolerance: 1e-12 of the row channel's paper scale, divided
            # by the offset step for an offset sensitivity.
            atol = np.array([0.0 if name == bus.SIGNATURE_STEP else
                             1e-12 * bus.RESIDUAL_SCALE[name.split('/')[0]]
                             / (PITCH_OFFSET_STEP_RAD if '/offset/' in name else 1.0)
                             for name in names])
            assert np.all(np.abs(values - expected) <= 1e-12 * np.abs(expected) + atol), \
                (topic.name, np.max(np.abs(values - expected)))
        else:
            np.testing.assert_allclose(values, expected, rtol=1e-12, atol=0.0,
                                       err_msg=topic.name)
    # Not vacuous: the paper's faults make the residuals O(paper scale).
    assert np.abs(r_gnc[50:, 0]).max() > 0.1
    assert np.abs(r_gim).max() > 1e-5
    assert t_off[0] == flight.t[1]
