"""Simulator node: flies a scenario and publishes /clock and the vehicle bus every 0.1 s of
sim time (stamp = vehicle time since lift-off), through
:class:`ivhm_common.bus_source.BusSource`, then writes its counts file and exits. Pacing,
QoS and why nothing is lost at any rate: docs/data_path.md.
"""
from __future__ import annotations

import sys

from ascent_sim.scenario import ScenarioError, Scenario, load_scenario
from ascent_sim.outcome import flight_outcome
from ascent_sim.simulator import BusSample, simulate
from ivhm_common import bus
from ivhm_common.bus_msgs import JointStateCdr, clock_cdr, seconds_to_ns
from ivhm_common.bus_source import BusSource, FlightStopped
from ivhm_common.node_support import CountingNode, run_node


class AscentSimNode(CountingNode):
    """Publishes the vehicle bus of one simulated flight."""

    def __init__(self):
        super().__init__(bus.NODE_NAMES['ascent_sim'])
        self.scenario_file = self.declare_parameter('scenario', '').value
        self.duration_s = self.declare_parameter('duration', 0.0).value
        self.rate = self.declare_parameter('rate', 0.0).value
        # Per bus topic (state, accel, servo): subscriptions to wait for before lift-off.
        self.expected_subscribers = list(self.declare_parameter('expected_subscribers', [0, 0, 0]).value)
        self._source = BusSource(
            self, self.rate, self.expected_subscribers,
            self.declare_parameter('expected_clock_subscribers', 0).value)
        self._cdr = {topic: JointStateCdr(topic.channels, self.run_id)
                     for topic in (bus.VEHICLE_STATE, bus.VEHICLE_ACCEL, bus.GIMBAL_SERVO)}

    def scenario(self) -> Scenario:
        if not self.scenario_file:
            return Scenario(name='nominal')
        return load_scenario(self.scenario_file)

    def publish_sample(self, sample: BusSample) -> None:
        t_ns = seconds_to_ns(sample.t_s)
        self._source.publish(bus.CLOCK.name, clock_cdr(t_ns), sample.t_s)
        for topic, values in ((bus.VEHICLE_STATE, sample.state), (bus.VEHICLE_ACCEL, sample.accel),
                              (bus.GIMBAL_SERVO, sample.servo)):
            self._source.publish(topic.name, self._cdr[topic].encode(t_ns, values), sample.t_s)

    def fly(self) -> None:
        scenario = self.scenario()
        self._source.start()
        self.get_logger().info(f'lift-off: scenario {scenario.name!r}, rate {self.rate:g}')
        try:
            flight = simulate(scenario, self.duration_s or None, on_sample=self.publish_sample)
        except FlightStopped as stopped:   # the launcher takes the flight's end from the bag
            self.get_logger().info(str(stopped))
            flight = None
        self._source.wait_for_acks()
        if flight is None:
            return
        for event in flight.events:
            self.get_logger().info(event)
        orbit = flight.final_orbit_nmi if flight.cutoff_time_s is not None else None
        self.counts_extra = {
            'scenario': scenario.name, 'duration_s': float(flight.t[-1]),
            'staging_time_s': flight.staging_time_s, 'cutoff_time_s': flight.cutoff_time_s,
            'orbit_nmi': orbit, 'outcome': flight_outcome(flight), 'events': flight.events,
            'wall_s': self._source.wall_s}


def main(args=None):
    try:
        run_node(AscentSimNode, args, body=AscentSimNode.fly)
    except ScenarioError as bad:
        print(f'error: {bad}', file=sys.stderr)
        sys.exit(2)


if __name__ == '__main__':
    main()
