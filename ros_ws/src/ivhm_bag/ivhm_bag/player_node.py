"""Bag player node: publishes the recorded vehicle bus of a flight, byte for byte, in stamp
order, for ``ivhm replay``; the publishing is :class:`ivhm_common.bus_source.BusSource`'s.
Order, partly readable bags and its counts file: docs/recording.md.
"""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

from ivhm_bag import bag
from ivhm_bag.playback import bus_messages, flight_facts, original_summary
from ivhm_common import bus
from ivhm_common.bus_source import BusSource, FlightStopped
from ivhm_common.node_support import CountingNode, run_node

class PlayerNode(CountingNode):
    """Replays the bus topics of the bag named by the ``bag`` parameter."""

    def __init__(self) -> None:
        super().__init__(bus.NODE_NAMES['replay'])
        self.bag_file = Path(self.declare_parameter('bag', '').value)
        self.rate = self.declare_parameter('rate', 0.0).value
        # Per bus topic (state, accel, servo): subscriptions to wait for before the first sample.
        expected = list(self.declare_parameter('expected_subscribers', [0, 0, 0]).value)
        self._source = BusSource(self, self.rate, expected,
                                 self.declare_parameter('expected_clock_subscribers', 0).value)

    def read(self) -> tuple[list[bag.BagMessage], list[str]]:
        """The bus messages to replay and what could not be read (logged as warnings)."""
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', bag.BagWarning)   # logged below, per problem
            recording = bag.read_bag(self.bag_file)
        messages = bus_messages(recording)
        span = (f'stamps {messages[0].log_time_ns / 1e9:.1f}..'
                f'{messages[-1].log_time_ns / 1e9:.1f} s' if messages else 'nothing')
        for problem in recording.problems:
            self.get_logger().warning(
                f'{self.bag_file}: {problem}; those messages are lost, replaying the '
                f'{len(messages)} readable bus messages ({span})')
        return messages, list(recording.problems)

    def play(self) -> None:
        messages, problems = self.read()
        self._source.start()
        self.get_logger().info(f'replay of {self.bag_file}: {len(messages)} bus messages, '
                               f'rate {self.rate:g}')
        played = 0
        try:
            for message in messages:
                self._source.publish(message.topic, message.data, message.log_time_ns / 1e9)
                played += 1
        except FlightStopped as stopped:   # what was published still goes out, below
            self.get_logger().info(str(stopped))
        self._source.wait_for_acks()
        last_stamp_s = messages[played - 1].log_time_ns / 1e9 if played else None
        self.counts_extra = {
            'bag': str(self.bag_file), 'duration_s': last_stamp_s or 0.0,
            **flight_facts(original_summary(self.bag_file), last_stamp_s),
            'bag_problems': problems, 'wall_s': self._source.wall_s}
        self.get_logger().info(f'replay done: {sum(self.published.values())} messages '
                               f'in {self._source.wall_s:.1f} s')


def main(args=None):
    try:
        run_node(PlayerNode, args, body=PlayerNode.play)
    except bag.BagError as bad:
        print(f'error: {bad}', file=sys.stderr)
        sys.exit(2)


if __name__ == '__main__':
    main()
