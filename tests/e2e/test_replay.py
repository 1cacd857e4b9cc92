"""Integration: ``ivhm.py replay`` (real processes) replays a recorded flight's vehicle bus
through fresh health and central nodes and reproduces its estimates; a truncated bag is
replayed up to its last complete chunk and a chunk with a bad CRC is skipped, both
reported on stderr."""
from __future__ import annotations

import json
import shutil
import struct
import warnings
import zlib
from pathlib import Path
from typing import NamedTuple

import pytest
import yaml
import zstandard

from ascent_sim.scenario import Scenario
from ivhm_bag import bag
from helpers import ROOT, ivhm
from ivhm_common import bus
from ivhm_cli.results.summary import estimate_table, updates_from_bag

FLIGHT_S = 40
RELATIVE_TOLERANCE = 1e-9
_CHUNK_OPCODE = 0x06
_FOOTER_OPCODE = 0x02



def read(path: Path) -> bag.Bag:
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bag.BagWarning)
        return bag.read_bag(path)


def bus_messages(recording: bag.Bag) -> dict[str, list[tuple[int, bytes]]]:
    """(stamp ns, CDR bytes) per bus topic, in recorded order."""
    return {t.name: [(m.log_time_ns, m.data) for m in recording if m.topic == t.name]
            for t in bus.BUS_TOPICS}


@pytest.fixture(scope='module')
def flights(tmp_path_factory) -> dict[str, Path]:
    """An original 40 s flight and its replay (directories)."""
    tmp = tmp_path_factory.mktemp('replay')
    run = ivhm('run', '--duration', str(FLIGHT_S), '--out', str(tmp / 'orig'))
    assert run.returncode == 0, run.stderr
    replay = ivhm('replay', str(tmp / 'orig' / 'flight.mcap'), '--out', str(tmp / 'replay'))
    return {'tmp': tmp, 'orig': tmp / 'orig', 'replay': tmp / 'replay', 'result': replay}


def test_replay_publishes_the_recorded_bytes_unchanged(flights):
    result = flights['result']
    assert result.returncode == 0, result.stderr
    original = bus_messages(read(flights['orig'] / 'flight.mcap'))
    replayed = bus_messages(bag.read_bag(flights['replay'] / 'replay.mcap', strict=True))
    for topic in bus.BUS_TOPICS:
        assert len(original[topic.name]) == FLIGHT_S * 10, topic.name
        assert replayed[topic.name] == original[topic.name], topic.name


def test_replay_reproduces_the_estimates(flights):
    assert flights['result'].returncode == 0, flights['result'].stderr
    original = json.loads((flights['orig'] / 'summary.json').read_text())
    replay = json.loads((flights['replay'] / 'summary.json').read_text())
    assert set(original) <= set(replay)   # the same format as run's
    assert replay['lost'] == 0
    assert replay['scenario'] == original['scenario']
    assert replay['duration_s'] == pytest.approx(original['duration_s'], abs=1e-9)
    for fact in ('staging_time_s', 'cutoff_time_s', 'orbit_nmi'):
        assert replay[fact] == original[fact]
    assert replay['bag_problems'] == []
    assert len(replay['updates']) == len(original['updates'])
    # The paper's faults from lift-off alarmed at 5.0 s by the filling window, then the
    # scheduled updates.
    assert [(u['t'], u['kind']) for u in original['updates']] == [(5.0, 'alarm')] + [
        (25.0 + 10 * k, 'scheduled') for k in range((FLIGHT_S - 25) // 10 + 1)]
    for mine, theirs in zip(replay['updates'], original['updates']):
        assert mine['t'] == theirs['t'] and mine['window'] == theirs['window']
        assert mine['seeded'] == theirs['seeded']
        for key in ('estimate', 'sigma'):
            assert set(mine[key]) == set(bus.FAULTS)
            for fault in bus.FAULTS:
                assert mine[key][fault] == pytest.approx(theirs[key][fault],
                                                         rel=RELATIVE_TOLERANCE, abs=0.0)
    # The same from the bags themselves (summary.json rounds nothing, but check the source).
    scenario = Scenario(name=original['scenario'])
    from_bags = [updates_from_bag(bag.read_bag(flights[k] / name), scenario)
                 for k, name in (('orig', 'flight.mcap'), ('replay', 'replay.mcap'))]
    assert [u['estimate'] for u in from_bags[0]] == [u['estimate'] for u in from_bags[1]]
    assert [u['sigma'] for u in from_bags[0]] == [u['sigma'] for u in from_bags[1]]
    assert estimate_table(replay['updates']) in flights['result'].stdout


def test_truncated_bag_replays_its_readable_prefix(flights):
    data = (flights['orig'] / 'flight.mcap').read_bytes()
    # Cut in the middle of the first chunk (in file order) with messages of 60 % of the
    # flight: where the bus samples lie in the file depends on how far the pipeline lagged.
    cut_ns = int(0.6 * FLIGHT_S * 1e9)
    chunk = next(c for c in _chunk_records(data) if c.start_ns <= cut_ns <= c.end_ns)
    truncated = flights['tmp'] / 'truncated' / 'flight.mcap'
    truncated.parent.mkdir()
    truncated.write_bytes(data[:chunk.data_at + chunk.data_length // 2])
    readable = bus_messages(read(truncated))
    assert 0 < len(readable[bus.CLOCK.name]) < FLIGHT_S * 10

    rate = 20.0   # and paced: the readable ~33 s of stamps take >= 1.6 s
    out = flights['tmp'] / 'truncated_replay'
    result = ivhm('replay', str(truncated), '--out', str(out), '--rate', str(rate))
    assert result.returncode == 0, result.stderr
    warning = [line for line in result.stderr.splitlines() if 'warning' in line]
    assert len(warning) == 1 and 'truncated at byte' in warning[0], result.stderr
    replayed = bus_messages(read(out / 'replay.mcap'))
    assert replayed == readable
    stamps = [t for t, _ in readable[bus.CLOCK.name]]
    player = json.loads((out / 'counts' / f"{bus.NODE_NAMES['replay']}.json").read_text())
    assert player['wall_s'] >= (stamps[-1] - stamps[0]) / 1e9 / rate
    # The last replayed stamp: in file order the bus topics need not end together (each
    # reaches the recorder with its own delay at full speed).
    assert player['duration_s'] == max(t for msgs in readable.values() for t, _ in msgs) / 1e9
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_problems'] and 'truncated' in summary['bag_problems'][0]


class ChunkRecord(NamedTuple):
    """Where a chunk record of an MCAP file is, and what its header says."""

    at: int               # file offset of the record (opcode)
    start_ns: int         # message log-time range
    end_ns: int
    size: int             # uncompressed records
    crc: int
    data_at: int          # file offset of the compressed records
    data_length: int


def _chunk_records(data: bytes) -> list[ChunkRecord]:
    """The chunk records of an MCAP file, in file order (MCAP spec: Chunk record)."""
    found, pos = [], 8   # after the magic
    while pos + 9 <= len(data):
        opcode, (length,) = data[pos], struct.unpack_from('<Q', data, pos + 1)
        if opcode == _FOOTER_OPCODE:
            break
        if opcode == _CHUNK_OPCODE:
            at = pos + 9
            start_ns, end_ns, size, crc = struct.unpack_from('<QQQI', data, at)
            at += 28
            (compression_length,) = struct.unpack_from('<I', data, at)
            at += 4 + compression_length
            (records_length,) = struct.unpack_from('<Q', data, at)
            found.append(ChunkRecord(pos, start_ns, end_ns, size, crc, at + 8, records_length))
        pos += 9 + length
    return found


def _flip_so_that_the_crc_fails(data: bytearray, chunk: ChunkRecord) -> int:
    """Flip one bit of a chunk's zstd data such that it still decompresses, to other bytes:
    only the CRC can tell. Returns the file offset of the flipped byte."""
    start, length, size, crc = chunk.data_at, chunk.data_length, chunk.size, chunk.crc
    for offset in range(start + length // 2, start + length):
        trial = bytearray(data[start:start + length])
        trial[offset - start] ^= 0x01
        try:
            out = zstandard.ZstdDecompressor().decompress(bytes(trial), max_output_size=size)
        except zstandard.ZstdError:
            continue
        if len(out) == size and zlib.crc32(out) != crc:
            data[offset] ^= 0x01
            return offset
    raise AssertionError('no byte of the chunk decompresses when flipped')


def test_chunk_with_bad_crc_is_reported_and_skipped(flights):
    pristine = (flights['orig'] / 'flight.mcap').read_bytes()
    original = bus_messages(read(flights['orig'] / 'flight.mcap'))
    corrupted = flights['tmp'] / 'corrupted' / 'flight.mcap'
    corrupted.parent.mkdir()
    chunks = _chunk_records(pristine)
    # From the middle of the file on, the first chunk that holds vehicle-bus messages; at
    # full speed the bus can reach the recorder well ahead of the derived topics, so that
    # all its chunks lie in the first half: then the first of those.
    middle = len(chunks) // 2
    for index in [*range(middle, len(chunks)), *range(middle)]:
        data = bytearray(pristine)
        _flip_so_that_the_crc_fails(data, chunks[index])
        corrupted.write_bytes(bytes(data))
        readable = bus_messages(read(corrupted))
        if sum(map(len, readable.values())) < sum(map(len, original.values())):
            break
    else:
        raise AssertionError('no chunk of the second half holds bus messages')

    result = ivhm('replay', str(corrupted), '--out', str(flights['tmp'] / 'corrupted_replay'))
    assert result.returncode == 0, result.stderr
    warning = [line for line in result.stderr.splitlines() if 'warning' in line]
    assert len(warning) == 1, result.stderr
    assert f'chunk {index + 1} ' in warning[0] and 'skipped' in warning[0]
    assert 'at byte' not in warning[0] or f'at byte {chunks[index].at} ' in warning[0]
    assert 'crc' in warning[0].lower()
    replayed = bus_messages(read(flights['tmp'] / 'corrupted_replay' / 'replay.mcap'))
    # Every readable message, but a /clock whose stamp's state was in the lost chunk.
    states = {stamp for stamp, _ in readable[bus.VEHICLE_STATE.name]}
    assert replayed == {**readable, bus.CLOCK.name: [
        clock for clock in readable[bus.CLOCK.name] if clock[0] in states]}


@pytest.mark.parametrize('case', ['missing', 'not_mcap', 'directory', 'negative_rate'])
def test_bad_input_exits_2_with_one_line(case, tmp_path):
    bag_path = tmp_path / 'flight.mcap'
    extra = []
    if case == 'not_mcap':
        bag_path.write_text('not a bag\n')
    elif case == 'directory':
        bag_path.mkdir()
    elif case == 'negative_rate':
        bag_path.write_text('never read\n')
        extra = ['--rate', '-1']
    result = ivhm('replay', str(bag_path), '--out', str(tmp_path / 'out'), *extra,
                  timeout_s=60.0)
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert 'Traceback' not in result.stderr
    assert not (tmp_path / 'out').exists()


def test_player_order_is_stamp_then_the_simulators_topic_order():
    from ivhm_bag.playback import bus_messages as player_order

    def message(topic: str, t_ns: int, data: bytes = b'') -> bag.BagMessage:
        return bag.BagMessage(topic, dict((t.name, t.type) for t in bus.ALL_TOPICS)[topic],
                              t_ns, data)

    recorded = [message('/gimbal/servo', 0), message('/vehicle/state', 0),
                message('/gnc/residual', 0), message('/clock', 0),
                message('/vehicle/state', 100, b'first'), message('/clock', 100),
                message('/vehicle/state', 100, b'second')]
    recording = bag.Bag(path=Path('x.mcap'), messages=recorded,
                        topics={t.name: t.type for t in bus.ALL_TOPICS})
    assert [(m.topic, m.log_time_ns, m.data) for m in player_order(recording)] == [
        ('/clock', 0, b''), ('/vehicle/state', 0, b''), ('/gimbal/servo', 0, b''),
        ('/clock', 100, b''), ('/vehicle/state', 100, b'first'),
        ('/vehicle/state', 100, b'second')]
    recording.topics['/vehicle/accel'] = 'std_msgs/msg/String'
    with pytest.raises(bag.BagError, match='/vehicle/accel'):
        player_order(recording)


def test_flight_facts_stop_at_the_last_replayed_stamp():
    from ivhm_bag.playback import flight_facts
    original = {'scenario': 'paper', 'staging_time_s': 153.54, 'cutoff_time_s': 372.752,
                'orbit_nmi': [79.99, 150.01]}
    facts = list(original)
    # Cut-off falls between the last sample (372.7 s) and the next one.
    whole = {**original, 'duration_s': 372.70000000000005}
    assert flight_facts(whole, 372.7) == original
    assert flight_facts(whole, 200.0) == {'scenario': 'paper', 'staging_time_s': 153.54,
                                          'cutoff_time_s': None, 'orbit_nmi': None}
    assert flight_facts(original, 372.7) == {**original, 'cutoff_time_s': None,
                                             'orbit_nmi': None}   # duration unknown
    assert flight_facts({}, 10.0) == dict.fromkeys(facts)


def test_replay_of_a_bag_alone_reports_the_recorded_scenario(flights):
    alone = flights['tmp'] / 'alone'
    alone.mkdir()
    shutil.copy(flights['orig'] / 'flight.mcap', alone / 'flight.mcap')   # no summary.json
    result = ivhm('replay', str(alone / 'flight.mcap'), '--out', str(alone / 'replay'))
    assert result.returncode == 0, result.stderr
    assert "scenario 'paper'" in result.stdout and 'no scenario' not in result.stderr
    summary = json.loads((alone / 'replay' / 'summary.json').read_text())
    seeded = yaml.safe_load((ROOT / 'scenarios' / 'paper.yaml').read_text())['faults']
    assert summary['scenario'] == 'paper'
    assert [u['seeded'] for u in summary['updates']] == [
        {f: float(seeded.get(f, 0.0)) for f in bus.FAULTS}] * len(summary['updates'])
    original, replayed = (read(path).metadata for path in (
        alone / 'flight.mcap', alone / 'replay' / 'replay.mcap'))
    assert replayed['ivhm.scenario'] == original['ivhm.scenario']
    assert replayed['ivhm.run']['command'] == 'replay'
    assert replayed['ivhm.run']['replayed_bag'] == str(alone / 'flight.mcap')
    assert replayed['ivhm.run']['replayed_version'] == original['ivhm.run']['version']
