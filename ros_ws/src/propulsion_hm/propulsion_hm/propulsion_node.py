"""Propulsion health node: for every /vehicle/state sample, the embedded-model thrust and its
thrust_loss sensitivity on /propulsion/thrust, with the sample's stamp (eq. 3.9). What it
drops and counts: docs/data_path.md.
"""
from __future__ import annotations

import math

from sensor_msgs.msg import JointState

from ascent_model.faults import SIGNATURE_STEP_PCT
from ivhm_common import bus
from ivhm_common.bus_msgs import BadSample, JointStateCdr, qos_for
from ivhm_common.node_support import (CountingNode, diagnostic_array, diagnostic_status,
                                      periodic_diagnostics, run_node)
from ivhm_common.stamp_join import StampJoiner
from propulsion_hm.thrust_model import thrust_and_sensitivity

_ALTITUDE = bus.STATE_CHANNELS.index(bus.ALTITUDE)


class PropulsionHealthNode(CountingNode):
    """Thrust prediction from altitude and time on the bus."""

    def __init__(self):
        super().__init__(bus.NODE_NAMES['propulsion_hm'])
        self._step_pct = self.declare_parameter('signature_step_pct', SIGNATURE_STEP_PCT).value
        self._bad = 0
        # One topic: the joiner only does the stamp bookkeeping (repeats, late, new flights).
        self._stamps = StampJoiner([bus.VEHICLE_STATE.name])
        self._state_cdr = JointStateCdr(bus.STATE_CHANNELS, self.run_id)
        self._thrust_cdr = JointStateCdr(bus.THRUST_CHANNELS, self.run_id)
        self._thrust_pub = self.create_publisher(
            JointState, bus.PROPULSION_THRUST.name, qos_for(bus.PROPULSION_THRUST))
        self._diagnostics_pub = periodic_diagnostics(self, self._publish_diagnostics)
        # The thrust model's compiled kernels load on their first call: not on a sample.
        thrust_and_sensitivity(0.0, 0.0, self._step_pct)
        self.subscribe_when_matched([self._thrust_pub], lambda: self.create_subscription(
            JointState, bus.VEHICLE_STATE.name, self._on_state, qos_for(bus.VEHICLE_STATE),
            raw=True))

    def _on_state(self, cdr: bytes) -> None:
        if not self.own_sample(bus.VEHICLE_STATE.name, self._state_cdr, cdr):
            return
        self.received[bus.VEHICLE_STATE.name] += 1
        stamp_ns = self._state_cdr.stamp_ns(cdr)
        try:
            altitude_ft = self._state_cdr.values(cdr)[_ALTITUDE]
        except BadSample as bad:
            self._bad += 1
            self.get_logger().warning(f'bad {bus.VEHICLE_STATE.name} sample: {bad}: dropped',
                                   throttle_duration_sec=1.0)
            return
        if self._stamps.add(bus.VEHICLE_STATE.name, stamp_ns, None) is None:
            return   # repeated or older stamp, counted by the joiner
        t_s = stamp_ns / 1e9
        thrust = thrust_and_sensitivity(altitude_ft, t_s, self._step_pct)
        if not all(math.isfinite(v) for v in thrust):
            self._bad += 1
            self.get_logger().warning(f'non-finite thrust at t = {t_s:.3f} s: not published',
                                   throttle_duration_sec=1.0)
            return
        self.publish_counted(self._thrust_pub, self._thrust_cdr.encode(stamp_ns, thrust))

    def _publish_diagnostics(self) -> None:
        counts = self._stamps.counts
        dropped = self._bad + counts.duplicate + counts.out_of_order
        status = diagnostic_status(
            self.get_name(), self.get_name(), 'WARN' if dropped else 'OK',
            f'{dropped} state samples dropped' if dropped else 'ok',
            {'received': self.received[bus.VEHICLE_STATE.name],
             'published': self.published[bus.PROPULSION_THRUST.name],
             'dropped_bad_samples': self._bad, 'duplicate_stamps': counts.duplicate,
             'out_of_order_stamps': counts.out_of_order, 'new_flights': counts.new_flights,
             **self.foreign_values()})
        self._diagnostics_pub.publish(
            diagnostic_array(self._stamps.last_released or 0, [status], self.run_id))


def main(args: list[str] | None = None) -> None:
    run_node(PropulsionHealthNode, args)


if __name__ == '__main__':
    main()
