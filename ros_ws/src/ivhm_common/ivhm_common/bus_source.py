"""What the two sources of the vehicle bus share: the simulator (:mod:`sim_node`) and the bag
player (:mod:`player_node`) publish /clock and the bus topics the same way (QoS, the wait
for subscribers, pacing, progress lines, the final acknowledgement wait, SIGINT).
docs/data_path.md, "The bus sources".
"""
from __future__ import annotations

import signal
import time
from collections.abc import Sequence

from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ivhm_common import bus
from ivhm_common.bus_msgs import qos_for
from ivhm_common.node_support import CountingNode

#: Longest wait for the expected subscriptions to match (s).
MATCH_TIMEOUT_S = 60.0
#: Longest wait, per topic, for the subscribers' acknowledgements at the end (s).
ACK_TIMEOUT_S = 30.0
#: /clock samples between two 'flight time' log lines (10 s of stamps at 10 Hz).
PROGRESS_SAMPLES = 100


class FlightStopped(Exception):
    """SIGINT during the flight: no more samples go out."""


class BusSource:
    """The bus publishers of a source node and its pacing."""

    def __init__(self, node: CountingNode, rate: float, expected_subscribers: Sequence[int],
                 expected_clock_subscribers: int = 0):
        """``expected_subscribers``: per bus topic except /clock (state, accel, servo);
        ``expected_clock_subscribers``: those of /clock (the recorder's, and one per node
        keeping sim time)."""
        self._node = node
        self.rate = float(rate)
        self.expected_subscribers = list(expected_subscribers)
        self.expected_clock_subscribers = int(expected_clock_subscribers)
        self.publishers = {
            topic.name: node.create_publisher(Clock if topic is bus.CLOCK else JointState,
                                              topic.name, qos_for(topic))
            for topic in bus.BUS_TOPICS}
        self._wall_start: float | None = None
        self._first_stamp_s: float | None = None
        self._stop_requested = False

    def start(self) -> None:
        """Wait for the expected subscriptions, then start the pacing clock."""
        data_publishers = [self.publishers[t.name] for t in bus.BUS_TOPICS if t is not bus.CLOCK]
        expected = [*zip(data_publishers, self.expected_subscribers),
                    (self.publishers[bus.CLOCK.name], self.expected_clock_subscribers)]
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while not all(pub.get_subscription_count() >= n for pub, n in expected):
            if time.monotonic() > deadline:
                raise RuntimeError(f'subscribers did not match within {MATCH_TIMEOUT_S:.0f} s')
            time.sleep(0.05)
        self._wall_start = time.monotonic()
        # Replaces rclpy's handler (which would shut the context down mid-flight).
        signal.signal(signal.SIGINT, self._request_stop)

    def _request_stop(self, signum: int, frame: object) -> None:
        self._stop_requested = True

    @property
    def wall_s(self) -> float:
        """Wall time since start()."""
        return 0.0 if self._wall_start is None else time.monotonic() - self._wall_start

    def pace(self, t_s: float) -> None:
        """Sleep until sample stamp ``t_s`` is due (nothing at rate 0)."""
        if self._first_stamp_s is None:
            self._first_stamp_s = t_s
        if self.rate > 0.0 and self._wall_start is not None:
            lag = self._wall_start + (t_s - self._first_stamp_s) / self.rate - time.monotonic()
            if lag > 0.0:
                time.sleep(lag)

    def publish(self, topic: str, msg: object, t_s: float) -> None:
        """Publish one message (ROS message or CDR bytes) of stamp ``t_s`` when it is due;
        FlightStopped once SIGINT came, at a /clock message only: a sample's messages go
        out whole (the recorder keeps a /clock only with its stamp's /vehicle/state)."""
        if self._stop_requested and topic == bus.CLOCK.name:
            raise FlightStopped(f'flight stopped by SIGINT before stamp {t_s:.1f} s')
        self.pace(t_s)
        self._node.publish_counted(self.publishers[topic], msg)
        if topic == bus.CLOCK.name and self._node.published[topic] % PROGRESS_SAMPLES == 0:
            self._node.get_logger().info(f'flight time {t_s:7.1f} s')

    def wait_for_acks(self) -> None:
        """Block until every matched subscriber has acknowledged every sample."""
        for name, pub in self.publishers.items():
            if not pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S)):
                raise RuntimeError(f'{name}: subscribers did not acknowledge within '
                                   f'{ACK_TIMEOUT_S:.0f} s')
