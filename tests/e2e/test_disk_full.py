"""Integration: ``run`` and ``replay`` onto a disk that fills up mid-flight (a 600 kB tmpfs,
less than the flight records). The recorder stops, the flight and the estimates go on:
exit 1 with one line naming the disk and what was kept, no traceback, a bag that holds the
vehicle bus up to the time the line states, and summary.json with every estimate of the
whole flight, equal to those of the same flight recorded on a roomy disk."""
from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import pytest

from ascent_sim.scenario import Scenario
from helpers import ivhm, small_tmpfs
from ivhm_bag import bag
from ivhm_common import bus
from ivhm_cli.results.summary import updates_from_bag

#: Long enough that a 600 kB disk fills well before the end, however closely the derived
#: topics follow the bus (what a flight records per second: docs/recording.md).
FLIGHT_S = 200
DISK = '600k'
#: What the one line says the bag keeps.
KEPT = re.compile(r'keeps the vehicle bus up to t = (\d+\.\d) s of (\d+\.\d) s \((\d+) bytes\)')


@pytest.fixture(scope='module')
def reference(tmp_path_factory) -> Path:
    """The same flight on a roomy disk: the estimates to expect, and a bag to replay."""
    out = tmp_path_factory.mktemp('roomy') / 'run'
    result = ivhm('run', '--duration', str(FLIGHT_S), '--out', str(out))
    assert result.returncode == 0, result.stderr
    return out


@pytest.fixture
def small_disk(tmp_path) -> Path:
    with small_tmpfs(tmp_path / 'disk', DISK) as disk:
        yield disk


@pytest.mark.parametrize('command', ['run', 'replay'])
def test_a_full_disk_keeps_the_estimates_and_says_what_was_kept(reference, small_disk, command):
    out = small_disk / command
    if command == 'run':
        result = ivhm('run', '--duration', str(FLIGHT_S), '--out', str(out))
        bag_path = out / 'flight.mcap'
    else:
        result = ivhm('replay', str(reference / 'flight.mcap'), '--out', str(out))
        bag_path = out / 'replay.mcap'

    assert result.returncode == 1, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and 'Traceback' not in result.stderr, result.stderr
    line = lines[0]
    assert 'No space left on device' in line and f'on {small_disk} (tmpfs' in line, line
    kept = KEPT.search(line)
    assert kept, line
    until_s, flight_s, kept_bytes = float(kept[1]), float(kept[2]), int(kept[3])
    assert 0.0 < until_s < flight_s - 30.0   # the disk filled well before the end
    assert flight_s == pytest.approx(FLIGHT_S - bus.SAMPLE_INTERVAL_S, abs=1e-9)

    # The bag: exactly the stated bytes, every complete chunk, the flight up to until_s.
    assert bag_path.stat().st_size == kept_bytes
    assert not Path(f'{bag_path}.reserve').exists()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bag.BagWarning)
        recording = bag.read_bag(bag_path)
    assert recording.truncated and recording.bad_chunks == 0
    summary = json.loads((out / 'summary.json').read_text())
    last = {}
    for topic in bus.ALL_TOPICS:   # every sample from the first, without a hole
        steps = [round(m.log_time_ns / 1e8) for m in recording if m.topic == topic.name]
        if topic.qos == 'bus' and topic is not bus.DIAGNOSTICS and steps:
            assert steps == list(range(steps[0], steps[0] + len(steps))), topic.name
        if steps:
            last[topic.name] = steps[-1] / 10
    assert min(last[t.name] for t in bus.BUS_TOPICS if t is not bus.CLOCK) == until_s
    assert {t: round(s, 1) for t, s in summary['recording']['last_s'].items()} == last

    # summary.json: every update of the whole flight, as on the roomy disk.
    expected = json.loads((reference / 'summary.json').read_text())
    assert summary['recording']['complete'] is False
    assert summary['recording']['until_s'] == pytest.approx(until_s, abs=0.05)
    assert summary['recording']['bytes'] == kept_bytes
    assert summary['lost'] == 0
    assert [u['t'] for u in summary['updates']] == [u['t'] for u in expected['updates']]
    assert summary['updates'][-1]['t'] > until_s + 30.0
    for mine, theirs in zip(summary['updates'], expected['updates']):
        assert mine == theirs
    # The updates the bag kept (the central node's outputs trail the bus) are the first.
    in_bag = updates_from_bag(recording, Scenario(name=summary['scenario']))
    assert len(in_bag) < len(summary['updates'])
    assert [u['estimate'] for u in in_bag] == \
        [u['estimate'] for u in summary['updates'][:len(in_bag)]]
    # The recorder said it once, in one line.
    recorder_log = (out / 'logs' / 'recorder.log').read_text()
    assert len(re.findall(r'recording stopped', recorder_log)) == 1
    assert 'Traceback' not in recorder_log
