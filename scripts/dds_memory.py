"""Memory of a minimal rclpy publisher and subscriber pair with the bus contract's QoS and
the nodes' own spin loop: RSS and malloc's in-use bytes of both sides as messages flow,
one JSON line per report, on a ROS domain of its own.

The commands and the figures: docs/soak.md.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import subprocess
import sys
import time
from pathlib import Path


TOPIC = '/dds_memory'


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks', 'uordblks',
        'fordblks', 'keepcost')]


def memory() -> dict[str, int]:
    """VmRSS and glibc's mallinfo2 (every arena): bytes in use and free in the arenas."""
    libc = ctypes.CDLL('libc.so.6')
    libc.mallinfo2.restype = _MallInfo2
    info = libc.mallinfo2()
    rss_kb = next(int(line.split()[1]) for line in Path('/proc/self/status').read_text().splitlines()
                  if line.startswith('VmRSS:'))
    return {'rss_kb': rss_kb, 'malloc_used_kb': info.uordblks // 1024,
            'malloc_free_kb': info.fordblks // 1024}


def report(side: str, messages: int, **extra: object) -> None:
    print(json.dumps({'side': side, 'messages': messages, **extra, **memory()}), flush=True)


def subscriber(args: argparse.Namespace) -> None:
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from ivhm_common.bus_msgs import BUS_QOS
    from ivhm_common.node_support import run_node

    class Subscriber(Node):
        def __init__(self) -> None:
            super().__init__('dds_memory_subscriber')
            self.received = 0
            self.create_subscription(JointState, TOPIC, self._on_message, BUS_QOS, raw=True)

        def _on_message(self, cdr: bytes) -> None:
            end = time.perf_counter() + args.work_us * 1e-6
            while time.perf_counter() < end:
                pass
            self.received += 1
            if self.received % args.every == 0:
                report('subscriber', self.received)
            if self.received == args.messages:
                raise KeyboardInterrupt   # run_node's way out

    run_node(Subscriber, [])


def publisher(args: argparse.Namespace) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    from ivhm_common import bus
    from ivhm_common.bus_msgs import BUS_QOS, JointStateCdr

    rclpy.init(args=[])
    node = rclpy.create_node('dds_memory_publisher')
    pub = node.create_publisher(JointState, TOPIC, BUS_QOS)
    codec = JointStateCdr(bus.STATE_CHANNELS)
    while pub.get_subscription_count() < 1:
        time.sleep(0.05)
    sent = 0

    def send() -> None:
        nonlocal sent
        pub.publish(codec.encode(sent * 100_000_000, [float(sent)] * len(bus.STATE_CHANNELS)))
        sent += 1

    if args.mode == 'bursts':
        for size in args.bursts:
            for _ in range(size):
                send()
            pub.wait_for_all_acked()
            report('publisher', sent, burst=size)
    else:
        start = time.monotonic()
        while sent < args.messages:
            for _ in range(max(1, round(args.rate / 100))):
                send()
                if sent % args.every == 0:
                    report('publisher', sent)
            time.sleep(max(0.0, start + sent / args.rate - time.monotonic()))
        pub.wait_for_all_acked()
    node.destroy_node()
    rclpy.try_shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('mode', choices=('paced', 'bursts'),
                        help='paced: sent at --rate, which the subscriber keeps up with; '
                             'bursts: each burst sent at once, then acknowledged in full '
                             'by a subscriber spending --work-us on each message')
    parser.add_argument('--messages', type=int, default=200_000)
    parser.add_argument('--rate', type=float, default=4000.0, help='messages per second (paced)')
    parser.add_argument('--bursts', type=lambda s: [int(b) for b in s.split(',')],
                        default=[2000, 4000, 2000, 6000, 2000, 8000, 2000, 8000, 2000, 9000, 2000])
    parser.add_argument('--work-us', type=float, default=None,
                        help='subscriber CPU per message (default: 0 paced, 100 bursts)')
    parser.add_argument('--every', type=int, default=None, help='report every N messages')
    parser.add_argument('--side', choices=('publisher', 'subscriber'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mode == 'bursts':
        args.messages = sum(args.bursts)
    args.work_us = args.work_us if args.work_us is not None else (100.0 if args.mode == 'bursts' else 0.0)
    args.every = args.every or (2000 if args.mode == 'bursts' else 50_000)
    if args.side == 'subscriber':
        subscriber(args)
    elif args.side == 'publisher':
        publisher(args)
    else:
        from ivhm_cli.flight import processes
        with processes.allocate_domain() as lease:
            env = processes.node_env(lease.domain_id)
            command = [sys.executable, __file__, *sys.argv[1:]]
            sub = subprocess.Popen([*command, '--side', 'subscriber'], env=env)
            subprocess.run([*command, '--side', 'publisher'], env=env, check=True)
            sub.wait()


if __name__ == '__main__':
    main()
