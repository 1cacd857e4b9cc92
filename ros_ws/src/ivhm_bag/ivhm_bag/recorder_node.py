"""The flight recorder node: every contract topic, as raw CDR, into a rosbag2-style MCAP file
(:mod:`ivhm_bag.bag`), with per-topic counts on /diagnostics and in its counts file. What
it records, counts and does when the disk fills: docs/recording.md,
docs/recording_failures.md.
"""
from __future__ import annotations

import importlib
import json
import sys
from collections import Counter
from functools import partial
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile

from ivhm_bag import bag
from ivhm_common import bus, bus_msgs
from ivhm_common.node_support import (COUNTS_PERIOD_S, JsonFile, diagnostic_array,
                                      diagnostic_status, periodic_diagnostics, python_heap,
                                      run_node, write_json_atomically)

#: How often (s, steady clock) the recorder closes a chunk older than bag.CHUNK_AGE_S.
CHUNK_CHECK_PERIOD_S = 0.1


def message_class(type_name: str) -> type:
    """The Python class of a ROS type 'pkg/msg/Type'."""
    package, namespace, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{namespace}'), name)


def qos_offer(profile: QoSProfile) -> bag.QosOffer:
    """A QoS profile as the bag's ``offered_qos_profiles`` entry (rmw policy names)."""
    return bag.QosOffer(reliability=profile.reliability.name.lower(),
                        durability=profile.durability.name.lower(),
                        history=profile.history.name.lower(), depth=profile.depth)


def add_records(writer: bag.BagWriter, records: dict) -> None:
    """Write the metadata and attachment records of a ``metadata_file`` document."""
    for name, data in records.get('metadata', {}).items():
        writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
    for attachment in records.get('attachments', []):
        writer.add_attachment(attachment['name'], attachment['media_type'],
                              attachment['text'].encode('utf-8'))


class Recording:
    """A bag of run ``run_id`` being recorded with per-topic received, recorded and
    foreign counts."""

    def __init__(self, writer: bag.BagWriter, topics: tuple[str, ...], run_id: str = ''):
        self.writer = writer
        self.topics = topics
        self.run_id = run_id
        self._run = bus_msgs.run_prefix(run_id)
        self.received: Counter[str] = Counter()
        #: Samples of another run, per topic (never recorded).
        self.foreign: Counter[str] = Counter()
        #: /clock samples waiting for their stamp's own /vehicle/state, by stamp (ns).
        self._clock_pending: dict[int, list[bytes]] = {}
        #: Stamps (ns) of own /vehicle/state samples whose /clock has not come yet.
        self._clock_due: set[int] = set()
        #: Stamps (ns) of the /clock samples recorded, in this flight.
        self._clock_done: set[int] = set()
        #: The newest /clock and /vehicle/state stamps (ns): one going back starts a new
        #: flight (a bag replayed in a loop), whose stamps are new again.
        self._newest_ns = {bus.CLOCK.name: -1, bus.VEHICLE_STATE.name: -1}
        #: The newest stamp received (ns): the recorder's own vehicle time.
        self.newest_ns = 0
        #: Messages without a readable stamp (received, never recorded).
        self.rejected = 0

    def add(self, topic: str, cdr: bytes) -> None:
        """Record one message of this run stamped with its own header.stamp (or
        Clock.clock); raises BagError, after counting it as received and rejected, for a
        message without a readable stamp. Once the bag has failed, only counts it as
        received. A message of another run is only counted as foreign."""
        if topic == bus.CLOCK.name:
            self._add_clock(cdr)
            return
        if not self._own(cdr):
            self.foreign[topic] += 1
            return
        stamp_ns = self._write(topic, cdr)
        if topic == bus.VEHICLE_STATE.name:
            self._new_flight_at(topic, stamp_ns)
            pending = self._clock_pending.pop(stamp_ns, [])
            if pending:
                self._write(bus.CLOCK.name, pending[0])
                self._clock_done.add(stamp_ns)
                self.foreign[bus.CLOCK.name] += len(pending) - 1
            elif stamp_ns not in self._clock_done:
                self._clock_due.add(stamp_ns)

    def _own(self, cdr: bytes) -> bool:
        return (cdr.startswith(self._run, bus_msgs.HEADER_RUN_AT)
                or bus_msgs.run_id_of(cdr) == self.run_id)

    def _add_clock(self, cdr: bytes) -> None:
        try:
            stamp_ns = bag.cdr_stamp_ns(cdr)
        except bag.BagError:
            self.received[bus.CLOCK.name] += 1
            self.rejected += 1
            raise
        self._new_flight_at(bus.CLOCK.name, stamp_ns)
        if stamp_ns in self._clock_done:
            self.foreign[bus.CLOCK.name] += 1
        elif stamp_ns in self._clock_due:
            self._clock_due.discard(stamp_ns)
            self._clock_done.add(stamp_ns)
            self._write(bus.CLOCK.name, cdr)
        else:
            self._clock_pending.setdefault(stamp_ns, []).append(cdr)

    def _new_flight_at(self, topic: str, stamp_ns: int) -> None:
        if stamp_ns < self._newest_ns[topic]:
            self._clock_done.clear()
            self._clock_due.clear()
        self._newest_ns[topic] = stamp_ns

    def _write(self, topic: str, cdr: bytes) -> int:
        """Count one message of this run as received and record it; its stamp (ns)."""
        self.received[topic] += 1
        try:
            stamp_ns = bag.cdr_stamp_ns(cdr)
            self.newest_ns = max(self.newest_ns, stamp_ns)
            if self.writer.failure is None:
                self.writer.write(topic, stamp_ns, cdr)
        except bag.BagError:
            self.rejected += 1
            raise
        return stamp_ns

    def counts(self) -> dict[str, object]:
        """``{topic: {"received": n, "recorded": n}}`` for every topic, and ``"recording"``
        once the bag has failed."""
        foreign = self.foreign + Counter(
            {bus.CLOCK.name: sum(map(len, self._clock_pending.values()))})
        counts: dict[str, object] = {
            t: {'received': self.received[t], 'recorded': self.writer.counts[t],
                'foreign': foreign[t]}
            for t in self.topics}
        failure = self.writer.failure
        if failure is not None:
            counts['recording'] = {
                'complete': False, 'reason': failure.reason, 'bytes': failure.bytes_kept,
                'until_s': self.until_s(),
                'last_s': {t: ns / 1e9 for t, ns in failure.last_ns.items()}}
        return counts

    def until_s(self) -> float | None:
        """Vehicle time (s) up to which a failed bag holds the vehicle bus, from which a
        replay computes everything else again: the last stamp of the bus topic that got
        least far; None if one has nothing. /clock does not count: a replay needs none, and
        at full speed it reaches the recorder later than the samples. (At full speed the health nodes' outputs trail the bus by many
        seconds of stamps: the counts' ``last_s`` has every topic's.)"""
        last_ns = self.writer.failure.last_ns
        samples = [t.name for t in bus.BUS_TOPICS if t is not bus.CLOCK]
        if any(name not in last_ns for name in samples):
            return None
        return min(last_ns[name] for name in samples) / 1e9

    def failure_line(self) -> str:
        """What a failed bag kept, in one line."""
        failure, until_s = self.writer.failure, self.until_s()
        kept = ('no complete vehicle bus' if until_s is None else
                f'{sum(failure.counts.values())} messages, the vehicle bus up to t = '
                f'{until_s:.1f} s')
        return (f'recording stopped: cannot write {self.writer.path}: {failure.reason}; the '
                f'bag keeps {failure.bytes_kept} bytes, {kept}; the flight goes on unrecorded')

    def close(self) -> None:
        """Complete the bag, then write the final counts (or say in one line on stderr that
        they could not be written)."""
        self.writer.close()
        try:
            write_json_atomically(bag.counts_path(self.writer.path), self.counts())
        except OSError as err:
            print(f'[ERROR] [recorder]: cannot write {bag.counts_path(self.writer.path)}: '
                  f'{err.strerror}', file=sys.stderr, flush=True)


class RecorderNode(Node):
    """Records bus.ALL_TOPICS with the contract QoS to the bag named by ``output``."""

    def __init__(self) -> None:
        super().__init__(bus.NODE_NAMES['recorder'])
        output = self.declare_parameter('output', 'flight.mcap').value
        status_period_s = self.declare_parameter('status_period_s', 1.0).value
        metadata_file = self.declare_parameter('metadata_file', '').value
        reserve_bytes = self.declare_parameter('reserve_bytes', bag.RESERVE_BYTES).value
        writer = bag.BagWriter(output, reserve_bytes=reserve_bytes)
        if writer.reserve_error:
            self.get_logger().warning(f'no disk space set aside: {writer.reserve_error}')
        self._failure_reported = False
        if metadata_file:
            add_records(writer, json.loads(Path(metadata_file).read_text(encoding='utf-8')))
        run_id = self.declare_parameter('run_id', '').value
        self._recording = Recording(writer, tuple(t.name for t in bus.ALL_TOPICS), run_id)
        for topic in bus.ALL_TOPICS:
            qos = bus_msgs.qos_for(topic)
            writer.add_topic(topic.name, topic.type, [qos_offer(qos)])
            self.create_subscription(message_class(topic.type), topic.name,
                                     partial(self._on_message, topic.name), qos, raw=True)
        # Wall clock: the status must flow before the first /clock and after the last one.
        self._status_pub = periodic_diagnostics(self, self._publish_status, status_period_s)
        counts_out = JsonFile(bag.counts_path(output))
        self.create_timer(COUNTS_PERIOD_S,
                          lambda: counts_out.write({**self._recording.counts(), **python_heap()},
                                                   self.get_logger()),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        # A chunk open longer than bag.CHUNK_AGE_S is written out even while the bus is slow
        # or paused: a SIGKILLed recorder loses at most ~CHUNK_AGE_S + this period.
        self.create_timer(CHUNK_CHECK_PERIOD_S, self._close_old_chunk,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._report_failure()
        self.get_logger().info(f'recording {len(bus.ALL_TOPICS)} topics to {output}')

    def _on_message(self, topic: str, cdr: bytes) -> None:
        try:
            self._recording.add(topic, cdr)
        except bag.BagError as err:
            self.get_logger().warning(f'{topic}: message not recorded: {err}',
                                      throttle_duration_sec=5.0)
        if self._recording.writer.failure is not None and not self._failure_reported:
            self._report_failure()

    def _close_old_chunk(self) -> None:
        self._recording.writer.close_old_chunk()
        self._report_failure()

    def _report_failure(self) -> None:
        """Say once, on stderr and /diagnostics, that the bag has failed (if it has)."""
        if self._recording.writer.failure is None or self._failure_reported:
            return
        self._failure_reported = True
        self.get_logger().error(self._recording.failure_line())
        self._publish_status()

    def _publish_status(self) -> None:
        writer, rejected = self._recording.writer, self._recording.rejected
        recorded = writer.counts
        values: dict[str, object] = {t: recorded[t] for t in self._recording.topics}
        values.update({f'foreign{t}': n for t, n in sorted(self._recording.foreign.items())})
        if writer.failure is not None:
            level, message = 'ERROR', self._recording.failure_line()
            until_s = self._recording.until_s()
            values.update(bytes_kept=writer.failure.bytes_kept,
                          until_s='' if until_s is None else until_s)
        else:
            level = 'WARN' if rejected else 'OK'
            message = f'{sum(recorded.values())} messages recorded, {rejected} rejected'
        status = diagnostic_status(name=self.get_name(), hardware_id=str(writer.path),
                                   level=level, message=message, values=values)
        self._status_pub.publish(diagnostic_array(self._recording.newest_ns, [status],
                                                  self._recording.run_id))

    def destroy_node(self) -> None:
        """Close the bag and write the counts before the node goes (SIGINT path; the
        context is already shut down, so nothing more is logged to /rosout, and a bag
        that fails only now is reported on stderr alone)."""
        self._recording.close()
        if self._recording.writer.failure is not None and not self._failure_reported:
            print(f'[ERROR] [{self.get_name()}]: {self._recording.failure_line()}',
                  file=sys.stderr, flush=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(RecorderNode, args, stop_between_callbacks=True)


if __name__ == '__main__':
    main()
