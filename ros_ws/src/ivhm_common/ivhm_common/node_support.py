"""What every node shares: the ``main()`` of ros2/examples style, the loop that runs a node's
callbacks (:func:`spin`), /diagnostics status building, and the per-topic sample counts
behind summary.json's ``lost``. Nodes take time from the sample stamps, never from /clock.
Why this loop and these choices: docs/data_path.md.
"""
from __future__ import annotations

import faulthandler
import json
import os
import signal
import sys
import threading
import time
import tracemalloc
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerGuardCondition, SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.waitable import NumberOfEntities

from ivhm_common import bus, lifeline
from ivhm_common.bus_msgs import BadSample, JointStateCdr, qos_for, run_id_of

#: Longest a node's clean-up (counts, destroy, rclpy shutdown) may take before the process
#: dumps its threads' stacks to its log and exits (s): less than the launcher's wait after
#: SIGINT (ivhm_cli.flight.processes.STOP_TIMEOUT_S), so that a DDS teardown that hangs
#: after the node's results are written is seen in the log, not ended by SIGKILL.
TEARDOWN_LIMIT_S = 8.0
#: Period of the health nodes' /diagnostics status (s, steady clock).
DIAGNOSTICS_PERIOD_S = 1.0
#: How often a node checks whether its outputs have matched their subscribers (s).
MATCH_POLL_S = 0.02
#: How often a spinning node rewrites its counts file when the counts changed (s, steady).
COUNTS_PERIOD_S = 0.1
#: Most rounds (one message from each ready subscription) :func:`spin` takes per wake-up,
#: so that subscriptions that never run dry do not starve the node's timers.
MAX_ROUNDS_PER_WAKE = 64

#: With this environment variable set to 1, every node traces its Python heap from
#: start-up (tracemalloc, which slows it) and its counts file states the heap's size,
#: ``python_heap_bytes``: what the soak test looks at for a leak (docs/soak.md).
TRACE_HEAP_VARIABLE = 'IVHM_TRACE_PYTHON_HEAP'

LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


def diagnostic_status(name: str, hardware_id: str, level: str, message: str,
                      values: Mapping[str, object]) -> DiagnosticStatus:
    """A DiagnosticStatus with ``level`` one of OK, WARN, ERROR, STALE."""
    return DiagnosticStatus(
        level=LEVELS[level], name=name, hardware_id=hardware_id, message=message,
        values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def diagnostic_array(stamp_ns: int, statuses: list[DiagnosticStatus],
                     run_id: str = '') -> DiagnosticArray:
    """A DiagnosticArray of run ``run_id`` (its frame_id, bus.RUN_ID_FIELD) stamped
    ``stamp_ns``: the vehicle time of the newest sample the node accepted (0 before the
    first), so that /diagnostics sits in the flight's time line with or without
    use_sim_time."""
    msg = DiagnosticArray(status=statuses)
    msg.header.frame_id = run_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def periodic_diagnostics(node: Node, publish_status: Callable[[], None],
                         period_s: float = DIAGNOSTICS_PERIOD_S) -> Publisher:
    """The /diagnostics publisher of a node, and a timer calling ``publish_status`` every
    ``period_s`` on the steady clock (so it also ticks while sim time stands still)."""
    publisher = node.create_publisher(DiagnosticArray, bus.DIAGNOSTICS.name, qos_for(bus.DIAGNOSTICS))
    node.create_timer(period_s, publish_status,
                      clock=Clock(clock_type=ClockType.STEADY_TIME))
    return publisher


def write_json_atomically(path: str | os.PathLike, data: object) -> None:
    """Write JSON so that a reader never sees a half-written file."""
    target = Path(path)
    scratch = target.with_name(target.name + '.tmp')
    scratch.write_text(json.dumps(data, indent=1) + '\n', encoding='utf-8')
    os.replace(scratch, target)


def python_heap() -> dict[str, int]:
    """``{"python_heap_bytes": n}``, the size of what the Python heap holds now, while
    it is traced (TRACE_HEAP_VARIABLE); empty otherwise."""
    return {'python_heap_bytes': tracemalloc.get_traced_memory()[0]} \
        if tracemalloc.is_tracing() else {}


class JsonFile:
    """A JSON file rewritten (atomically) only when what it holds has changed: the counts
    files that the nodes keep current for the launcher. A write that fails (disk full)
    leaves the last version and is tried again at the next call; ``logger`` hears of it
    (throttled): the node goes on."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._written: object = None

    def write(self, data: object, logger=None) -> None:
        if data == self._written:
            return
        try:
            write_json_atomically(self.path, data)
        except OSError as err:
            if logger is not None:
                logger.warning(f'cannot write {self.path}: {err.strerror}; trying again',
                               throttle_duration_sec=5.0)
            return
        self._written = data


class LineFile:
    """An append-only file of lines (the central node's updates, the prognosis records)
    that loses none: what a write could not take (disk full) is kept, in order, and written
    before the next line and at :meth:`close`; ``logger`` hears of it (throttled). Each
    line is on disk when :meth:`append` returns True (unbuffered)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._file = open(self.path, 'ab', buffering=0)
        self._pending = b''

    def append(self, line: str, logger=None) -> bool:
        self._pending += f'{line}\n'.encode()
        return self._flush(logger)

    def close(self, logger=None) -> bool:
        done = self._flush(logger)
        self._file.close()
        return done

    def _flush(self, logger) -> bool:
        try:
            while self._pending:
                self._pending = self._pending[self._file.write(self._pending):]
        except OSError as err:
            if logger is not None:
                kept = self._pending.count(b'\n')
                logger.warning(f'cannot append to {self.path}: {err.strerror}; '
                               f'{kept} lines kept to try again', throttle_duration_sec=5.0)
            return False
        return True


class CountingNode(Node):
    """A node that counts the samples it publishes and receives, per topic.

    ``run_id`` (a parameter, bus.RUN_ID_FIELD) is the node's run: :meth:`own_sample` drops
    a sample of another run and counts it in ``foreign``, never in ``received``.

    With the ``counts_file`` parameter set, it writes them as JSON, ``{"node": name,
    "pid": process id, "published": {topic: n}, "received": {topic: n}, "foreign": {topic:
    n}, **counts_extra}``
    (and ``python_heap_bytes`` while the heap is traced: :func:`python_heap`), every
    COUNTS_PERIOD_S while they change (if the node spins: the bus source, which does not,
    writes them at the end only) and once more when it is destroyed (also after SIGINT),
    then with ``cpu_s``, the CPU seconds the process used. The file is written between
    callbacks, so a node's received and published counts agree with each other. The launcher compares each subscriber's received count
    with its publisher's published count: while the flight runs, equality everywhere
    means the pipeline has drained; at the end, the difference is what summary.json calls
    lost. A node killed with SIGKILL leaves its last periodic counts behind."""

    def __init__(self, node_name: str):
        super().__init__(node_name)
        self.counts_file: str = self.declare_parameter('counts_file', '').value
        self.run_id: str = self.declare_parameter('run_id', '').value
        self.published: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.foreign: Counter[str] = Counter()
        #: Inputs dropped as bad (undecodable, non-finite), per topic.
        self.bad: Counter[str] = Counter()
        self.counts_extra: dict[str, object] = {}
        if self.counts_file:
            self._counts_out = JsonFile(self.counts_file)
            self.create_timer(COUNTS_PERIOD_S, self._write_counts,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _counts(self) -> dict:
        return {'node': self.get_name(), 'pid': os.getpid(), 'published': dict(self.published),
                'received': dict(self.received), 'foreign': dict(self.foreign),
                **self.counts_extra, **python_heap()}

    def own_sample(self, topic: str, codec: JointStateCdr, cdr: bytes) -> bool:
        """Whether an input sample is of this node's run; one of another run is counted in
        ``foreign`` and logged (throttled), and the caller drops it."""
        if codec.is_own(cdr):
            return True
        self.foreign[topic] += 1
        self.get_logger().warning(
            f'{topic}: sample of another run ({run_id_of(cdr)!r}, this is {self.run_id!r}): '
            f'dropped', throttle_duration_sec=5.0)
        return False

    def take_sample(self, topic: str, codec: JointStateCdr, cdr: bytes
                    ) -> tuple[int, list[float]] | None:
        """An input sample's stamp (ns) and values, None for one to drop: of another run
        (:meth:`own_sample`) or bad (counted in ``bad`` and logged, throttled)."""
        if not self.own_sample(topic, codec, cdr):
            return None
        self.received[topic] += 1
        try:
            values = codec.values(cdr)
        except BadSample as bad:
            self.bad[topic] += 1
            self.get_logger().warning(f'bad {topic} sample: {bad}: dropped',
                                      throttle_duration_sec=1.0)
            return None
        return codec.stamp_ns(cdr), values

    def foreign_values(self) -> dict[str, int]:
        """/diagnostics values: the samples of another run dropped, per topic."""
        return {f'foreign{topic}': n for topic, n in sorted(self.foreign.items())}

    def _write_counts(self) -> None:
        self._counts_out.write(self._counts(), self.get_logger())

    def subscribe_when_matched(self, outputs: Sequence[Publisher],
                               subscribe: Callable[[], None]) -> None:
        """Call ``subscribe`` (which creates the node's input subscriptions) once every
        output has ``output_subscribers`` (a parameter; 0, the default, = at once)
        subscriptions matched.

        A health node publishes as soon as its inputs flow, and its outputs are VOLATILE:
        a sample published before a consumer matched is lost to it (docs/data_path.md).
        As the bus source waits for the input subscriptions, the whole chain is matched
        before the first sample."""
        expected = self.declare_parameter('output_subscribers', 0).value

        def matched() -> bool:
            return all(p.get_subscription_count() >= expected for p in outputs)

        if matched():
            subscribe()
            return

        def poll() -> None:
            if matched():
                self.destroy_timer(timer)
                subscribe()

        timer = self.create_timer(MATCH_POLL_S, poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish_counted(self, publisher: Publisher, msg: object) -> None:
        """Publish ``msg`` (a message or its serialized bytes) and count it."""
        publisher.publish(msg)
        self.published[publisher.topic_name] += 1

    def destroy_node(self) -> None:
        if self.counts_file:
            self.counts_extra['cpu_s'] = time.process_time()
            self._write_counts()
        super().destroy_node()


def spin(node: Node) -> None:
    """Run the node's callbacks until its context shuts down (raises
    ExternalShutdownException then, like rclpy.spin).

    One wait on a wait set of the node's subscriptions, timers, services and waitables per
    wake-up; then every ready timer is called, and the ready subscriptions are taken from
    in rounds of one message each (the order rclpy's executor takes them in: no topic runs
    ahead of the others), up to MAX_ROUNDS_PER_WAKE rounds or until each is empty. rclpy's
    SingleThreadedExecutor instead rebuilds its wait set and wraps the callback in a task
    for each single message. The wait set and ``take_message`` are what
    rclpy.wait_for_message uses. What is neither a subscription nor a timer (the parameter
    services, QoS events) is rare: when one is ready, a SingleThreadedExecutor of the node
    spins once to serve it."""
    context = node.context
    fallback = SingleThreadedExecutor(context=context)
    fallback.add_node(node)
    interrupt = SignalHandlerGuardCondition(context)
    entities = None
    try:
        while context.ok() and not _STOP_REQUESTED.is_set():
            current = (tuple(node.subscriptions), tuple(node.timers), tuple(node.services),
                       tuple(node.waitables))
            if current != entities:   # created or destroyed by a callback
                entities = subscriptions, timers, services, waitables = current
                count = NumberOfEntities(len(subscriptions), 1, len(timers), 0, len(services))
                for waitable in waitables:
                    count += waitable.get_num_entities()
                wait_set = _rclpy.WaitSet(
                    count.num_subscriptions, count.num_guard_conditions, count.num_timers,
                    count.num_clients, count.num_services, count.num_events, context.handle)
                with_info = [s._callback_type is Subscription.CallbackType.WithMessageInfo
                             for s in subscriptions]
            wait_set.clear_entities()
            for subscription in subscriptions:
                wait_set.add_subscription(subscription.handle)
            for timer in timers:
                wait_set.add_timer(timer.handle)
            for service in services:
                wait_set.add_service(service.handle)
            for waitable in waitables:
                waitable.add_to_wait_set(wait_set)
            wait_set.add_guard_condition(interrupt.handle)
            wait_set.wait(_WAIT_TIMEOUT_NS)
            if not context.ok() or _STOP_REQUESTED.is_set():
                raise ExternalShutdownException()
            ready = wait_set.get_ready_entities('timer')
            for timer in timers:
                if (timer.handle.pointer in ready and timer.handle.is_timer_ready()
                        and not timer.is_canceled()):
                    timer.handle.call_timer()
                    timer.callback()
            ready = wait_set.get_ready_entities('subscription')
            takers = [(s, info) for s, info in zip(subscriptions, with_info)
                      if s.handle.pointer in ready]
            for _ in range(MAX_ROUNDS_PER_WAKE):
                if not takers:
                    break
                takers = [(s, info) for s, info in takers if _take_one(s, info)]
            if (wait_set.get_ready_entities('service')
                    or any(w.is_ready(wait_set) for w in waitables)):
                fallback.spin_once(timeout_sec=0.0)
    finally:
        fallback.remove_node(node)
        # Neither the SIGINT guard condition nor the executor is destroyed here: after a
        # Ctrl-C rclpy's signal thread may still be triggering the guard conditions it has
        # registered, and destroying one under it crashed the process (SIGSEGV at exit).
        # They go with the node, once rclpy has shut down.
        node.__dict__.setdefault('_spin_entities', []).extend((interrupt, fallback))


def _take_one(subscription: Subscription, with_info: bool) -> bool:
    """Take one message of the subscription and call its callback; False if none was
    waiting."""
    taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    if taken is None:
        return False
    subscription.callback(*(taken if with_info else taken[:1]))
    return True


#: Set by a SIGINT or SIGTERM of a node run with ``stop_between_callbacks``.
_STOP_REQUESTED = threading.Event()
#: How long one wait of :func:`spin` may block: the longest a stop request waits.
_WAIT_TIMEOUT_NS = 100_000_000


def _request_stop(signum: int, frame: object) -> None:
    _STOP_REQUESTED.set()


def run_node(make_node: Callable[[], Node], args: list[str] | None = None,
             body: Callable[[Node], None] = spin, stop_between_callbacks: bool = False) -> None:
    """Run one node (by default: spin it) until done, SIGINT or an external shutdown, then
    clean up (ros2/examples); a node started by a launcher stops itself when the launcher
    is gone (:mod:`ivhm_common.lifeline`). With ``stop_between_callbacks`` (the recorder) SIGINT and
    SIGTERM only ask :func:`spin` to stop after the callback in progress, instead of
    rclpy's KeyboardInterrupt, which can land in the middle of a callback (half a chunk
    written, a count ahead of the bag)."""
    if stop_between_callbacks:
        rclpy.init(args=args if args is not None else sys.argv,
                   signal_handler_options=SignalHandlerOptions.NO)
        signal.signal(signal.SIGINT, _request_stop)
        signal.signal(signal.SIGTERM, _request_stop)
    else:
        rclpy.init(args=args if args is not None else sys.argv)
    # A node that does not stop shows where it hangs: its stacks in its log on SIGTERM.
    faulthandler.register(signal.SIGTERM, all_threads=True, chain=True)
    if os.environ.get(TRACE_HEAP_VARIABLE) == '1':
        tracemalloc.start()
    lifeline.outlive_launcher()
    node = None
    try:
        node = make_node()
        body(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        faulthandler.dump_traceback_later(TEARDOWN_LIMIT_S, exit=True)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
