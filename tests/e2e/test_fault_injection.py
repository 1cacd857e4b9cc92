"""Faults injected into running flights: a killed launcher, its nodes' fate and the next
run on the same ROS domain. What each fault must lead to: docs/data_path.md ("When a
process dies")."""
from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from helpers import SCENARIOS, CliProcess, assert_estimates_equal_offline, cli_env, ivhm
from ivhm_common import bus

#: After the launcher's death, how long its nodes may take to be gone (s): the issue's
#: figure, an outcome to check rather than a timing to measure.
ORPHAN_LIMIT_S = 3.0
KILL_AFTER_SAMPLES = 150


def processes_of(out: Path) -> list[tuple[int, str]]:
    """Every live process whose command line names ``out`` (each node of a run has its
    counts file or its bag there)."""
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
            state = (entry / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except OSError:
            continue
        if str(out) in cmdline and state != 'Z':
            found.append((int(entry.name), cmdline))
    return found


def wait_for_samples(run: CliProcess, counts_file: Path, samples: int) -> dict:
    """The node's counts once it has received ``samples`` vehicle states."""
    deadline = time.monotonic() + 240.0
    while time.monotonic() < deadline:
        assert run.poll() is None, f'the run ended first:\n{run.stderr()[-3000:]}'
        counts = json.loads(counts_file.read_text()) if counts_file.exists() else {}
        if counts.get('received', {}).get(bus.VEHICLE_STATE.name, 0) >= samples:
            return counts
        time.sleep(0.05)
    pytest.fail(f'{counts_file.name}: no {samples} samples', pytrace=False)


def domain_of(pid: int) -> str:
    environ = Path(f'/proc/{pid}/environ').read_bytes().split(b'\0')
    return next(v.split(b'=', 1)[1].decode() for v in environ if v.startswith(b'ROS_DOMAIN_ID='))


@pytest.fixture(scope='module')
def killed_launcher(tmp_path_factory):
    out = tmp_path_factory.mktemp('killed-launcher')
    run = CliProcess('run', '--duration', '60', '--rate', '2', '--out', str(out))
    counts = wait_for_samples(run, out / 'counts' / 'gnc_hm.json', KILL_AFTER_SAMPLES)
    domain = domain_of(counts['pid'])
    before = [p for p in processes_of(out) if p[0] != run.pid]   # the nodes
    os.kill(run.pid, signal.SIGKILL)
    run.wait(30)
    time.sleep(ORPHAN_LIMIT_S)
    return out, domain, before, processes_of(out)


def test_no_node_outlives_its_launcher_by_3_s(killed_launcher):
    out, _, before, after = killed_launcher
    assert len(before) == 6, before
    assert after == []
    # Each stopped itself, as a SIGINT would have stopped it.
    for name in ('recorder', 'propulsion_hm', 'gnc_hm', 'gimbal_hm', 'central_ivhm', 'ascent_sim'):
        log = (out / 'logs' / f'{name}.log').read_text()
        assert 'the launcher is gone: stopping' in log, name


def test_the_killed_runs_bag_is_readable(killed_launcher):
    from ivhm_bag.bag import read_bag
    out, *_ = killed_launcher
    recording = read_bag(out / 'flight.mcap')
    states = sum(m.topic == bus.VEHICLE_STATE.name for m in recording)
    assert states >= KILL_AFTER_SAMPLES and recording.problems == []


def test_the_next_run_on_the_same_domain_equals_offline(killed_launcher, tmp_path):
    _, domain, *_ = killed_launcher
    scenario = SCENARIOS / 'nominal.yaml'
    done = ivhm('run', '--scenario', str(scenario), '--duration', '30', '--out', str(tmp_path),
                env=cli_env(ROS_DOMAIN_ID=domain))
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['domain_id'] == int(domain) and summary['lost'] == 0
    assert_estimates_equal_offline(summary['updates'], scenario, 30.0)


# ----------------------------------------------------------------------------- a foreign run
FOREIGN_AFTER_SAMPLES = 50


@pytest.fixture(scope='module')
def foreign_bag(tmp_path_factory):
    """Another flight's bag (the nominal scenario, 30 s)."""
    out = tmp_path_factory.mktemp('foreign')
    done = ivhm('run', '--scenario', str(SCENARIOS / 'nominal.yaml'), '--duration', '30',
                '--out', str(out))
    assert done.returncode == 0, done.stderr
    return out / 'flight.mcap'


@pytest.fixture(scope='module')
def contaminated_run(foreign_bag, tmp_path_factory):
    """The paper flight, 40 s at twice real time, with the foreign bag replayed into its
    ROS domain meanwhile by a player of its own."""
    from ivhm_app import processes
    out = tmp_path_factory.mktemp('contaminated')
    run = CliProcess('run', '--duration', '40', '--rate', '2', '--out', str(out))
    counts = wait_for_samples(run, out / 'counts' / 'gnc_hm.json', FOREIGN_AFTER_SAMPLES)
    player_counts = out / 'foreign_player.json'
    player = processes.start_node('ivhm_bag.player_node', domain_id=int(domain_of(counts['pid'])),
                                  log_dir=out / 'foreign_logs', name='foreign_player',
                                  params={'bag': str(foreign_bag), 'rate': 0.0,
                                          'counts_file': str(player_counts)})
    done = run.wait(300)
    player.stop()
    return done, json.loads((out / 'summary.json').read_text()), json.loads(
        player_counts.read_text())


def test_every_foreign_sample_is_dropped_and_counted(contaminated_run):
    done, summary, player = contaminated_run
    assert done.returncode == 0, done.stderr
    published = player['published']
    assert published[bus.VEHICLE_STATE.name] == 300
    for topic in bus.BUS_TOPICS:
        expected = {name: published[topic.name] for name in bus.CONSUMERS.get(topic.name, ())}
        assert summary['topics'][topic.name]['foreign'] == {**expected,
                                                            'recorder': published[topic.name]}
    assert summary['lost'] == 0


def test_the_estimates_equal_offline_despite_the_foreign_run(contaminated_run):
    _, summary, _ = contaminated_run
    assert_estimates_equal_offline(summary['updates'], SCENARIOS / 'paper.yaml', 40.0)


def test_the_bag_holds_none_of_the_foreign_run(contaminated_run):
    from ivhm_bag.bag import read_bag
    from ivhm_common.bus_msgs import run_id_of
    _, summary, _ = contaminated_run
    recording = read_bag(Path(summary['bag']))
    assert {run_id_of(m.data) for m in recording if m.topic != bus.CLOCK.name} == {
        summary['run_id']}
    for topic, entry in summary['topics'].items():
        if 'published' in entry:
            assert entry['recorded'] == entry['published'], topic
