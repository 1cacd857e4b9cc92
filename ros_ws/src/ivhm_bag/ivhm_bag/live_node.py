"""The live view node: a Foxglove WebSocket server (``foxglove-sdk``) serving a flight as it
runs, with :mod:`ivhm_bag.live`'s channels. Why it never slows or loses the flight:
docs/live_view.md.
"""
from __future__ import annotations

import json
import time
from functools import partial

import foxglove
from foxglove import Schema
from foxglove.channels import LogChannel
from foxglove.messages import Log, LogLevel, Timestamp
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ivhm_bag import live
from ivhm_common import bus
from ivhm_common.bus_msgs import qos_for, time_to_ns
from ivhm_common.node_support import run_node

#: How often (s, steady clock) the node matches its ROS subscriptions to the clients'.
SUBSCRIBE_POLL_S = 0.1
#: The live copy of a bus topic: best effort, a few samples deep.
LIVE_BUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.BEST_EFFORT)
#: Frames per client kept by the server before it drops the oldest.
MESSAGE_BACKLOG = 1024
TOPICS = {t.name: t for t in live.MIRRORED}


class LiveViewNode(Node):
    """Serves the live view on ``host``:``port``."""

    def __init__(self) -> None:
        super().__init__(bus.NODE_NAMES['live_view'])
        host = self.declare_parameter('host', '127.0.0.1').value
        port = self.declare_parameter('port', live.DEFAULT_PORT).value
        self._min_interval_s = 1.0 / self.declare_parameter('max_rate_hz', 50.0).value
        self._live_channels = {
            t.name: foxglove.Channel(t.name, message_encoding='json', schema=Schema(
                name=t.name, encoding='jsonschema',
                data=json.dumps(live.json_schema(t)).encode()))
            for t in live.MIRRORED}
        self._live_channels[live.FAULT_BAND_TOPIC] = foxglove.Channel(
            live.FAULT_BAND_TOPIC, message_encoding='json', schema=Schema(
                name=live.FAULT_BAND_TOPIC, encoding='jsonschema',
                data=json.dumps(live.BAND_SCHEMA).encode()))
        self._live_channels[live.ALERT_TOPIC] = LogChannel(live.ALERT_TOPIC)
        self._bands = live.FaultBands()
        self._alerts = live.AlertChanges()
        self._live_subscriptions: dict[str, object] = {}
        self._last_forward_s: dict[str, float] = {}
        self._server = foxglove.start_server(name='ivhm', host=host, port=port,
                                             message_backlog_size=MESSAGE_BACKLOG)
        self.create_timer(SUBSCRIBE_POLL_S, self._match_clients,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'live view on ws://{host}:{self._server.port}')

    def _match_clients(self) -> None:
        """Subscribe to the ROS topics some client's channels need, and only to those."""
        wanted = {ros_topic for channel, sources in live.SOURCES.items()
                  if self._live_channels[channel].has_sinks() for ros_topic in sources}
        for name in set(self._live_subscriptions) - wanted:
            self.destroy_subscription(self._live_subscriptions.pop(name))
        for name in wanted - set(self._live_subscriptions):
            topic = TOPICS[name]
            qos = qos_for(topic) if topic.qos == 'latched' else LIVE_BUS_QOS
            self._live_subscriptions[name] = self.create_subscription(
                JointState, name, partial(self._on_sample, name), qos, raw=True)

    def _on_sample(self, name: str, cdr: bytes) -> None:
        if TOPICS[name].qos != 'latched':
            now = time.monotonic()
            if now - self._last_forward_s.get(name, -1e9) < self._min_interval_s:
                return   # a frame dropped: the live view is not the data path
            self._last_forward_s[name] = now
        sample = deserialize_message(cdr, JointState)
        stamp_ns = time_to_ns(sample.header.stamp)
        values = dict(zip(sample.name, sample.position))
        self._live_channels[name].log(live.sample_message(stamp_ns / 1e9, sample.name,
                                                     sample.position), log_time=stamp_ns)
        if name in live.SOURCES[live.FAULT_BAND_TOPIC]:
            band = self._bands.add(name, stamp_ns, values)
            if band is not None:
                self._live_channels[live.FAULT_BAND_TOPIC].log(band, log_time=stamp_ns)
        elif name == bus.FAULT_UPDATE.name:
            for fault, level, text in self._alerts.add(stamp_ns / 1e9, values):
                self._live_channels[live.ALERT_TOPIC].log(
                    Log(timestamp=Timestamp.from_epoch_secs(stamp_ns / 1e9),
                        level=getattr(LogLevel, live.LOG_LEVELS[level]), message=text,
                        name=f'{bus.NODE_NAMES["central_ivhm"]}/{fault}'),
                    log_time=stamp_ns)

    def destroy_node(self) -> None:
        self._server.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(LiveViewNode, args)


if __name__ == '__main__':
    main()
