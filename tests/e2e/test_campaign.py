"""``ivhm campaign`` as a user runs it: the same per-flight results with one or two local
workers, against a separately started scheduler and worker, after a worker is killed and
after a write error and ``--resume``; one flight flown again alone from its recorded
scenario; bad campaign files refused with exit 2 and one line; the campaign's figures.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from helpers import CLI_LIMIT_S, IVHM, ROOT, WAIT_LIMIT_S, CliProcess, ivhm, wait_for

#: A small campaign (short flights: fault-free, single faults and all four), so that a test
#: takes seconds of flight time beside the cluster's start.
FLIGHTS = 8
CAMPAIGN = f"""
name: small
seed: 5
flights: {FLIGHTS}
duration: 40
groups:
  - name: fault_free
  - name: thrust_loss
    faults:
      thrust_loss: {{value: [0.0, 2.0], onset: [0.0, 10.0]}}
  - name: all_four
    faults:
      thrust_loss: {{value: [0.0, 2.0], onset: [0.0, 10.0], ramp: [0.0, 5.0]}}
      drag_increase: {{value: [0.0, 8.0], present: 0.5}}
      gimbal_sluggishness: {{value: [0.0, 50.0]}}
      pitch_sensor_gain: {{value: [0.0, 1.0]}}
"""
#: Flights of the campaign that is interrupted: far more than it can fly before the signal.
INTERRUPTED_FLIGHTS = 400
#: Per-flight fields, and fields of each prognosis entry, that are measurements of the run,
#: not results.
TIMING = ('cpu_s',)
#: campaign.json fields that are measurements of the run, not results.
RUN_FIELDS = ('wall_s', 'flights_per_min', 'workers')


def statistics(out: Path) -> dict:
    """campaign.json of a campaign folder without the fields of the run."""
    summary = json.loads((out / 'campaign.json').read_text())
    return {k: v for k, v in summary.items() if k not in RUN_FIELDS}


def results(out: Path) -> dict[int, dict]:
    """The flights of a campaign folder by index, without the timing; fails on a flight
    written twice."""
    records = [json.loads(line) for line in (out / 'flights.jsonl').read_text().splitlines()]
    indices = [r['index'] for r in records]
    assert len(indices) == len(set(indices)), f'a flight written twice: {sorted(indices)}'
    def untimed(entry: dict) -> dict:
        return {k: v for k, v in entry.items() if k not in TIMING}
    return {r['index']: {**untimed(r), 'prognosis': [untimed(p) for p in r.get('prognosis', [])]}
            for r in records}


@pytest.fixture(scope='module')
def campaign_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp('campaign') / 'small.yaml'
    path.write_text(CAMPAIGN)
    return path


@pytest.fixture(scope='module')
def reference(campaign_file, tmp_path_factory) -> tuple[Path, dict[int, dict]]:
    """The campaign on one local worker."""
    out = tmp_path_factory.mktemp('reference')
    done = ivhm('campaign', str(campaign_file), '--workers', '1', '--out', str(out))
    assert done.returncode == 0, done.stderr
    assert f'{FLIGHTS}/{FLIGHTS} flights' in done.stderr
    return out, results(out)


def test_two_workers_same_flights_and_statistics(campaign_file, reference, tmp_path):
    ref_out, ref = reference
    assert sorted(ref) == list(range(FLIGHTS))
    assert {r['group'] for r in ref.values()} == {'fault_free', 'thrust_loss', 'all_four'}
    done = ivhm('campaign', str(campaign_file), '--workers', '2', '--out', str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert results(tmp_path) == ref
    summary = json.loads((tmp_path / 'campaign.json').read_text())
    ref_summary = json.loads((ref_out / 'campaign.json').read_text())
    assert (summary['workers'], ref_summary['workers']) == (2, 1)
    assert statistics(tmp_path) == statistics(ref_out)
    assert {'onsets', 'dx', 'healthy_tail'} <= summary.keys()
    assert summary['flights'] == FLIGHTS and summary['confusion']['none']['flights'] == 3


def test_one_flight_flown_again_alone(reference, tmp_path):
    """A flight's recorded scenario, as a scenario file, gives the same updates."""
    _, ref = reference
    flight = next(r for r in ref.values() if r['group'] == 'all_four')
    scenario = tmp_path / 'flight.yaml'
    scenario.write_text(yaml.safe_dump(flight['scenario']))
    done = ivhm('run', '--offline', '--scenario', str(scenario), '--out', str(tmp_path))
    assert done.returncode == 0, done.stderr
    updates = json.loads((tmp_path / 'summary.json').read_text())['updates']
    assert len(updates) == len(flight['updates']) == 2
    for alone, in_campaign in zip(updates, flight['updates']):
        assert alone['estimate'] == in_campaign['estimate']
        assert alone['sigma'] == in_campaign['sigma']


def _worker_processes(pid: int) -> list[psutil.Process]:
    """The Dask worker processes a campaign's nannies spawned."""
    return [p for p in psutil.Process(pid).children(recursive=True)
            if 'spawn_main' in ' '.join(p.cmdline())]


def test_worker_killed_mid_campaign(campaign_file, reference, tmp_path):
    """Every worker holds queued flights; SIGKILL one after the first result: the scheduler
    re-runs its flights on the restarted worker, each flight is written exactly once."""
    campaign = CliProcess('campaign', str(campaign_file), '--workers', '2',
                          '--out', str(tmp_path))
    flights = tmp_path / 'flights.jsonl'
    wait_for(campaign, lambda: flights.exists() and flights.read_text().count('\n') >= 1,
             'the first flight')
    workers = _worker_processes(campaign.pid)
    assert len(workers) == 2
    before = flights.read_text().count('\n')
    workers[0].send_signal(signal.SIGKILL)
    done = campaign.wait()
    assert done.returncode == 0, done.stderr
    assert before < FLIGHTS, 'the campaign had finished before the kill'
    assert results(tmp_path) == reference[1]


@pytest.mark.parametrize('stop,status', [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=['SIGINT', 'SIGTERM'])
def test_interrupted_keeps_its_flights(campaign_file, reference, tmp_path, stop, status):
    # Many more flights than the reference's, so that an idle machine cannot finish them
    # before the signal arrives (flight i is the same in any campaign of this file).
    campaign = CliProcess('campaign', str(campaign_file), '--workers', '1',
                          '--flights', str(INTERRUPTED_FLIGHTS), '--out', str(tmp_path))
    flights = tmp_path / 'flights.jsonl'
    wait_for(campaign, lambda: flights.exists() and flights.read_text().count('\n') >= 1,
             'the first flight')
    workers = _worker_processes(campaign.pid)
    campaign.popen.send_signal(stop)
    done = campaign.wait()
    assert done.returncode == status, done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith('ivhm.py: interrupted')
    kept = results(tmp_path)
    assert 1 <= len(kept) < INTERRUPTED_FLIGHTS and any(i < FLIGHTS for i in kept)
    assert all(reference[1][i] == r for i, r in kept.items() if i < FLIGHTS)
    _, alive = psutil.wait_procs(workers, timeout=WAIT_LIMIT_S)
    assert not alive, 'worker processes left running'


def test_against_a_separately_started_scheduler_and_worker(campaign_file, reference, tmp_path):
    dask = [sys.executable, '-m', 'distributed.cli.dask_scheduler']
    scheduler_file = tmp_path / 'scheduler.json'
    # Started as docs/campaigns.md says, away from the checkout: the flight code comes from
    # the installed environment alone.
    started = [subprocess.Popen(
        [*dask, '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
         '--scheduler-file', str(scheduler_file)], cwd=tmp_path,
        stdout=subprocess.DEVNULL, stderr=(tmp_path / 'scheduler.log').open('w'))]
    try:
        def scheduler_address() -> str | None:
            # The scheduler creates the file before it writes it: an empty file is not done.
            try:
                return json.loads(scheduler_file.read_text()).get('address')
            except (FileNotFoundError, json.JSONDecodeError):
                return None

        deadline = time.monotonic() + CLI_LIMIT_S
        while (address := scheduler_address()) is None:
            assert started[0].poll() is None, (tmp_path / 'scheduler.log').read_text()[-3000:]
            assert time.monotonic() < deadline, 'no scheduler file'
            time.sleep(0.1)
        assert address.startswith('tcp://127.0.0.1:')
        started.append(subprocess.Popen(
            [sys.executable, '-m', 'distributed.cli.dask_worker', address, '--nworkers', '1',
             '--nthreads', '1', '--no-dashboard'], cwd=tmp_path, stdout=subprocess.DEVNULL,
            stderr=(tmp_path / 'worker.log').open('w')))
        out = tmp_path / 'out'
        done = ivhm('campaign', str(campaign_file), '--scheduler', address, '--out', str(out))
        assert done.returncode == 0, done.stderr + (tmp_path / 'worker.log').read_text()[-3000:]
        assert results(out) == reference[1]
        assert json.loads((out / 'campaign.json').read_text())['workers'] == 1
    finally:
        for process in reversed(started):
            process.terminate()
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def test_write_error_stops_cleanly_and_resume_completes(campaign_file, reference, tmp_path):
    """A file-size limit (the kernel's EFBIG, as a full disk's ENOSPC) hit after a few
    flights: exit 1 with one line, the whole flights before it kept; --resume with room
    flies only the missing flights."""
    ref = reference[1]
    line_bytes = min(len(json.dumps(r)) for r in ref.values())
    limit = int(2.5 * line_bytes)
    run = subprocess.run(['prlimit', f'--fsize={limit}', sys.executable, str(IVHM), 'campaign',
                          str(campaign_file), '--workers', '1', '--out', str(tmp_path)],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 1, run.stderr
    message = [line for line in run.stderr.splitlines() if line.startswith('ivhm.py')]
    assert len(message) == 1 and 'flights.jsonl' in message[0] and '--resume' in message[0]
    kept = results(tmp_path)
    kept_text = (tmp_path / 'flights.jsonl').read_text()
    assert 1 <= len(kept) <= 2 and all(ref[i] == r for i, r in kept.items())
    assert not (tmp_path / 'campaign.json').exists()
    again = ivhm('campaign', str(campaign_file), '--workers', '1', '--out', str(tmp_path))
    assert again.returncode == 2 and '--resume' in again.stderr
    other = ivhm('campaign', str(campaign_file), '--resume', '--seed', '6', '--out', str(tmp_path))
    assert other.returncode == 2 and 'seed' in other.stderr
    resumed = ivhm('campaign', str(campaign_file), '--workers', '1', '--resume',
                   '--out', str(tmp_path))
    assert resumed.returncode == 0, resumed.stderr
    assert (tmp_path / 'flights.jsonl').read_text().startswith(kept_text)
    assert results(tmp_path) == ref   # no flight twice


def test_resumed_campaign_gives_the_same_campaign_json(campaign_file, reference, tmp_path):
    """What an interrupted campaign leaves (some flights, in the order they finished, an
    unfinished last line) completed by --resume: the same campaign.json as the campaign
    flown without a stop."""
    ref_out, _ = reference
    lines = (ref_out / 'flights.jsonl').read_text().splitlines(keepends=True)
    (tmp_path / 'spec.json').write_text((ref_out / 'spec.json').read_text())
    (tmp_path / 'flights.jsonl').write_text(''.join([lines[5], lines[2], lines[6]])
                                            + lines[0][:40])
    resumed = ivhm('campaign', str(campaign_file), '--workers', '2', '--resume',
                   '--out', str(tmp_path))
    assert resumed.returncode == 0, resumed.stderr
    assert f'{FLIGHTS}/{FLIGHTS} flights' in resumed.stderr
    order = [json.loads(line)['index'] for line in (tmp_path / 'flights.jsonl').open()]
    assert order[:3] == [json.loads(lines[i])['index'] for i in (5, 2, 6)]
    assert statistics(tmp_path) == statistics(ref_out)


BAD = {
    'unknown field': ('flight: 3\n', [], 'unknown field'),
    'bad range': ('faults: {thrust_loss: [3, 1]}\n', [], 'faults.thrust_loss'),
    'bad grade': ('noise: {grade: consumer}\n', [], 'noise.grade'),
    'bad option': ('faults: {}\n', ['--estimator', 'window=3'], '--estimator window'),
    'bad scheduler': ('faults: {}\n', ['--scheduler', 'localhost:8786'], 'tcp://'),
    'zero workers': ('faults: {}\n', ['--workers', '0'], '--workers'),
}


@pytest.mark.parametrize('text,extra,needle', BAD.values(), ids=BAD.keys())
def test_bad_campaign_exit_2_one_line(tmp_path, text, extra, needle):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    done = ivhm('campaign', str(path), *extra, '--out', str(tmp_path / 'out'))
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and needle in done.stderr
    assert not (tmp_path / 'out').exists()


def test_report_of_a_campaign(reference, tmp_path):
    out, _ = reference
    done = ivhm('report', str(out), '--out', str(tmp_path))
    assert done.returncode == 0, done.stderr
    for name in ('detection_probability', 'detection_delay', 'nees', 'error_vs_bound',
                 'false_alarms', 'healthy_qq'):
        assert (tmp_path / f'{name}.png').stat().st_size > 10_000
