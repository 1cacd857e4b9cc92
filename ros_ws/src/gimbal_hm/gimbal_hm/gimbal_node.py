"""The gimbal health node: /gimbal/servo -> /gimbal/residual (servo_rate, rad/s) and
/gimbal/signature (servo_rate/FAULT, rad/s per percent), eq. (3.11) and (3.22), one each
per accepted sample from the second on, with its stamp; counts on /diagnostics. What it
drops, gaps and new flights: docs/data_path.md, docs/soak.md.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState

from ascent_model.faults import SIGNATURE_STEP_PCT
from gimbal_hm.residual import SMOOTHING_TIME_CONSTANT_S, GimbalHealthMonitor
from ivhm_common import bus
from ivhm_common.bus_msgs import BadSample, JointStateCdr, qos_for
from ivhm_common.node_support import (CountingNode, diagnostic_array, diagnostic_status,
                                      periodic_diagnostics, run_node)
from ivhm_common.stamp_join import StampJoiner

#: A stamp step longer than this many sample intervals restarts the filters.
GAP_INTERVALS = 1.5


class GimbalHealthNode(CountingNode):
    """Gimbal actuator residual and fault signatures from the servo samples."""

    def __init__(self):
        super().__init__(bus.NODE_NAMES['gimbal_hm'])
        tau_s = self.declare_parameter('tau_s', SMOOTHING_TIME_CONSTANT_S).value
        sample_interval_s = self.declare_parameter(
            'sample_interval_s', bus.SAMPLE_INTERVAL_S).value
        signature_step_pct = self.declare_parameter(
            'signature_step_pct', SIGNATURE_STEP_PCT).value

        self._monitor = GimbalHealthMonitor(sample_interval_s, tau_s, signature_step_pct)
        self._max_step_ns = round(GAP_INTERVALS * sample_interval_s * 1e9)
        # One topic: the joiner only does the stamp bookkeeping (repeats, late, new flights).
        self._stamps = StampJoiner([bus.GIMBAL_SERVO.name])
        self._last_ns: int | None = None
        self._bad = 0
        self._resets = 0
        self._servo_cdr = JointStateCdr(bus.GIMBAL_SERVO.channels, self.run_id)
        self._residual_cdr = JointStateCdr(bus.GIMBAL_RESIDUAL.channels, self.run_id)
        self._signature_cdr = JointStateCdr(bus.GIMBAL_SIGNATURE.channels, self.run_id)

        self._residual_pub = self.create_publisher(
            JointState, bus.GIMBAL_RESIDUAL.name, qos_for(bus.GIMBAL_RESIDUAL))
        self._signature_pub = self.create_publisher(
            JointState, bus.GIMBAL_SIGNATURE.name, qos_for(bus.GIMBAL_SIGNATURE))
        self._diagnostics_pub = periodic_diagnostics(self, self._publish_diagnostics)
        self.subscribe_when_matched(
            [self._residual_pub, self._signature_pub],
            lambda: self.create_subscription(JointState, bus.GIMBAL_SERVO.name, self._on_servo,
                                             qos_for(bus.GIMBAL_SERVO), raw=True))

    def _on_servo(self, cdr: bytes) -> None:
        if not self.own_sample(bus.GIMBAL_SERVO.name, self._servo_cdr, cdr):
            return
        self.received[bus.GIMBAL_SERVO.name] += 1
        try:
            x_act, x_d = self._servo_cdr.values(cdr)
        except BadSample as bad:
            self._drop_bad(f'bad {bus.GIMBAL_SERVO.name} sample: {bad}')
            return
        stamp_ns = self._servo_cdr.stamp_ns(cdr)
        if self._stamps.add(bus.GIMBAL_SERVO.name, stamp_ns, None) is None:
            return   # repeated or older stamp, counted by the joiner
        if self._stamps.new_flight:
            self._monitor.reset()
        elif self._last_ns is not None and stamp_ns - self._last_ns > self._max_step_ns:
            self._monitor.reset()
            self._resets += 1
        self._last_ns = stamp_ns
        try:
            result = self._monitor.step(x_act, x_d)
        except ValueError as overflow:   # the monitor has restarted
            self._drop_bad(f'{bus.GIMBAL_SERVO.name} sample ({x_act}, {x_d}) rad: {overflow}')
            return
        if result is None:
            return
        residual, signature = result
        self.publish_counted(self._residual_pub, self._residual_cdr.encode(stamp_ns, [residual]))
        self.publish_counted(self._signature_pub, self._signature_cdr.encode(stamp_ns, signature))

    def _drop_bad(self, why: str) -> None:
        self._bad += 1
        self.get_logger().warning(f'{why}: dropped ({self._bad} so far)', throttle_duration_sec=1.0)

    def _publish_diagnostics(self) -> None:
        counts = self._stamps.counts
        dropped = self._bad + counts.duplicate + counts.out_of_order
        message = f'{dropped} servo samples dropped' if dropped else 'ok'
        status = diagnostic_status(
            self.get_name(), self.get_name(), 'WARN' if dropped else 'OK', message, {
                'received': self.received[bus.GIMBAL_SERVO.name],
                'published': self.published[bus.GIMBAL_RESIDUAL.name],
                'dropped_bad_samples': self._bad,
                'duplicate_stamps': counts.duplicate,
                'out_of_order_stamps': counts.out_of_order,
                'filter_restarts_after_gap': self._resets,
                'new_flights': counts.new_flights,
                'last_stamp': '' if self._last_ns is None else self._last_ns / 1e9,
                **self.foreign_values(),
            })
        self._diagnostics_pub.publish(diagnostic_array(self._last_ns or 0, [status], self.run_id))


def main(args: list[str] | None = None) -> None:
    run_node(GimbalHealthNode, args)


if __name__ == '__main__':
    main()
