"""``ivhm.py report`` and the figures ``ivhm.py run`` writes: the PNG files of a real short
flight, the data the figures draw against the bag (read independently with
mcap-ros2-support) and summary.json, staging and observability marks on synthetic data,
incomplete bags, and bad input."""
from __future__ import annotations

import json
import shutil
import struct
import subprocess
import warnings
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import yaml
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import serialize_message

from ascent_model.vehicle import EARTH_RADIUS, STAGING_TIME
from ascent_sim.scenario import load_scenario
from ivhm_bag import bag
from helpers import ROOT, ivhm
from ivhm_common import bus, monitors
from ivhm_common.bus_msgs import joint_state
from ivhm_cli.results import report

SCENARIO = ROOT / 'scenarios' / 'paper.yaml'
#: Long enough for two scheduled updates (25 s and 35 s), so that Fig. 6 has a staircase.
FLIGHT_S = 40
STEMS = ('fig2_bus', 'fig3_residuals', 'fig5_signatures', 'fig6_estimates', 'fig7_prognosis',
         'trajectory')
REPORT_FILES = sorted([*(f'{stem}.png' for stem in STEMS), 'report.html'])
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'



@pytest.fixture(scope='module')
def flight_dir(tmp_path_factory) -> Path:
    """A real 40 s distributed flight of the paper scenario: flight.mcap, summary.json and
    the figures ``run`` writes."""
    out = tmp_path_factory.mktemp('report')
    # From another directory, with a relative --out: the nodes (which run in the
    # repository root) must get the paths the user meant.
    run = ivhm('run', '--duration', str(FLIGHT_S), '--out', out.name, cwd=out.parent)
    assert run.returncode == 0, run.stderr
    assert f'figures:   {out.name}/figures' in run.stdout
    return out


@pytest.fixture(scope='module')
def figures(flight_dir) -> dict[str, Figure]:
    flight = report.load_flight(flight_dir / 'flight.mcap')
    return report.build_figures(flight, load_scenario(SCENARIO))


def png_size(path: Path) -> tuple[int, int]:
    """Width and height (px) from the IHDR chunk, after checking the PNG signature."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f'{path.name} is not a PNG'
    assert data[12:16] == b'IHDR'
    return struct.unpack('>II', data[16:24])


def labelled(ax, label: str, kind=Line2D):
    """The one artist of ``kind`` in ``ax`` whose label starts with ``label``."""
    artists = [a for a in ax.get_children() if isinstance(a, kind)
               and str(a.get_label()).startswith(label)]
    assert len(artists) == 1, f'{len(artists)} artists labelled {label!r} in {ax.get_title()!r}'
    return artists[0]


def fault_axes(figure: Figure) -> dict[str, object]:
    """The Fig. 6 axes by fault (each titled with its fault's name)."""
    axes = {f: [ax for ax in figure.axes if f'({f})' in ax.get_title()] for f in bus.FAULTS}
    assert all(len(found) == 1 for found in axes.values()), axes
    return {f: found[0] for f, found in axes.items()}


def staging_lines(ax) -> list[Line2D]:
    return [line for line in ax.get_lines() if list(line.get_xdata()) == [STAGING_TIME] * 2]


def ros2_series(path: Path, topic: bus.Topic) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Stamps (s) and channel values of a topic, read with mcap-ros2-support (no project code)."""
    stamps, rows = [], []
    for m in read_ros2_messages(str(path), topics=[topic.name]):
        stamps.append((m.ros_msg.header.stamp.sec * 1_000_000_000
                       + m.ros_msg.header.stamp.nanosec) / 1e9)
        rows.append(dict(zip(m.ros_msg.name, m.ros_msg.position)))
    return np.array(stamps), {c: np.array([r[c] for r in rows]) for c in topic.channels}


# ----------------------------------------------------------------------------- real flight
def test_run_writes_every_figure_as_a_png(flight_dir):
    paths = sorted((flight_dir / 'figures').glob('*.png'))
    assert [p.name for p in paths] == sorted(f'{stem}.png' for stem in STEMS)
    for path in paths:
        width, height = png_size(path)
        assert width >= 1000 and height >= 600, (path.name, width, height)
        assert path.stat().st_size > 30_000, path.name   # drawn, not an empty canvas


def test_report_writes_the_figures_next_to_the_bag_by_default(flight_dir, tmp_path):
    bag_copy = tmp_path / 'flight.mcap'
    shutil.copy(flight_dir / 'flight.mcap', bag_copy)   # no summary.json beside it
    done = ivhm('report', str(bag_copy))
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / 'figures').iterdir()) == REPORT_FILES
    assert "seeded faults: scenario 'paper' (recorded in the bag)" in done.stdout
    assert 'without the seeded faults' not in done.stderr


def test_titles_name_the_scenario_and_the_bag_relative_to_the_working_directory(
        flight_dir, monkeypatch):
    flight = report.load_flight(flight_dir / 'flight.mcap')
    # Outside the working directory: the bag's name alone.
    monkeypatch.chdir(ROOT)
    titles = {stem: f.get_suptitle() for stem, f in report.build_figures(flight, None).items()}
    assert set(titles) == set(STEMS)
    for stem, title in titles.items():
        assert title.splitlines()[1:] == ['scenario paper: flight.mcap'], stem
        assert str(flight_dir) not in title
    # Inside it: the path from there.
    monkeypatch.chdir(flight_dir.parent)
    figure = report.trajectory_figure(flight)
    assert figure.get_suptitle() == f'Trajectory\nscenario paper: {flight_dir.name}/flight.mcap'


def test_the_bag_says_what_flew_to_mcaps_own_reader(flight_dir):
    with (flight_dir / 'flight.mcap').open('rb') as file:
        reader = make_reader(file)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
    text = SCENARIO.read_text()
    assert metadata['ivhm.scenario'] == {'name': 'paper', 'source': str(SCENARIO), 'yaml': text}
    assert attachments['scenario.yaml'] == ('application/yaml', text.encode())
    run = metadata['ivhm.run']
    assert json.loads(run['command_line'])[1:] == [
        'run', '--duration', str(FLIGHT_S), '--out', flight_dir.name]
    assert run['command'] == 'run' and json.loads(run['duration_s']) == FLIGHT_S
    head = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', 'HEAD'], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert run['version'] in (head, f'{head}-dirty')
    estimator = {k: json.loads(v) for k, v in metadata['ivhm.estimator'].items()}
    assert estimator['mode'] == 'window' and estimator['window_samples'] == 250
    assert estimator['update_period_s'] == 10.0


def test_report_of_the_bag_alone_draws_the_seeded_faults(flight_dir):
    from ivhm_cli.results.provenance import recorded_scenario
    flight = report.load_flight(flight_dir / 'flight.mcap')
    scenario = recorded_scenario(flight.bag)
    seeded = yaml.safe_load(SCENARIO.read_text())['faults']   # constant from lift-off
    figure = report.build_figures(flight, scenario)['fig6_estimates']
    for fault, ax in fault_axes(figure).items():
        line = labelled(ax, report.SEEDED_LABEL)
        np.testing.assert_array_equal(line.get_ydata(), seeded.get(fault, 0.0))


class PageParser(HTMLParser):
    """The images and the text of table cells of an HTML page."""

    def __init__(self):
        super().__init__()
        self.images: list[str] = []
        self.cells: list[str] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag == 'img':
            self.images.append(dict(attrs)['src'])
        elif tag in ('td', 'th'):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ('td', 'th') and self._cell is not None:
            self.cells.append(''.join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def test_html_summary_shows_the_figures_the_estimates_and_what_flew(flight_dir):
    page = PageParser()
    page.feed((flight_dir / 'figures' / 'report.html').read_text())
    assert sorted(page.images) == sorted(f'{stem}.png' for stem in STEMS)
    assert all((flight_dir / 'figures' / image).is_file() for image in page.images)
    updates = json.loads((flight_dir / 'summary.json').read_text())['updates']
    last = updates[-1]
    for fault in bus.FAULTS:   # the last estimates, and each update's, to 3 decimals
        assert f"{last['estimate'][fault]:.3f}" in page.cells
        for u in updates:
            assert f"{u['estimate'][fault]:.3f} \u00b1 {u['sigma'][fault]:.3f}" in page.cells
    assert f"run --duration {FLIGHT_S} --out {flight_dir.name}" in ' '.join(page.cells)
    assert 'paper' in ' '.join(page.cells)


def test_alert_changes_are_the_level_transitions():
    from ivhm_cli.results.html_report import alert_changes
    levels = [('OK', 'OK'), ('WARN', 'OK'), ('WARN', 'OK'), ('ERROR', 'WARN'), ('OK', 'WARN')]
    updates = [{'t': 25.0 + 10 * k, 'alerts': {'thrust_loss': a, 'drag_increase': b}}
               for k, (a, b) in enumerate(levels)]
    assert alert_changes(updates) == [(35.0, 'thrust_loss', 'OK', 'WARN'),
                                      (55.0, 'thrust_loss', 'WARN', 'ERROR'),
                                      (55.0, 'drag_increase', 'OK', 'WARN'),
                                      (65.0, 'thrust_loss', 'ERROR', 'OK')]


def test_estimate_staircase_is_the_summary(flight_dir, figures):
    updates = json.loads((flight_dir / 'summary.json').read_text())['updates']
    # The filling window's alarm of the paper's faults at 5.0 s, then the staircase.
    assert [u['t'] for u in updates] == pytest.approx([5.0, 25.0, 35.0])
    t = np.array([u['t'] for u in updates])
    for fault, ax in fault_axes(figures['fig6_estimates']).items():
        estimate = np.array([u['estimate'][fault] for u in updates])
        sigma = np.array([u['sigma'][fault] for u in updates])
        steps = labelled(ax, report.ESTIMATE_LABEL)
        assert steps.get_drawstyle() == 'steps-post'
        # Each estimate holds from the end of its window for one update period (10 s).
        np.testing.assert_allclose(steps.get_xdata(), [*t, t[-1] + 10.0], rtol=1e-12)
        np.testing.assert_allclose(steps.get_ydata(), [*estimate, estimate[-1]], rtol=1e-12)
        band = labelled(ax, report.SIGMA_LABEL, PolyCollection).get_paths()[0].vertices
        assert band[:, 1].min() == pytest.approx((estimate - sigma).min(), rel=1e-12)
        assert band[:, 1].max() == pytest.approx((estimate + sigma).max(), rel=1e-12)
        seeded = labelled(ax, report.SEEDED_LABEL)
        assert set(seeded.get_ydata()) == {u['seeded'][fault] for u in updates}
        assert not staging_lines(ax)   # a 40 s flight does not reach staging


def test_residual_and_bus_traces_are_the_recorded_samples(flight_dir, figures):
    path = flight_dir / 'flight.mcap'
    panels = {**{ax.get_title(): ax for ax in figures['fig3_residuals'].axes},
              **{ax.get_title(): ax for ax in figures['fig2_bus'].axes}}
    for topic, channels in ((bus.GNC_RESIDUAL, bus.GNC_RESIDUAL_CHANNELS),
                            (bus.GIMBAL_RESIDUAL, bus.GIMBAL_RESIDUAL_CHANNELS),
                            (bus.VEHICLE_STATE, bus.STATE_CHANNELS)):
        t, values = ros2_series(path, topic)
        assert t.size >= FLIGHT_S * 10 - 1, topic.name
        for channel in channels:
            title = [k for k in panels if k.startswith(f'{channel} ') and topic.name in k]
            assert len(title) == 1, (channel, title)
            line = panels[title[0]].get_lines()[0]
            np.testing.assert_array_equal(line.get_xdata(), t)
            np.testing.assert_array_equal(line.get_ydata(), values[channel])


def test_signature_panels_are_the_signature_channels(flight_dir, figures):
    t, values = ros2_series(flight_dir / 'flight.mcap', bus.GNC_SIGNATURE)
    axes = figures['fig5_signatures'].axes
    assert len(axes) == len(bus.RESIDUAL_CHANNELS) * len(bus.FAULTS)
    for name, ax in zip(monitors.signature_channels(bus.GNC_RESIDUAL_CHANNELS, bus.FAULTS), axes):
        assert ax.get_title().endswith(name)
        np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), values[name])


def test_trajectory_is_downrange_angle_times_earth_radius(flight_dir, figures):
    _, state = ros2_series(flight_dir / 'flight.mcap', bus.VEHICLE_STATE)
    path = labelled(figures['trajectory'].axes[0], 'trajectory')
    np.testing.assert_array_equal(path.get_xdata(), state['downrange_angle'] * EARTH_RADIUS)
    np.testing.assert_array_equal(path.get_ydata(), state['altitude'])


def test_without_a_scenario_the_legend_says_there_is_no_seeded_line(flight_dir):
    figure = report.build_figures(report.load_flight(flight_dir / 'flight.mcap'), None)
    for ax in fault_axes(figure['fig6_estimates']).values():
        assert not [a for a in ax.get_lines() if a.get_label().startswith(report.SEEDED_LABEL)]
        assert report.NO_SEEDED_LABEL in [t.get_text() for t in ax.get_legend().get_texts()]


def test_truncated_bag_is_drawn_as_far_as_it_goes(flight_dir, tmp_path, capfd):
    # Cut inside the first chunk that starts after mid-flight: the derived topics reach
    # the recorder later than the bus, so a cut by byte size alone may keep every state.
    with (flight_dir / 'flight.mcap').open('rb') as file:
        chunks = sorted(make_reader(file).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    middle = next(c for c in chunks if c.message_start_time >= FLIGHT_S / 2 * 1e9)
    data = (flight_dir / 'flight.mcap').read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:middle.chunk_start_offset + middle.chunk_length // 2])
    paths = report.write_report(cut, tmp_path / 'figures', load_scenario(SCENARIO))
    assert [p.name for p in paths] == [*(f'{stem}.png' for stem in STEMS), 'report.html']
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'truncated' in err[0] and str(cut) in err[0], err
    flight = report.load_flight(cut)
    assert 0 < flight.series[bus.VEHICLE_STATE.name].t.size < FLIGHT_S * 10


# ----------------------------------------------------------------------------- synthetic
def synthetic_flight(tmp_path: Path, end_s: float, updates: list[dict]) -> report.Flight:
    """A bag with /vehicle/state only, from 0 to ``end_s``, and the given estimate records."""
    path = tmp_path / 'synthetic.mcap'
    with bag.BagWriter(path) as writer:
        writer.add_topic(bus.VEHICLE_STATE.name, bus.JOINT_STATE, [bag.QosOffer(depth=10)])
        for t in np.arange(0.0, end_s, 1.0):
            values = [t * 1e-4, t * 100.0, *[0.0] * (len(bus.STATE_CHANNELS) - 2)]
            writer.write(bus.VEHICLE_STATE.name, int(round(t * 1e9)),
                         serialize_message(joint_state(t, bus.STATE_CHANNELS, values)))
    with warnings.catch_warnings():
        warnings.simplefilter('error', bag.BagWarning)
        flight = report.load_flight(path)
    return report.Flight(flight.bag, flight.series, updates)


def test_staging_line_in_every_time_plot_of_a_flight_past_staging(tmp_path):
    update = {'t': 25.0, 'estimate': dict.fromkeys(bus.FAULTS, 1.0),
              'sigma': dict.fromkeys(bus.FAULTS, 0.1), 'observable': dict.fromkeys(bus.FAULTS, True)}
    figures = report.build_figures(synthetic_flight(tmp_path, 200.0, [update]), None)
    for stem in ('fig2_bus', 'fig3_residuals', 'fig5_signatures', 'fig6_estimates'):
        for ax in figures[stem].axes:
            if ax.get_visible():
                assert len(staging_lines(ax)) == 1, (stem, ax.get_title())
    # Panels of topics the bag does not have say so instead of staying blank.
    texts = [t.get_text() for ax in figures['fig3_residuals'].axes for t in ax.texts]
    assert f'no data on {bus.GNC_RESIDUAL.name}' in texts


def test_not_observable_updates_are_hollow_and_hatched(tmp_path):
    updates = [{'t': t, 'estimate': dict.fromkeys(bus.FAULTS, 2.0 if ok else 0.0),
                'sigma': dict.fromkeys(bus.FAULTS, 0.1 if ok else 3.0),
                'observable': {**dict.fromkeys(bus.FAULTS, True), 'drag_increase': ok}}
               for t, ok in ((25.0, True), (35.0, False), (45.0, False))]
    figure = report.estimate_figure(synthetic_flight(tmp_path, 60.0, updates), None)
    for fault, ax in fault_axes(figure).items():
        hollow = [line for line in ax.get_lines() if line.get_markerfacecolor() == 'white'
                  and len(line.get_xdata())]
        hatched = [p for p in ax.patches if p.get_hatch()]
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        if fault == 'drag_increase':
            assert [list(line.get_xdata()) for line in hollow] == [[35.0, 45.0]]
            # One hatched span per not-observable update, over its period.
            assert sorted(p.get_x() for p in hatched) == [35.0, 45.0]
            assert [p.get_width() for p in hatched] == pytest.approx([10.0, 10.0])
            assert report.UNOBSERVABLE_LABEL in legend
        else:
            assert not hollow and not hatched and report.UNOBSERVABLE_LABEL not in legend


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize('case', ['missing', 'not MCAP', 'directory'])
def test_bad_bag_is_exit_status_2_with_one_line(tmp_path, case):
    target = {'missing': tmp_path / 'nope.mcap', 'not MCAP': tmp_path / 'notes.mcap',
              'directory': tmp_path}[case]
    if case == 'not MCAP':
        target.write_text('not a bag\n' * 100)
    done = ivhm('report', str(target), '--out', str(tmp_path / 'figures'))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('ivhm.py: error:') and str(target) in lines[0]
    assert 'Traceback' not in done.stderr
    assert not (tmp_path / 'figures').exists()
