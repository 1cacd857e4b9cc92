"""SIGINT and SIGTERM to ``run`` and ``replay`` mid-flight, as a user's Ctrl-C or a
service manager sends them: an orderly stop (exit status 130 / 143) that leaves the bag
complete, a summary of what was flown (``interrupted``, the updates so far, nothing lost)
and the figures; a second SIGINT stops at once and still leaves a readable bag."""
from __future__ import annotations

import json
import signal
import warnings
from pathlib import Path

import pytest

from ascent_sim.scenario import Scenario
from ivhm_bag import bag
from helpers import CliProcess, ivhm, wait_for, wait_for_stdout
from ivhm_common import bus
from ivhm_cli.results.summary import updates_from_bag

#: An estimate update of 35 s or later on the progress lines (the progress may skip some).
MID_FLIGHT = r'estimate t=(3[5-9]|[4-9][0-9])\.'
FLIGHT_S = 200
#: Slow enough (real-time factor) that the signal lands mid-flight.
RATE = 8
REPORT_FILES = sorted([*(f'{stem}.png' for stem in (
    'fig2_bus', 'fig3_residuals', 'fig5_signatures', 'fig6_estimates', 'fig7_prognosis',
    'trajectory')),
    'report.html'])
#: The paper's staircase: the first update fills the 25 s window, the next every 10 s.
FIRST_UPDATE_S = 25.0
UPDATE_PERIOD_S = 10.0



def check_orderly_stop(out: Path, bag_name: str, signum: int, done) -> dict:
    """What an orderly stop leaves: the exit status, a complete bag, a summary of the
    flight up to the stop that agrees with the bag, every figure."""
    assert done.returncode == 128 + signum == {signal.SIGINT: 130, signal.SIGTERM: 143}[signum], \
        done.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['interrupted'] is True
    assert summary['lost'] == 0, summary['topics']
    assert 'SIGKILL' not in summary['stopped_by'].values()
    recording = bag.read_bag(out / bag_name, strict=True)   # closed by the recorder
    clock = [m.log_time_ns / 1e9 for m in recording if m.topic == bus.CLOCK.name]
    assert summary['duration_s'] == pytest.approx(clock[-1], abs=1e-9)
    assert FIRST_UPDATE_S + UPDATE_PERIOD_S <= summary['duration_s'] < FLIGHT_S
    # Every update of the flown part (the filling window's alarm at 5.0 s, then each at its
    # period), the same as the bag's.
    alarm, *scheduled = summary['updates']
    assert (alarm['t'], alarm['kind']) == (5.0, 'alarm')
    t = [u['t'] for u in scheduled]
    assert t == pytest.approx([FIRST_UPDATE_S + UPDATE_PERIOD_S * k for k in range(len(t))])
    assert len(t) == int((summary['duration_s'] - FIRST_UPDATE_S) // UPDATE_PERIOD_S) + 1
    assert [u['estimate'] for u in updates_from_bag(recording, Scenario(name=''))] == [
        u['estimate'] for u in summary['updates']]
    assert sorted(p.name for p in (out / 'figures').iterdir()) == REPORT_FILES
    assert 'interrupted after' in done.stdout
    return summary


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_run_stopped_mid_flight_writes_what_was_flown(tmp_path, signum):
    cli = CliProcess('run', '--duration', str(FLIGHT_S), '--rate', str(RATE),
                     '--out', str(tmp_path))
    wait_for_stdout(cli, MID_FLIGHT)
    cli.popen.send_signal(signum)
    check_orderly_stop(tmp_path, 'flight.mcap', signum, cli.wait())


def test_replay_stopped_mid_flight_writes_what_was_flown(tmp_path):
    original = tmp_path / 'orig'
    flown = ivhm('run', '--duration', str(FLIGHT_S), '--out', str(original))
    assert flown.returncode == 0, flown.stderr
    cli = CliProcess('replay', str(original / 'flight.mcap'), '--rate', str(RATE),
                     '--out', str(tmp_path / 'replay'))
    wait_for_stdout(cli, MID_FLIGHT)
    cli.popen.send_signal(signal.SIGTERM)
    summary = check_orderly_stop(tmp_path / 'replay', 'replay.mcap', signal.SIGTERM, cli.wait())
    whole = json.loads((original / 'summary.json').read_text())
    assert summary['updates'] == whole['updates'][:len(summary['updates'])]


def test_second_sigint_stops_at_once_leaving_a_readable_bag(tmp_path):
    cli = CliProcess('run', '--duration', str(FLIGHT_S), '--rate', str(RATE),
                     '--out', str(tmp_path))
    wait_for_stdout(cli, MID_FLIGHT)
    cli.popen.send_signal(signal.SIGINT)
    wait_for(cli, lambda: 'SIGINT: stopping' in cli.stderr(), 'the orderly stop begun')
    cli.popen.send_signal(signal.SIGINT)
    done = cli.wait()
    assert done.returncode == 130, done.stderr
    assert 'second SIGINT: stopping at once' in done.stderr
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bag.BagWarning)
        recording = bag.read_bag(tmp_path / 'flight.mcap')
    stamps = [m.log_time_ns / 1e9 for m in recording if m.topic == bus.VEHICLE_STATE.name]
    assert stamps and stamps[-1] >= FIRST_UPDATE_S + UPDATE_PERIOD_S
    assert recording.metadata['ivhm.scenario']['name'] == 'paper'
