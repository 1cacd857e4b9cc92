"""A synthetic health monitor (tests/e2e/test_synthetic_monitor.py writes its record).
The simulator does not know its fault, so it carries its own plant: at sample k its
residual is r = -s_k f + n_k, s_k its signature (rad/s per percent), f the ``fault_pct``
parameter (percent), n_k white noise of ``noise_sigma`` drawn from (``seed``, k): the
same value offline and in the node."""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState

from ivhm_common import bus, monitors
from ivhm_common.bus_msgs import JointStateCdr, qos_for
from ivhm_common.node_support import CountingNode, run_node

#: The record's name: its node, its topics and its channel are looked up by it.
NAME = 'synthetic_hm'


def plant(k: np.ndarray, fault_pct: float, noise_sigma: float, seed: int
          ) -> tuple[np.ndarray, np.ndarray]:
    """Residual and signature (rad/s, rad/s per percent) at samples k."""
    t_s = np.asarray(k, dtype=float) * bus.SAMPLE_INTERVAL_S
    signature = 1e-3 * (1.0 + 0.5 * np.sin(t_s / 30.0))
    noise = np.array([np.random.default_rng([seed, int(j)]).normal() for j in np.atleast_1d(k)])
    return -signature * fault_pct + noise_sigma * noise.reshape(np.shape(k)), signature


def _plant_parameters(parameters) -> tuple[float, float, int]:
    return (float(parameters['fault_pct']), float(parameters['noise_sigma']),
            int(parameters['seed']))


def offline_synthetic(t, bus_values, parameters) -> monitors.FlightOutput:
    """The record's offline core: the plant at every stamp of the flight."""
    k = np.rint(np.asarray(t) / bus.SAMPLE_INTERVAL_S).astype(int)
    r, s = plant(k, *_plant_parameters(parameters))
    return monitors.FlightOutput(samples=monitors.Samples(r[:, None], s[:, None, None]))


class SyntheticHealthNode(CountingNode):
    """The plant's residual and signature at the stamp of every /vehicle/state sample."""

    def __init__(self):
        super().__init__(NAME)
        self._topics = next(t for t in bus.MONITOR_TOPICS if t.monitor.name == NAME)
        self._plant = _plant_parameters(
            {key: self.declare_parameter(key, value).value
             for key, value in self._topics.monitor.parameters.items()})
        self._state_cdr = JointStateCdr(bus.VEHICLE_STATE.channels, self.run_id)
        residual, signature = self._topics.residual, self._topics.signature
        self._residual_cdr = JointStateCdr(residual.channels, self.run_id)
        self._signature_cdr = JointStateCdr(signature.channels, self.run_id)
        self._residual_pub = self.create_publisher(JointState, residual.name, qos_for(residual))
        self._signature_pub = self.create_publisher(
            JointState, signature.name, qos_for(signature))
        self.subscribe_when_matched(
            [self._residual_pub, self._signature_pub],
            lambda: self.create_subscription(JointState, bus.VEHICLE_STATE.name, self._on_state,
                                             qos_for(bus.VEHICLE_STATE), raw=True))

    def _on_state(self, cdr: bytes) -> None:
        if self.take_sample(bus.VEHICLE_STATE.name, self._state_cdr, cdr) is None:
            return
        stamp_ns = self._state_cdr.stamp_ns(cdr)
        k = round(stamp_ns / (bus.SAMPLE_INTERVAL_S * 1e9))
        r, s = plant(np.array([k]), *self._plant)
        self.publish_counted(self._residual_pub, self._residual_cdr.encode(stamp_ns, [r[0]]))
        self.publish_counted(self._signature_pub, self._signature_cdr.encode(stamp_ns, [s[0]]))


def main(args: list[str] | None = None) -> None:
    run_node(SyntheticHealthNode, args)


if __name__ == '__main__':
    main()
