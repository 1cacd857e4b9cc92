"""``ivhm report BAG``: PNG figures of a recorded flight in the style of the paper's (README,
"The default flight's figures") and report.html (:mod:`ivhm_cli.results.html_report`), all
from the bag (read as far as it can be trusted) but the seeded faults, which only the
scenario knows; matplotlib Figures without pyplot, checked as built (:func:`build_figures`)."""
from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ascent_model.vehicle import EARTH_RADIUS, NAUTICAL_MILE, STAGING_TIME
from ascent_sim.scenario import Scenario
from central_ivhm.estimator import EstimatorConfig
from ivhm_bag.bag import Bag, BagWarning, read_bag
from ivhm_common import bus
from ivhm_common.monitors import signature_channels
from ivhm_cli.results.html_report import write_html
from ivhm_cli.results.provenance import SCENARIO_RECORD
from ivhm_cli.results.report_prognosis import prognosis_figure, true_outcome
from ivhm_cli.results.summary import prognosis_from_bag, updates_from_bag

#: The faults are in percent (the scenario and summary schema); bus.UNITS covers the channels only.
PERCENT = '%'
TIME_LABEL = 'time since lift-off (s)'
#: Legend labels, also how tests find the artists of the Fig. 6 axes.
ESTIMATE_LABEL = 'receding-horizon estimate'
SIGMA_LABEL = 'estimate +- 1 sigma'
UNOBSERVABLE_LABEL = 'not observable in its window: last observable value held'
SEEDED_LABEL = 'seeded fault'
NO_SEEDED_LABEL = 'no seeded fault line: scenario unknown'
#: Fig. 2 panels in the paper's order (state, servo), then what the paper does not plot.
BUS_PANELS: tuple[tuple[bus.Topic, str], ...] = (
    *((bus.VEHICLE_STATE, c) for c in bus.STATE_CHANNELS),
    *((bus.GIMBAL_SERVO, c) for c in reversed(bus.SERVO_CHANNELS)),   # command first, as Fig. 2
    *((bus.VEHICLE_ACCEL, c) for c in bus.ACCEL_CHANNELS),
    (bus.PROPULSION_THRUST, bus.THRUST),
)
RESIDUAL_PANELS: tuple[tuple[bus.Topic, str], ...] = tuple(
    (t.residual, c) for t in bus.RESIDUAL_MONITOR_TOPICS for c in t.residual.channels)
#: Per residual channel: its monitor's topics.
CHANNEL_MONITORS: dict[str, bus.MonitorTopics] = {
    c: t for t in bus.RESIDUAL_MONITOR_TOPICS for c in t.residual.channels}
JOINT_STATE_TOPICS = tuple(t for t in bus.ALL_TOPICS if t.type == bus.JOINT_STATE)
#: A residual or signature panel whose full range exceeds this many times the range of its
#: central 99 % of samples is scaled to the latter (see _fit_bulk).
OUTLIER_RANGE_FACTOR = 3.0
STAGING_STYLE = {'color': 'tab:red', 'linestyle': ':', 'linewidth': 1.2}
DPI = 100


@dataclass(frozen=True)
class Series:
    """One JointState topic of the bag: sample stamps (s) and values per channel."""

    t: np.ndarray
    values: dict[str, np.ndarray]   # NaN where a sample lacks the channel


@dataclass(frozen=True)
class Flight:
    """What the figures are drawn from."""

    bag: Bag
    series: dict[str, Series]       # topic name -> series (every JointState topic)
    updates: list[dict]             # updates_from_bag records, by stamp
    prognosis: list[dict] = field(default_factory=list)   # prognosis_from_bag records

    @property
    def end_s(self) -> float:
        """Last stamp of any sample (s), 0 for an empty bag."""
        return max((float(s.t[-1]) for s in self.series.values() if s.t.size), default=0.0)


#: updates_from_bag derives each record's 'seeded' from a scenario; the report never reads
#: those (the seeded line comes from the scenario itself, when it is known).
_NO_FAULTS = Scenario(name='')


def load_flight(bag_path: Path) -> Flight:
    """Read and decode a bag. A bag read only in part is reported on stderr in one line and
    drawn as far as it goes; a missing or non-MCAP file raises ivhm_bag.bag.BagError."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from ivhm_common.bus_msgs import time_to_ns

    # The reader would warn about the problems; they are reported once, in one line, here.
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagWarning)
        bag = read_bag(bag_path)
    updates = updates_from_bag(bag, _NO_FAULTS)
    if not bag.complete:
        print(f'warning: {bag_path}: {"; ".join(bag.problems)}; drawing what is readable',
              file=sys.stderr)
    stamps: dict[str, list[float]] = {t.name: [] for t in JOINT_STATE_TOPICS}
    rows: dict[str, list[dict[str, float]]] = {t.name: [] for t in JOINT_STATE_TOPICS}
    for message in bag:
        if message.topic in stamps:
            js = deserialize_message(message.data, JointState)
            stamps[message.topic].append(time_to_ns(js.header.stamp) / 1e9)
            rows[message.topic].append(dict(zip(js.name, js.position)))
    series = {
        t.name: Series(np.array(stamps[t.name]),
                       {c: np.array([r.get(c, np.nan) for r in rows[t.name]]) for c in t.channels})
        for t in JOINT_STATE_TOPICS}
    return Flight(bag, series, updates, prognosis_from_bag(bag))


# ----------------------------------------------------------------------------- helpers
def _unit(channel: str) -> str:
    """The channel's unit as mathtext where it has an exponent (ft/s^2 -> ft/s$^2$)."""
    return bus.UNITS[channel].replace('^2', '$^2$')


def bag_label(flight: Flight) -> str:
    """What a figure says it was drawn from: the scenario the bag recorded and the bag's path
    relative to the working directory (where ``make docs`` and the runs are), or its file
    name alone when it lies elsewhere: never where the drawing machine keeps it."""
    path = Path(flight.bag.path).resolve()
    try:
        shown = str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        shown = path.name
    name = flight.bag.metadata.get(SCENARIO_RECORD, {}).get('name')
    return f'scenario {name}: {shown}' if name else shown


def _title(figure: Figure, text: str, flight: Flight) -> None:
    source = bag_label(flight)
    if not flight.bag.complete:
        source += f'  (INCOMPLETE BAG: {"; ".join(flight.bag.problems)})'
    figure.suptitle(f'{text}\n{source}', fontsize=13)


def _staging(ax: Axes, flight: Flight) -> None:
    """Staging line, where the flight reaches it (a shorter flight keeps its own time axis)."""
    if flight.end_s >= STAGING_TIME:
        ax.axvline(STAGING_TIME, **STAGING_STYLE, label=f'staging ({STAGING_TIME:g} s)')


def _fit_bulk(ax: Axes, t: np.ndarray, y: np.ndarray) -> None:
    """Scale the y axis to the bulk of the samples when a few of them would flatten the
    rest (the 1/v singularity of the flight path angle rate near lift-off, the staging
    transient), and note the off-scale extremes in the panel."""
    finite = np.isfinite(y)
    if finite.sum() < 2:
        return
    lo, hi = np.percentile(y[finite], [0.5, 99.5])
    low, high = np.argmin(np.where(finite, y, np.inf)), np.argmax(np.where(finite, y, -np.inf))
    if not (hi > lo and y[high] - y[low] > OUTLIER_RANGE_FACTOR * (hi - lo)):
        return
    margin = 0.15 * (hi - lo)
    ax.set_ylim(lo - margin, hi + margin)
    notes = [f'{what} {y[i]:.3g} at {t[i]:.1f} s' for what, i, off in
             (('max', high, y[high] > hi + margin), ('min', low, y[low] < lo - margin)) if off]
    ax.text(0.99, 0.97, 'off scale: ' + ', '.join(notes), transform=ax.transAxes, ha='right',
            va='top', fontsize=8, color='dimgray')


def _legend(ax: Axes) -> None:
    """A legend of the labelled artists, if the panel has any (the staging line only
    where the flight reached staging)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc='best', fontsize=8)


def _no_data(ax: Axes, topic: bus.Topic) -> None:
    ax.text(0.5, 0.5, f'no data on {topic.name}', transform=ax.transAxes, ha='center',
            va='center', color='gray')


def _time_plot(ax: Axes, flight: Flight, topic: bus.Topic, channel: str, title: str,
               fit_bulk: bool = False, **style) -> None:
    series = flight.series[topic.name]
    if series.t.size:
        ax.plot(series.t, series.values[channel], **style)
        if fit_bulk:
            _fit_bulk(ax, series.t, series.values[channel])
    else:
        _no_data(ax, topic)
    _staging(ax, flight)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)


def _new_figure(width_in: float, height_in: float) -> Figure:
    figure = Figure(figsize=(width_in, height_in), dpi=DPI, layout='constrained')
    FigureCanvasAgg(figure)
    return figure


# ----------------------------------------------------------------------------- figures
def bus_figure(flight: Flight) -> Figure:
    """Fig. 2 style: every bus channel and the thrust against time."""
    figure = _new_figure(15, 13)
    axes = figure.subplots(5, 3, sharex=True).ravel()
    for ax, (topic, channel) in zip(axes, BUS_PANELS):
        _time_plot(ax, flight, topic, channel, f'{channel}  ({topic.name})', color='tab:blue')
        ax.set_ylabel(f'{channel} ({_unit(channel)})')
    for ax in axes[len(BUS_PANELS):]:
        ax.set_visible(False)
    for ax in axes[len(BUS_PANELS) - 3:len(BUS_PANELS)]:
        ax.set_xlabel(TIME_LABEL)
        ax.xaxis.set_tick_params(labelbottom=True)
    _legend(axes[0])
    _title(figure, 'Vehicle bus and thrust (paper Fig. 2)', flight)
    return figure


def residual_figure(flight: Flight) -> Figure:
    """Fig. 3 style: the four residual channels against time."""
    figure = _new_figure(11, 10)
    axes = figure.subplots(len(RESIDUAL_PANELS), 1, sharex=True)
    for ax, (topic, channel) in zip(axes, RESIDUAL_PANELS):
        _time_plot(ax, flight, topic, channel, f'{channel} residual  ({topic.name})',
                   fit_bulk=True, color='tab:blue')
        ax.set_ylabel(f'{channel} ({_unit(channel)})')
    axes[-1].set_xlabel(TIME_LABEL)
    _legend(axes[0])
    _title(figure, 'Residuals r = A - F_A and the gimbal residual (paper Fig. 3)', flight)
    return figure


def signature_figure(flight: Flight) -> Figure:
    """Fig. 5 style: signature s_j(t) of every fault j in every residual channel."""
    figure = _new_figure(17, 12)
    axes = figure.subplots(len(bus.RESIDUAL_CHANNELS), len(bus.FAULTS), sharex=True)
    for row, channel in zip(axes, bus.RESIDUAL_CHANNELS):
        monitor = CHANNEL_MONITORS[channel]
        topic, signs = monitor.signature, monitor.monitor.fault_names
        names = dict(zip(signs, signature_channels((channel,), signs)))
        for ax, fault in zip(row, bus.FAULTS):
            if fault not in names:
                ax.text(0.5, 0.5, f'{monitor.monitor.name} does not sign this fault',
                        transform=ax.transAxes, ha='center', va='center', color='dimgray')
                continue
            _time_plot(ax, flight, topic, names[fault], names[fault], fit_bulk=True,
                       color='tab:green')
            values = flight.series[topic.name].values[names[fault]]
            if values.size and not np.any(values):
                ax.text(0.5, 0.75, 'identically zero:\nthe fault does not enter this channel',
                        transform=ax.transAxes, ha='center', va='center', color='dimgray')
            ax.set_ylabel(f'{_unit(channel)} per {PERCENT}')
    for ax, fault in zip(axes[0], bus.FAULTS):
        ax.set_title(f'{bus.FAULT_LABELS[fault]}\n{ax.get_title()}', fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel(TIME_LABEL)
    _legend(axes[0][0])
    _title(figure, 'Fault signatures: residual change per percent of each fault, '
                   'one row per residual channel (paper Fig. 5)', flight)
    return figure


def _update_periods(t: np.ndarray, scheduled: np.ndarray) -> np.ndarray:
    """End (s) of the period each update holds for: the next update, and for the last one
    the update period (the median spacing of the scheduled updates, alarms between them
    left out; the estimator's default with fewer than two)."""
    period = (float(np.median(np.diff(t[scheduled]))) if scheduled.sum() > 1
              else EstimatorConfig().update_period_s)
    return np.append(t[1:], t[-1] + period)


def estimate_figure(flight: Flight, scenario: Scenario | None) -> Figure:
    """Fig. 6 style: staircase estimates with 1-sigma bands against the seeded faults."""
    figure = _new_figure(15, 10)
    axes = figure.subplots(2, 2, sharex=True).ravel()
    updates = flight.updates
    t = np.array([u['t'] for u in updates])
    scheduled = np.array([u.get('kind', 'scheduled') == 'scheduled' for u in updates], dtype=bool)
    end = _update_periods(t, scheduled) if updates else t
    if scenario is not None:
        # Over the whole staircase: the last estimate holds past the end of the record.
        grid = np.linspace(0.0, max([flight.end_s, *end]), 2001)
        seeded = np.array([scenario.fault_vector(s) for s in grid])
    for i, (ax, fault) in enumerate(zip(axes, bus.FAULTS)):
        observable = np.array([u['observable'].get(fault, True) for u in updates], dtype=bool)
        if updates:
            estimate = np.array([u['estimate'][fault] for u in updates])
            sigma = np.array([u['sigma'].get(fault, np.nan) for u in updates])
            # A step line needs the end of the last period as one more point.
            steps_t, steps_f = np.append(t, end[-1]), np.append(estimate, estimate[-1])
            steps_s = np.append(sigma, sigma[-1])
            ax.fill_between(steps_t, steps_f - steps_s, steps_f + steps_s, step='post',
                            color='tab:blue', alpha=0.25, linewidth=0, label=SIGMA_LABEL)
            ax.step(steps_t, steps_f, where='post', color='tab:blue', linewidth=1.8,
                    label=ESTIMATE_LABEL)
            ax.plot(t[observable], estimate[observable], 'o', color='tab:blue', markersize=4)
            if not observable.all():
                for start, stop in zip(t[~observable], end[~observable]):
                    ax.axvspan(start, stop, facecolor='none', edgecolor='gray', hatch='///',
                               linewidth=0)
                ax.plot(t[~observable], estimate[~observable], 'o', markerfacecolor='white',
                        markeredgecolor='tab:blue', markersize=7)
            shown = [*estimate, *(estimate - sigma)[observable], *(estimate + sigma)[observable]]
        else:
            shown = []
            ax.text(0.5, 0.5, f'no estimates on {bus.FAULT_ESTIMATE.name}',
                    transform=ax.transAxes, ha='center', va='center', color='gray')
        if scenario is not None:
            ax.plot(grid, seeded[:, i], '--', color='black', linewidth=1.3,
                    label=f'{SEEDED_LABEL} (scenario {scenario.name})')
            shown += [seeded[:, i].min(), seeded[:, i].max()]
        else:
            ax.plot([], [], ' ', label=NO_SEEDED_LABEL)
        # From 0 as in the paper, over the seeded fault, the estimates and the observable
        # ones' bands; a not-observable band (up to the prior sigma) may run off the axis.
        lo, hi = min(0.0, *shown), max(0.0, *shown)
        pad = 0.12 * (hi - lo) if hi > lo else 1.0
        ax.set_ylim(lo - pad, hi + pad)
        _staging(ax, flight)
        ax.set_title(f'{bus.FAULT_LABELS[fault]}  ({fault})', fontsize=11)
        ax.set_ylabel(f'{fault} ({PERCENT})')
        ax.grid(True, alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if not observable.all():
            handles.append((Patch(facecolor='none', edgecolor='gray', hatch='///', linewidth=0),
                            Line2D([], [], marker='o', linestyle='none', markerfacecolor='white',
                                   markeredgecolor='tab:blue')))
            labels.append(UNOBSERVABLE_LABEL)
        ax.legend(handles, labels, loc='best', fontsize=8)
    axes[0].set_xlim(left=0.0)   # from lift-off, with or without a seeded line
    for ax in axes[2:]:
        ax.set_xlabel(f'{TIME_LABEL}; update stamp = end of its window')
    _title(figure, 'Receding-horizon GLS fault estimates (paper Fig. 6)', flight)
    return figure


def trajectory_figure(flight: Flight) -> Figure:
    """Altitude against downrange distance (downrange angle x Earth radius)."""
    figure = _new_figure(12, 6.5)
    ax = figure.subplots()
    state = flight.series[bus.VEHICLE_STATE.name]
    if state.t.size:
        downrange = state.values[bus.DOWNRANGE_ANGLE] * EARTH_RADIUS
        altitude = state.values[bus.ALTITUDE]
        ax.plot(downrange, altitude, color='tab:blue', label='trajectory')
        # Every 50 s of flight marked, so that the path reads as a time line too.
        marks = np.arange(50.0, state.t[-1], 50.0)
        ax.plot(np.interp(marks, state.t, downrange), np.interp(marks, state.t, altitude), 'o',
                color='tab:blue', markersize=4)
        for mark, x, y in zip(marks, np.interp(marks, state.t, downrange),
                              np.interp(marks, state.t, altitude)):
            ax.annotate(f'{mark:g} s', (x, y), textcoords='offset points', xytext=(6, -12),
                        fontsize=8)
        if state.t[-1] >= STAGING_TIME:
            ax.plot(np.interp(STAGING_TIME, state.t, downrange),
                    np.interp(STAGING_TIME, state.t, altitude), 's', color=STAGING_STYLE['color'],
                    label=f'staging ({STAGING_TIME:g} s)')
        ax.plot(downrange[-1], altitude[-1], 'v', color='black',
                label=f'end of record ({state.t[-1]:.1f} s)')
        ax.legend(loc='lower right', fontsize=9)
    else:
        _no_data(ax, bus.VEHICLE_STATE)
    ax.set_xlabel(f'downrange distance = downrange_angle x Earth radius '
                  f'({_unit(bus.ALTITUDE)})')
    ax.set_ylabel(f'altitude ({_unit(bus.ALTITUDE)})')
    ax.grid(True, alpha=0.3)
    to_nmi = (lambda ft: ft / NAUTICAL_MILE, lambda nmi: nmi * NAUTICAL_MILE)
    ax.secondary_xaxis('top', functions=to_nmi).set_xlabel('downrange distance (nmi)')
    ax.secondary_yaxis('right', functions=to_nmi).set_ylabel('altitude (nmi)')
    _title(figure, 'Trajectory', flight)
    return figure


def prognosis_report_figure(flight: Flight, scenario: Scenario | None) -> Figure:
    """Fig. 7 (:mod:`ivhm_cli.results.report_prognosis`) with the report's title line."""
    figure = _new_figure(12, 6.5)
    prognosis_figure(flight.prognosis, scenario, true_outcome(scenario), figure)
    _title(figure, 'Ascent prognosis: the delta-v margin under the estimated faults (Fig. 7)',
           flight)
    return figure


def build_figures(flight: Flight, scenario: Scenario | None) -> dict[str, Figure]:
    """Every figure of the report, by file stem."""
    return {
        'fig2_bus': bus_figure(flight),
        'fig3_residuals': residual_figure(flight),
        'fig5_signatures': signature_figure(flight),
        'fig6_estimates': estimate_figure(flight, scenario),
        'fig7_prognosis': prognosis_report_figure(flight, scenario),
        'trajectory': trajectory_figure(flight),
    }


def save_figures(figures: dict[str, Figure], out_dir: Path) -> list[Path]:
    """Write each figure as OUT_DIR/STEM.png; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, figure in figures.items():
        path = out_dir / f'{stem}.png'
        figure.savefig(path)
        paths.append(path)
    return paths


def save_report(flight: Flight, out_dir: Path, scenario: Scenario | None) -> list[Path]:
    """The figures of a flight as PNG files in ``out_dir`` and the HTML page that shows
    them (:mod:`ivhm_cli.results.html_report`); returns their paths. Without a scenario the
    estimate figure has no seeded line (its legend says so)."""
    paths = save_figures(build_figures(flight, scenario), out_dir)
    return [*paths, write_html(flight.bag, flight.updates, scenario, paths, out_dir,
                               flight.prognosis)]


def write_report(bag_path: Path, out_dir: Path, scenario: Scenario | None = None) -> list[Path]:
    """:func:`save_report` of a recorded flight."""
    return save_report(load_flight(bag_path), out_dir, scenario)
