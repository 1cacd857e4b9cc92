"""The live view's channels (what ``run --live`` / ``replay --live`` serve to Foxglove) and
the shipped Foxglove layout. ROS-free: :mod:`ivhm_bag.live_node` feeds it the decoded
samples; :data:`SOURCES` says which ROS topics each channel needs. docs/live_view.md.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from ivhm_common import bus

FAULT_BAND_TOPIC = '/live/fault_band'
ALERT_TOPIC = '/live/alerts'
#: The mirrored topics: every JointState topic of the contract.
MIRRORED: tuple[bus.Topic, ...] = tuple(t for t in bus.ALL_TOPICS if t.type == bus.JOINT_STATE)
#: Foxglove channel -> the ROS topics it is made from.
SOURCES: dict[str, tuple[str, ...]] = {
    **{t.name: (t.name,) for t in MIRRORED},
    FAULT_BAND_TOPIC: (bus.FAULT_ESTIMATE.name, bus.FAULT_SIGMA.name),
    ALERT_TOPIC: (bus.FAULT_UPDATE.name,),
}
#: The names of the alert levels as foxglove.LogLevel members.
LOG_LEVELS = {'OK': 'Info', 'WARN': 'Warning', 'ERROR': 'Error'}
DEFAULT_PORT = 8765


def json_schema(topic: bus.Topic) -> dict:
    """The JSON schema of a mirrored topic's messages."""
    number = {'type': 'number'}
    return {'type': 'object', 'title': topic.name,
            'properties': {'t': number, **{c: number for c in topic.channels}}}


BAND_SCHEMA = {'type': 'object', 'title': FAULT_BAND_TOPIC, 'properties': {
    f: {'type': 'object', 'properties': {k: {'type': 'number'}
                                         for k in ('estimate', 'sigma', 'lower', 'upper')}}
    for f in bus.FAULTS}}


def sample_message(stamp_s: float, names: Sequence[str], values: Sequence[float]) -> dict:
    """The JSON message of one JointState sample."""
    return {'t': stamp_s, **{name: float(v) for name, v in zip(names, values)}}


class FaultBands:
    """Joins each update's estimate and sigma (same stamp) into band messages."""

    def __init__(self):
        self._pending: dict[int, dict[str, dict[str, float]]] = {}

    def add(self, topic: str, stamp_ns: int, values: Mapping[str, float]) -> dict | None:
        """Take an estimate or sigma message; returns the band message once both parts of
        the update ``stamp_ns`` are in."""
        parts = self._pending.setdefault(stamp_ns, {})
        parts[topic] = dict(values)
        if len(parts) < 2:
            return None
        del self._pending[stamp_ns]
        estimate, sigma = parts[bus.FAULT_ESTIMATE.name], parts[bus.FAULT_SIGMA.name]
        return {f: {'estimate': estimate[f], 'sigma': sigma[f],
                    'lower': estimate[f] - sigma[f], 'upper': estimate[f] + sigma[f]}
                for f in bus.FAULTS if f in estimate and f in sigma}


class AlertChanges:
    """The alert-level changes of successive /ivhm/fault_update messages, as
    (fault, level, text) for log messages."""

    def __init__(self):
        self._levels = dict.fromkeys(bus.ALERTS, 'OK')

    def add(self, stamp_s: float, values: Mapping[str, float]) -> list[tuple[str, str, str]]:
        facts = bus.decode_fault_update(values)
        changes = []
        for fault, level in facts['alerts'].items():
            if level != self._levels[fault]:
                text = f'{fault} {self._levels[fault]} -> {level} at the update of t = {stamp_s:.1f} s'
                if fault == bus.UNMODELED_ANOMALY and facts['unexplained']:
                    text += f': {", ".join(facts["unexplained"])} not explained'
                changes.append((fault, level, text))
                self._levels[fault] = level
        return changes


def layout():
    """The Foxglove layout of the live view (foxglove.layouts.Layout): tabs like the
    paper's Fig. 6 (estimates with 1-sigma bands, and the alerts log), our Fig. 7 (the
    prognosis), Fig. 3 (residuals) and Fig. 2 (vehicle bus and thrust)."""
    import foxglove.layouts as fl

    def plot(title: str, series: list) -> object:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=series, show_legend=True, legend_display='top'))

    def channel_plot(topic: bus.Topic, channel: str) -> object:
        return plot(f'{channel} ({bus.UNITS.get(channel, "")})',
                    [fl.PlotSeries(value=f'{topic.name}.{channel}', label=channel)])

    def grid(panels: list, columns: int) -> object:
        rows = [panels[k:k + columns] for k in range(0, len(panels), columns)]
        return fl.SplitContainer(direction='column', items=[
            fl.SplitItem(content=fl.SplitContainer(direction='row', items=[
                fl.SplitItem(content=p) for p in row])) for row in rows])

    estimates = [plot(f'{bus.FAULT_LABELS[f]} ({f}, %)', [
        fl.PlotSeries(value=f'{FAULT_BAND_TOPIC}.{f}.estimate', label='estimate',
                      line_interpolation='step', line_size=2),
        fl.PlotSeries(value=f'{FAULT_BAND_TOPIC}.{f}.lower', label='- 1 sigma',
                      line_interpolation='step', line_style='dashed'),
        fl.PlotSeries(value=f'{FAULT_BAND_TOPIC}.{f}.upper', label='+ 1 sigma',
                      line_interpolation='step', line_style='dashed')])
        for f in bus.FAULTS]
    alerts = fl.LogPanel(title='alerts', config=fl.LogConfig(topic_to_render=ALERT_TOPIC))
    fig6 = fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=3, content=grid(estimates, 2)),
        fl.SplitItem(proportion=1, content=alerts)])
    residuals = [channel_plot(t.residual, c) for t in bus.RESIDUAL_MONITOR_TOPICS
                 for c in t.residual.channels]
    bus_panels = ([channel_plot(bus.VEHICLE_STATE, c) for c in bus.STATE_CHANNELS]
                  + [channel_plot(bus.GIMBAL_SERVO, c) for c in bus.SERVO_CHANNELS]
                  + [channel_plot(bus.PROPULSION_THRUST, bus.THRUST)])
    prognosis = [channel_plot(bus.PROGNOSIS, c) for c in (
        'delta_v_margin', 'delta_v_margin_sigma', 'p_orbit', 'advisory', 'cutoff_time',
        'perigee')]
    return fl.Layout(content=fl.TabContainer(tabs=[
        fl.TabItem(title='Fig. 6 estimates and alerts', content=fig6),
        fl.TabItem(title='Fig. 7 prognosis (advisory 0 NOMINAL, 1 MARGIN LOW, '
                         '2 ORBIT NOT REACHABLE)', content=grid(prognosis, 2)),
        fl.TabItem(title='Fig. 3 residuals', content=grid(residuals, 1)),
        fl.TabItem(title='Fig. 2 vehicle bus', content=grid(bus_panels, 3))]))
