"""What every node of the system shares: the ``main()`` of ros2/examples style and
/diagnostics status building."""
from __future__ import annotations

import sys
from collections.abc import Callable, Mapping

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher

from ascent_sim import bus
from ascent_sim.bus_msgs import qos_for

#: Period of the health nodes' /diagnostics status (s, steady clock).
DIAGNOSTICS_PERIOD_S = 1.0

LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


def diagnostic_status(name: str, hardware_id: str, level: str, message: str,
                      values: Mapping[str, object]) -> DiagnosticStatus:
    """A DiagnosticStatus with ``level`` one of OK, WARN, ERROR, STALE."""
    return DiagnosticStatus(
        level=LEVELS[level], name=name, hardware_id=hardware_id, message=message,
        values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def diagnostic_array(node: Node, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    """A DiagnosticArray stamped with the node's clock (sim time under use_sim_time)."""
    msg = DiagnosticArray(status=statuses)
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg


def periodic_diagnostics(node: Node, publish_status: Callable[[], None]) -> Publisher:
    """The /diagnostics publisher of a node, and a timer calling ``publish_status`` every
    DIAGNOSTICS_PERIOD_S on the steady clock (so it also ticks while sim time stands still)."""
    publisher = node.create_publisher(DiagnosticArray, bus.DIAGNOSTICS.name, qos_for(bus.DIAGNOSTICS))
    node.create_timer(DIAGNOSTICS_PERIOD_S, publish_status,
                      clock=Clock(clock_type=ClockType.STEADY_TIME))
    return publisher


def run_node(make_node: Callable[[], Node], args: list[str] | None = None,
             body: Callable[[Node], None] = rclpy.spin) -> None:
    """Run one node (by default: spin it) until done, SIGINT or an external shutdown, then
    clean up (ros2/examples)."""
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        node = make_node()
        body(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
