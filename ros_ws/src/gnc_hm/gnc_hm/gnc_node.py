"""GN&C health node: /vehicle/state, /vehicle/accel, /gimbal/servo and /propulsion/thrust
matched by stamp -> /gnc/residual (eq. 3.8) and /gnc/signature (eq. 3.22, with the
residual's curvature), one each per complete stamp, with that stamp. What it drops and
counts: docs/data_path.md.
"""
from __future__ import annotations

import math

from sensor_msgs.msg import JointState

from ascent_model.faults import SIGNATURE_STEP_PCT
from gnc_hm.predictor import residual_signature_curvature
from ivhm_common import bus
from ivhm_common.bus_msgs import JointStateCdr, qos_for
from ivhm_common.node_support import (CountingNode, diagnostic_array, diagnostic_status,
                                      periodic_diagnostics, run_node)
from ivhm_common.stamp_join import StampJoiner

INPUTS = (bus.VEHICLE_STATE, bus.VEHICLE_ACCEL, bus.GIMBAL_SERVO, bus.PROPULSION_THRUST)


class GncHealthNode(CountingNode):
    """Flight-dynamics residuals and signatures from the vehicle bus and the thrust."""

    def __init__(self):
        super().__init__(bus.NODE_NAMES['gnc_hm'])
        self._step_pct = self.declare_parameter('signature_step_pct', SIGNATURE_STEP_PCT).value
        self._joiner = StampJoiner([t.name for t in INPUTS])
        self._cdr = {topic.name: JointStateCdr(topic.channels, self.run_id)
                     for topic in (*INPUTS, bus.GNC_RESIDUAL, bus.GNC_SIGNATURE)}
        self._residual_pub = self.create_publisher(
            JointState, bus.GNC_RESIDUAL.name, qos_for(bus.GNC_RESIDUAL))
        self._signature_pub = self.create_publisher(
            JointState, bus.GNC_SIGNATURE.name, qos_for(bus.GNC_SIGNATURE))
        self._diagnostics_pub = periodic_diagnostics(self, self._publish_diagnostics)
        # The predictor's compiled kernels load on their first call, which would hold up
        # the first sample long enough for the central node to call this input stale.
        residual_signature_curvature(0.0, [0.0] * len(bus.STATE_CHANNELS),
                                     [0.0] * len(bus.ACCEL_CHANNELS), 0.0, 0.0, 0.0,
                                     self._step_pct)
        self.subscribe_when_matched([self._residual_pub, self._signature_pub],
                                    self._subscribe_inputs)

    def _subscribe_inputs(self) -> None:
        for topic in INPUTS:
            self.create_subscription(JointState, topic.name,
                                     lambda cdr, topic=topic: self._on_input(topic, cdr),
                                     qos_for(topic), raw=True)

    def _on_input(self, topic: bus.Topic, cdr: bytes) -> None:
        sample = self.take_sample(topic.name, self._cdr[topic.name], cdr)
        if sample is None:
            return
        stamp_ns, values = sample
        parts = self._joiner.add(topic.name, stamp_ns, values)
        if parts is None:
            return
        t_s = stamp_ns / 1e9
        x_act, _x_d = parts[bus.GIMBAL_SERVO.name]
        thrust, thrust_per_pct = parts[bus.PROPULSION_THRUST.name]
        residual, signature, curvature, offsets = residual_signature_curvature(
            t_s, parts[bus.VEHICLE_STATE.name], parts[bus.VEHICLE_ACCEL.name], x_act,
            thrust, thrust_per_pct, self._step_pct)
        signature_values = bus.encode_curved_signature(signature, curvature, offsets,
                                                       self._step_pct)
        if not all(math.isfinite(v) for v in (*residual, *signature_values)):
            self.bad[bus.GNC_RESIDUAL.name] += 1
            self.get_logger().warning(f'non-finite residual at t = {t_s:.3f} s: not published',
                                   throttle_duration_sec=1.0)
            return
        self.publish_counted(self._residual_pub,
                             self._cdr[bus.GNC_RESIDUAL.name].encode(stamp_ns, residual))
        self.publish_counted(self._signature_pub,
                             self._cdr[bus.GNC_SIGNATURE.name].encode(stamp_ns, signature_values))

    def _publish_diagnostics(self) -> None:
        c = self._joiner.counts
        bad = sum(self.bad.values())
        dropped = bad + c.duplicate + c.out_of_order + c.incomplete
        status = diagnostic_status(
            self.get_name(), self.get_name(), 'WARN' if dropped else 'OK',
            f'{dropped} bus samples dropped' if dropped else 'ok',
            {'published': self.published[bus.GNC_RESIDUAL.name], 'dropped_bad_samples': bad,
             'duplicate_stamps': c.duplicate, 'out_of_order_stamps': c.out_of_order,
             'incomplete_stamps': c.incomplete, 'pending_stamps': self._joiner.pending,
             'new_flights': c.new_flights,
             **{f'received{t.name}': self.received[t.name] for t in INPUTS},
             **self.foreign_values()})
        self._diagnostics_pub.publish(
            diagnostic_array(self._joiner.last_released or 0, [status], self.run_id))


def main(args: list[str] | None = None) -> None:
    run_node(GncHealthNode, args)


if __name__ == '__main__':
    main()
