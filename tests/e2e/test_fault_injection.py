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
from ivhm_cli.flight import processes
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


#: The nodes of a ``run`` flight, by their log names.
NODES = ('recorder', 'propulsion_hm', 'gnc_hm', 'gimbal_hm', 'central_ivhm', 'ascent_prognosis',
         'ascent_sim')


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
    assert len(before) == len(NODES), before
    assert after == []
    # Each stopped itself, as a SIGINT would have stopped it.
    for name in NODES:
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
    # The dead run's domain, held meanwhile: a run set on a domain by ROS_DOMAIN_ID does
    # not lock it, and another test session on the machine could take it (seen once).
    with processes.hold_domain(int(domain), timeout_s=60.0):
        done = ivhm('run', '--scenario', str(scenario), '--duration', '30',
                    '--out', str(tmp_path), env={**cli_env(), 'ROS_DOMAIN_ID': domain})
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['domain_id'] == int(domain) and summary['lost'] == 0
    assert_estimates_equal_offline(summary['updates'], scenario, 30.0)


# ----------------------------------------------------------------------------- a foreign run
FOREIGN_AFTER_SAMPLES = 50
CONTAMINATED_S = 40.0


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
    ROS domain meanwhile by a player of its own, once the run's subscribers have matched
    (published before that, its samples would reach no one)."""
    from ivhm_cli.flight.nodes import BUS_SUBSCRIBERS
    out = tmp_path_factory.mktemp('contaminated')
    run = CliProcess('run', '--duration', str(CONTAMINATED_S), '--rate', '2', '--out', str(out))
    counts = wait_for_samples(run, out / 'counts' / 'gnc_hm.json', FOREIGN_AFTER_SAMPLES)
    player_counts = out / 'foreign_player.json'
    player = processes.start_node('ivhm_bag.player_node', domain_id=int(domain_of(counts['pid'])),
                                  log_dir=out / 'foreign_logs', name='foreign_player',
                                  params={'bag': str(foreign_bag), 'rate': 0.0,
                                          'counts_file': str(player_counts),
                                          # the run's subscribers matched before it plays
                                          'expected_subscribers': BUS_SUBSCRIBERS})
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
    assert_estimates_equal_offline(summary['updates'], SCENARIOS / 'paper.yaml', CONTAMINATED_S)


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


# ----------------------------------------------------------------------------- the matrix
#: Short flights at twice real time: each case is its own flight.
MATRIX_DURATION_S = 60.0
#: After the first update (25 s): a restarted central node has 32 s of new data left.
MATRIX_KILL_AFTER_SAMPLES = 280
MODULES = {'recorder': 'ivhm_bag.recorder_node', 'propulsion_hm': 'propulsion_hm.propulsion_node',
           'gnc_hm': 'gnc_hm.gnc_node', 'gimbal_hm': 'gimbal_hm.gimbal_node',
           'central_ivhm': 'central_ivhm.central_node', 'ascent_sim': 'ascent_sim.sim_node'}
RESTARTED = ('propulsion_hm', 'gnc_hm', 'gimbal_hm', 'central_ivhm', 'recorder')
#: A restarted central node needs a whole window (25 s) of new data, which starts only once
#: it has matched (what the health nodes published before is lost to it): a longer flight.
CENTRAL_DURATION_S = 80.0
WINDOW_S = 25.0


def node_pid(out: Path, name: str) -> int:
    return next(pid for pid, cmdline in processes_of(out) if f'-m {MODULES[name]} ' in cmdline)


def fly_with_fault(out: Path, fault, duration_s: float = MATRIX_DURATION_S) -> tuple:
    """A flight of the paper scenario with ``fault(run, out)`` done once the GN&C node has
    had MATRIX_KILL_AFTER_SAMPLES samples; its result and summary.json."""
    run = CliProcess('run', '--duration', str(duration_s), '--rate', '2', '--out', str(out))
    wait_for_samples(run, out / 'counts' / 'gnc_hm.json', MATRIX_KILL_AFTER_SAMPLES)
    fault(run, out)
    done = run.wait(300)
    summary_file = out / 'summary.json'
    return done, json.loads(summary_file.read_text()) if summary_file.exists() else None


@pytest.mark.parametrize('victim', RESTARTED)
def test_a_killed_node_is_restarted_and_the_flight_goes_on(victim, tmp_path):
    duration_s = CENTRAL_DURATION_S if victim == 'central_ivhm' else MATRIX_DURATION_S
    done, summary = fly_with_fault(
        tmp_path, lambda run, out: os.killpg(node_pid(out, victim), signal.SIGKILL), duration_s)
    assert done.returncode == 1, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(f'ivhm.py: failed: node {victim} died during the flight and was '
                           f'restarted; the flight went on to t = {duration_s - 0.1:.1f} s'
                           ), last
    assert 'Traceback' not in done.stderr
    assert [(e['event'], e['node']) for e in summary['events'] if 'node' in e] == [
        ('died', victim), ('restarted', victim)]
    times = [u['t'] for u in summary['updates']]
    # Updates before the death and after it (the first the filling window's alarm of the
    # paper's faults at 5.0 s), the first after within one window (25 s) of the new data;
    # the central node's earlier updates kept.
    assert times[0] == pytest.approx(5.0) and times == sorted(set(times))
    after = [t for t in times if t > MATRIX_KILL_AFTER_SAMPLES * bus.SAMPLE_INTERVAL_S]
    assert after, times
    if victim == 'central_ivhm':   # its first update within one window of its new data
        again = json.loads((tmp_path / 'counts' / 'central_ivhm.2.json').read_text())
        first_new_s = again['newest_stamp_s'] - (
            again['received'][bus.GNC_RESIDUAL.name] - 1) * bus.SAMPLE_INTERVAL_S
        assert after[0] <= first_new_s + WINDOW_S + 10.0, (times, first_new_s)
    assert (tmp_path / 'figures' / 'report.html').exists()
    assert f'event: {victim} restarted' in done.stdout
    if victim == 'recorder':
        split_bag_replays_as_one(tmp_path, summary)


def split_bag_replays_as_one(out: Path, summary: dict) -> None:
    """The restarted recorder went on in flight_1.mcap beside flight.mcap, each with the
    run's records; replayed as one (the run's directory, a bag directory), the split bag
    gives the estimates of one unbroken bag of the same samples."""
    from ivhm_cli.results import provenance
    from ivhm_bag import bag
    assert summary['bag_files'] == [str(out / 'flight.mcap'), str(out / 'flight_1.mcap')]
    parts = [bag.read_bag_file(p) for p in summary['bag_files']]
    assert all(provenance.SCENARIO_RECORD in part.metadata for part in parts)
    assert all(part.messages for part in parts)
    split = bag.read_bag(out / 'flight.mcap')
    whole = out / 'unbroken' / 'flight.mcap'
    whole.parent.mkdir()
    with bag.BagWriter(whole) as writer:
        for topic, type_name in split.topics.items():
            writer.add_topic(topic, type_name, [bag.QosOffer()])
        for message in split:
            writer.write(message.topic, message.log_time_ns, message.data)
    replays = []
    for source in (out, whole):
        target = out / f'replay_{source.name}'
        done = ivhm('replay', str(source), '--out', str(target))
        assert done.returncode == 0, done.stderr
        replays.append(json.loads((target / 'summary.json').read_text())['updates'])
    assert replays[0] and [u['estimate'] for u in replays[0]] == [u['estimate'] for u in replays[1]]


def test_a_killed_simulator_ends_the_flight_with_its_summary(tmp_path):
    done, summary = fly_with_fault(
        tmp_path, lambda run, out: os.killpg(node_pid(out, 'ascent_sim'), signal.SIGKILL))
    assert done.returncode == 1, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    what = 'the simulator (ascent_sim)'
    assert last.startswith(f'ivhm.py: failed: {what} died (exit status -9): the flight '
                           f'ended at t = '), last
    assert 'kept ' in last and 'Traceback' not in done.stderr
    assert summary['failure'].startswith(what) and summary['updates']
    assert summary['updates'][0]['t'] == pytest.approx(5.0)   # the filling window's alarm
    assert (tmp_path / 'figures' / 'report.html').exists()


def test_a_stopped_health_node_is_stale_then_catches_up(tmp_path):
    def pause(run, out):
        pid = node_pid(out, 'gimbal_hm')
        os.killpg(pid, signal.SIGSTOP)
        time.sleep(8.0)
        os.killpg(pid, signal.SIGCONT)

    done, summary = fly_with_fault(tmp_path, pause)
    assert done.returncode == 0, done.stderr
    stale = [e for e in summary['events'] if e['event'] == 'input stale']
    assert {e['topic'] for e in stale} >= {bus.GIMBAL_RESIDUAL.name}
    assert 'STALE from t = ' in done.stdout
    assert summary['lost'] == 0
    assert_estimates_equal_offline(summary['updates'], SCENARIOS / 'paper.yaml',
                                   MATRIX_DURATION_S)


def test_a_terminated_launcher_stops_in_order_and_writes_its_summary(tmp_path):
    done, summary = fly_with_fault(tmp_path, lambda run, out: os.kill(run.pid, signal.SIGTERM))
    assert done.returncode == 143, done.stderr
    assert summary['interrupted'] and summary['lost'] == 0
    assert set(summary['stopped_by'].values()) <= {'SIGINT', 'exited'}
    assert processes_of(tmp_path) == []
