"""The prognosis node (mission management): joins the central node's estimate, sigma and
update facts by stamp with the /vehicle/state sample of that stamp, flies the rest of the
ascent ahead and publishes the result on the latched /ivhm/prognosis and the advisory on
/diagnostics. docs/prognosis.md.
"""
from __future__ import annotations

import json
import math
from functools import partial

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from ascent_prognosis.prognosis import BusState, Prognosis, warm_up
from ivhm_common import bus
from ivhm_common.bus_msgs import JointStateCdr, joint_state, qos_for
from ivhm_common.node_support import (CountingNode, LineFile, diagnostic_array,
                                      diagnostic_status, run_node)

#: Most /vehicle/state samples kept for the updates still to come: more than a flight
#: (at full speed the bus runs far ahead of the estimates).
MAX_STATES = 2 * bus.BUS_QOS_DEPTH
#: The advisory's /diagnostics level.
LEVELS = {bus.NOMINAL_ADVISORY: 'OK', bus.MARGIN_LOW: 'WARN', bus.ORBIT_NOT_REACHABLE: 'ERROR'}
ESTIMATE_INPUTS = (bus.FAULT_ESTIMATE, bus.FAULT_SIGMA, bus.FAULT_UPDATE)


class PrognosisNode(CountingNode):
    """The rest of the ascent under the estimated faults, on every estimate update."""

    def __init__(self):
        super().__init__(bus.NODE_NAMES['ascent_prognosis'])
        self._prognosis = Prognosis()
        #: /vehicle/state values by stamp (ns), from the last update's stamp on.
        self._states: dict[int, list[float]] = {}
        self._last_state_ns = -1
        #: Per update stamp (ns): what has arrived of ESTIMATE_INPUTS, by topic name.
        self._pending: dict[int, dict[str, dict[str, float]]] = {}
        self._last_update_ns = -1
        self._updates = 0
        progress_file = self.declare_parameter('progress_file', '').value
        self._progress = LineFile(progress_file) if progress_file else None
        self._state_cdr = JointStateCdr(bus.STATE_CHANNELS, self.run_id)
        self._estimate_cdr = {topic.name: JointStateCdr(topic.channels, self.run_id)
                              for topic in ESTIMATE_INPUTS}
        self._prognosis_pub = self.create_publisher(
            JointState, bus.PROGNOSIS.name, qos_for(bus.PROGNOSIS))
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, bus.DIAGNOSTICS.name, qos_for(bus.DIAGNOSTICS))
        self._state_sub = self.create_subscription(
            JointState, bus.VEHICLE_STATE.name, self._on_state, qos_for(bus.VEHICLE_STATE),
            raw=True)
        warm_up()   # the compiled propagation loads now, not on the first update
        self._estimate_subs = [
            self.create_subscription(JointState, topic.name, partial(self._on_estimate, topic),
                                     qos_for(topic), raw=True)
            for topic in ESTIMATE_INPUTS]

    def destroy_node(self) -> None:
        if self._progress is not None:
            self._progress.close(self.get_logger())
        super().destroy_node()

    def _on_state(self, cdr: bytes) -> None:
        sample = self.take_sample(bus.VEHICLE_STATE.name, self._state_cdr, cdr)
        if sample is None:
            return
        stamp_ns, values = sample
        if stamp_ns < self._last_state_ns:    # a new flight: what was kept is of the last
            self._states.clear()
        self._last_state_ns = stamp_ns
        if len(self._states) < MAX_STATES:
            self._states[stamp_ns] = values
        self._try_pending()

    def _on_estimate(self, topic: bus.Topic, cdr: bytes) -> None:
        sample = self.take_sample(topic.name, self._estimate_cdr[topic.name], cdr)
        if sample is None:
            return
        stamp_ns, values = sample
        self._pending.setdefault(stamp_ns, {})[topic.name] = dict(zip(topic.channels, values))
        self._try_pending()

    def _try_pending(self) -> None:
        """Predict every update whose three inputs and bus state have all arrived."""
        for stamp_ns in sorted(self._pending):
            parts = self._pending[stamp_ns]
            if len(parts) < len(ESTIMATE_INPUTS) or stamp_ns not in self._states:
                continue
            del self._pending[stamp_ns]
            if stamp_ns < self._last_update_ns:    # a new flight
                self._prognosis = Prognosis()
            self._last_update_ns = stamp_ns
            self._predict(stamp_ns, self._states[stamp_ns], parts)
            # Later updates have later stamps: what came before this one is done with (an
            # update whose state sample was dropped as bad is never predicted).
            for old in [k for k in self._states if k < stamp_ns]:
                del self._states[old]
            for old in [k for k in self._pending if k < stamp_ns]:
                del self._pending[old]

    def _predict(self, stamp_ns: int, state: list[float], parts: dict) -> None:
        t_s = stamp_ns / 1e9
        record = self._prognosis.update(
            BusState.from_state(t_s, state), parts[bus.FAULT_ESTIMATE.name],
            parts[bus.FAULT_SIGMA.name], parts[bus.FAULT_UPDATE.name]['fit_ratio'])
        values = bus.encode_prognosis(record)
        if not all(math.isfinite(v) for v in values):
            self.bad[bus.PROGNOSIS.name] += 1
            self.get_logger().warning(f'non-finite prognosis at t = {t_s:.1f} s: not published')
            return
        self._updates += 1
        self.publish_counted(self._prognosis_pub,
                             joint_state(t_s, bus.PROGNOSIS_CHANNELS, values, self.run_id))
        name = self.get_name()
        status = diagnostic_status(
            f'{name}/orbit', name, LEVELS[record['advisory']],
            f"{record['advisory']}: {record['message']}",
            {key: record[key] for key in bus.PROGNOSIS_FIELDS.values()})
        node = diagnostic_status(name, name, 'WARN' if self.bad else 'OK',
                                 f'{self._updates} predictions, {sum(self.bad.values())} inputs dropped',
                                 {'updates': self._updates,
                                  'dropped_bad_samples': sum(self.bad.values())})
        self._diagnostics_pub.publish(diagnostic_array(stamp_ns, [status, node], self.run_id))
        if self._progress is not None:
            self._progress.append(json.dumps(record), self.get_logger())
        self.get_logger().info(f"t={t_s:.1f} s {record['advisory']}: {record['message']}")


def main(args: list[str] | None = None) -> None:
    run_node(PrognosisNode, args)


if __name__ == '__main__':
    main()
