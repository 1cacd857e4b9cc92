"""The central IVHM node: joins the health nodes' residual and signature streams by stamp,
runs the receding-horizon estimator (:mod:`central_ivhm.modes`) and publishes the fault
estimates, sigmas and update facts on latched topics, alerts and input statuses on
/diagnostics. Inputs, stale check, bad samples, updates file: docs/data_path.md.
"""
from __future__ import annotations

import dataclasses
import json
import time
from functools import partial

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from central_ivhm.alerts import (DEFAULT_SIGNIFICANCE, DEFAULT_THRESHOLDS, Thresholds,
                                 update_alerts)
from central_ivhm.estimator import Update
from central_ivhm.inputs import INPUTS, decode
from central_ivhm.modes import estimator_from_parameters, estimator_parameters
from ivhm_common import bus
from ivhm_common.bus_msgs import JointStateCdr, joint_state, qos_for, stamp_to_time
from ivhm_common.node_support import (DIAGNOSTICS_PERIOD_S, CountingNode, LineFile,
                                      diagnostic_status, run_node)
from ivhm_common.stamp_join import StampJoiner


class CentralIvhmNode(CountingNode):
    """Receding-horizon fault estimation from the health nodes' residuals and signatures."""

    def __init__(self):
        super().__init__(bus.NODE_NAMES['central_ivhm'])
        # Every estimator setting is a parameter (mode, window, noise model, persistence).
        self._estimator_parameters = {
            name: self.declare_parameter(name, default).value
            for name, default in estimator_parameters().items()}
        # Per fault in FAULTS order, percent.
        warn = self.declare_parameter(
            'warn_threshold', [DEFAULT_THRESHOLDS[f].warn for f in bus.FAULTS]).value
        error = self.declare_parameter(
            'error_threshold', [DEFAULT_THRESHOLDS[f].error for f in bus.FAULTS]).value
        self._thresholds = {f: Thresholds(w, e)
                            for f, w, e in zip(bus.FAULTS, warn, error, strict=True)}
        self._significance = self.declare_parameter('significance', DEFAULT_SIGNIFICANCE).value
        self._stale_timeout_s = self.declare_parameter('stale_timeout_s', 0.5).value
        self._stale_wall_s = self.declare_parameter('stale_wall_s', 0.5).value
        if not (self._stale_timeout_s > 0.0 and self._stale_wall_s >= 0.0):
            raise ValueError(f'stale_timeout_s must be > 0 and stale_wall_s >= 0, not '
                             f'{self._stale_timeout_s} and {self._stale_wall_s}')

        self._estimator = self._new_estimator()
        self._joiner = StampJoiner([topic.name for topic in INPUTS])
        #: Per input: (flight, stamp s) of its newest valid sample.
        self._last_stamp: dict[str, tuple[int, float]] = {}
        self._first_arrival_s: float | None = None   # steady clock
        self._last_arrival_s: dict[str, float] = {}   # steady clock
        self._stale: list[str] = []
        self._updates = 0
        updates_file = self.declare_parameter('updates_file', '').value
        self._updates_out = LineFile(updates_file) if updates_file else None

        self._inputs = [
            self.create_subscription(JointState, topic.name, partial(self._on_sample, topic),
                                     qos_for(topic), raw=True)
            for topic in INPUTS]
        self._cdr = {topic.name: JointStateCdr(topic.channels, self.run_id) for topic in INPUTS}
        self._estimate_pub = self.create_publisher(
            JointState, bus.FAULT_ESTIMATE.name, qos_for(bus.FAULT_ESTIMATE))
        self._sigma_pub = self.create_publisher(
            JointState, bus.FAULT_SIGMA.name, qos_for(bus.FAULT_SIGMA))
        self._update_pub = self.create_publisher(
            JointState, bus.FAULT_UPDATE.name, qos_for(bus.FAULT_UPDATE))
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, bus.DIAGNOSTICS.name, qos_for(bus.DIAGNOSTICS))
        self._status_timer = self.create_timer(
            DIAGNOSTICS_PERIOD_S, self._publish_input_statuses,
            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_sample(self, topic: bus.Topic, cdr: bytes) -> None:
        sample = self.take_sample(topic.name, self._cdr[topic.name], cdr)
        if sample is None:
            return
        stamp_ns, values = sample
        joined = self._joiner.add(topic.name, stamp_ns, values)
        # A repeated or late stamp (dropped by the joiner) does not set the input back.
        newest = (self._joiner.topic_flight(topic.name), stamp_ns / 1e9)
        self._last_stamp[topic.name] = max(newest, self._last_stamp.get(topic.name, newest))
        self._last_arrival_s[topic.name] = time.monotonic()
        if self._first_arrival_s is None:
            self._first_arrival_s = self._last_arrival_s[topic.name]
        self.counts_extra['newest_stamp_s'] = max(self._last_stamp.values())[1]
        if self._stale_inputs() != self._stale:
            self._publish_input_statuses()
        if joined is None:
            return
        if self._joiner.new_flight:
            self._estimator = self._new_estimator()
        x = decode(joined)
        update = self._estimator.add(stamp_ns / 1e9, x.residual, x.signature, x.curvature,
                                     x.step_pct, x.offsets)
        if update is not None:
            self._publish(update)

    def _new_estimator(self):
        """An estimator of the node's parameters that decides alarms between updates with
        the node's alert thresholds."""
        return estimator_from_parameters(self._estimator_parameters, self._levels)

    def _levels(self, update: Update) -> dict[str, str]:
        return {f: alert.level for f, alert in
                update_alerts(update, self._thresholds, self._significance).items()}

    def _publish(self, update: Update) -> None:
        self._updates += 1
        alerts = update_alerts(update, self._thresholds, self._significance)
        levels = {f: alert.level for f, alert in alerts.items()}
        self._append_update(update, levels)
        self.publish_counted(self._estimate_pub, joint_state(
            update.t, bus.FAULTS, [update.estimate[f] for f in bus.FAULTS], self.run_id))
        self.publish_counted(self._sigma_pub, joint_state(
            update.t, bus.FAULTS, [update.sigma[f] for f in bus.FAULTS], self.run_id))
        self.publish_counted(self._update_pub, joint_state(
            update.t, bus.FAULT_UPDATE_CHANNELS, update.fault_update_values(levels),
            self.run_id))
        statuses = [
            diagnostic_status(
                f'{self.get_name()}/{f}', self.get_name(), alerts[f].level, alerts[f].message,
                {'estimate': update.estimate[f], 'sigma': update.sigma[f],
                 'crlb': update.crlb[f],
                 'observable': update.observable[f], 'held_from': update.held_from.get(f)})
            for f in bus.FAULTS]
        anomaly = alerts[bus.UNMODELED_ANOMALY]
        statuses.append(diagnostic_status(
            f'{self.get_name()}/{bus.UNMODELED_ANOMALY}', self.get_name(), anomaly.level,
            anomaly.message, {'fit_ratio': update.fit_ratio,
                              'log10_p': update.anomaly_log10_p,
                              'unexplained': ', '.join(update.anomaly_channels),
                              'since': update.anomaly_since}))
        self._publish_diagnostics(update.t, statuses + [self._node_status(self._stale)])
        self.get_logger().info(
            f'{update.kind} update t={update.t:.1f} s window=[{update.window[0]:.1f}, {update.window[1]:.1f}] '
            + ' '.join(f'{f}={update.estimate[f]:.3f}+-{update.sigma[f]:.2g} {levels[f]}'
                       for f in bus.FAULTS)
            + ('' if anomaly.level == 'OK' else f' {anomaly.level} {anomaly.message}'))

    def _append_update(self, update: Update, levels: dict[str, str]) -> None:
        if self._updates_out is not None:
            self._updates_out.append(json.dumps({**dataclasses.asdict(update), 'alerts': levels}),
                                     self.get_logger())

    def destroy_node(self) -> None:
        if self._updates_out is not None:
            self._updates_out.close(self.get_logger())
        super().destroy_node()

    def _behind_s(self, topic: bus.Topic) -> float:
        """How far (s of vehicle time) the input's last valid sample is behind the newest
        (an input without one, or still in an older flight, from lift-off)."""
        flight, newest_s = max(self._last_stamp.values())
        own_flight, own_s = self._last_stamp.get(topic.name, (flight, 0.0))
        return newest_s - (own_s if own_flight == flight else 0.0)

    def _stale_inputs(self) -> list[str]:
        now_s = time.monotonic()
        return [topic.name for topic in INPUTS
                if self._behind_s(topic) > self._stale_timeout_s
                and now_s - self._last_arrival_s.get(topic.name, self._first_arrival_s)
                > self._stale_wall_s]

    def _publish_input_statuses(self) -> None:
        if not self._last_stamp:
            return
        self._stale = self._stale_inputs()
        statuses = []
        for topic in INPUTS:
            if topic.name in self._stale:
                level, message = 'STALE', f'no sample for {self._behind_s(topic):.1f} s'
            else:
                level, message = 'OK', 'receiving'
            statuses.append(diagnostic_status(
                f'{self.get_name()}/input{topic.name}', self.get_name(), level, message,
                {'last_stamp': self._last_stamp.get(topic.name, (0, None))[1],
                 'received': self.received[topic.name],
                 'dropped_bad_samples': self.bad[topic.name]}))
        self._publish_diagnostics(max(self._last_stamp.values())[1],
                                  statuses + [self._node_status(self._stale)])

    def _node_status(self, stale: list[str]) -> DiagnosticStatus:
        counts = self._joiner.counts
        dropped = sum(self.bad.values()) + counts.incomplete + counts.duplicate \
            + counts.out_of_order
        if stale:
            level, message = 'STALE', 'stale input: ' + ', '.join(stale)
        elif dropped:
            level, message = 'WARN', f'{dropped} inputs dropped (bad, incomplete, duplicate, late)'
        else:
            level, message = 'OK', f'{self._updates} updates'
        return diagnostic_status(self.get_name(), self.get_name(), level, message, {
            'received': sum(self.received.values()),
            'dropped_bad_samples': sum(self.bad.values()),
            'incomplete_stamps': counts.incomplete,
            'leading_stamps': counts.leading,
            'duplicates': counts.duplicate,
            'out_of_order': counts.out_of_order,
            'new_flights': counts.new_flights,
            'updates': self._updates, **self.foreign_values()})

    def _publish_diagnostics(self, t_s: float, statuses: list[DiagnosticStatus]) -> None:
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = stamp_to_time(t_s)
        msg.header.frame_id = self.run_id
        self._diagnostics_pub.publish(msg)


def main(args: list[str] | None = None) -> None:
    run_node(CentralIvhmNode, args)


if __name__ == '__main__':
    main()
