"""Recovery of damaged bags (bag.read_bag): for 32 seeded damages (truncations, flipped
bytes, damaged record headers) the messages recovered are exactly those of the chunks
whose CRC is valid, as an independent reading over the intact bag's chunk index finds
them (the mcap library's own record and chunk decoders at each indexed offset), and every
problem is stated in the reader's own words."""
from __future__ import annotations

import io
import re
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from ivhm_bag import bag
from ivhm_common import bus

DAMAGES = 32
KINDS = ('truncation', 'flipped byte', 'record header')
#: Every problem the reader states, in its own words (no decoder's text).
PROBLEM = re.compile(
    r'chunk \d+ at byte \d+ \(bytes \d+\.\.\d+, log time \d+\.\.\d+ ns\) skipped: '
    r'(CRC mismatch|its records do not decompress or parse)'
    r'|bytes \d+\.\.\d+ skipped: no valid record there'
    r'|truncated at byte \d+: the writer did not close the bag(; bytes \d+\.\.\d+ hold no '
    r'complete record)?'
    r'|\d+ messages on channels whose definition was lost')


SAMPLES = 400


def write_flight(path: Path) -> None:
    """A bag of SAMPLES 10 Hz samples of the bus topics, with metadata before and an
    attachment among the chunks, as the recorder writes them; the CDR is a stamp and
    seeded bytes (the reader never decodes it)."""
    rng = np.random.default_rng(2026)
    with bag.BagWriter(path) as writer:
        writer.add_metadata('run', {'command': 'run', 'scenario': 'paper'})
        for topic in bus.BUS_TOPICS:
            writer.add_topic(topic.name, topic.type, [bag.QosOffer()])
        for k in range(SAMPLES):
            stamp = bytes(np.array([k // 10, (k % 10) * 100_000_000], '<u4').tobytes())
            for topic in bus.BUS_TOPICS:
                writer.write(topic.name, k * 100_000_000,
                             b'\x00\x01\x00\x00' + stamp + rng.bytes(int(rng.integers(8, 200))))
            if k == SAMPLES // 2:
                writer.add_attachment('notes.txt', 'text/plain', b'half way')


@pytest.fixture(scope='module')
def intact(tmp_path_factory) -> tuple[bytes, list, dict[int, str]]:
    """The bag's bytes, its chunk index and its topics by channel id."""
    path = tmp_path_factory.mktemp('recovery') / 'flight.mcap'
    write_flight(path)
    with path.open('rb') as file:
        summary = make_reader(file).get_summary()
    topics = {channel.id: channel.topic for channel in summary.channels.values()}
    return path.read_bytes(), summary.chunk_indexes, topics


def damage(data: bytes, chunk_indexes: list, seed: int) -> tuple[str, bytes]:
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    first = min(c.chunk_start_offset for c in chunk_indexes)   # after magic and header
    damaged = bytearray(data)
    if kind == 'truncation':
        return kind, bytes(damaged[:int(rng.integers(first, len(data)))])
    if kind == 'flipped byte':
        damaged[int(rng.integers(first, len(data)))] ^= int(rng.integers(1, 256))
    else:   # a chunk's opcode or length
        chunk = chunk_indexes[int(rng.integers(len(chunk_indexes)))]
        damaged[chunk.chunk_start_offset + int(rng.integers(9))] ^= int(rng.integers(1, 256))
    return kind, bytes(damaged)


def valid_chunk_messages(data: bytes, chunk_indexes: list, topics: dict[int, str]) -> Counter:
    """(topic, log time, bytes) of every message in an indexed chunk that is whole and
    passes its CRC in ``data``: the mcap library's decoders at the index's offsets."""
    found: Counter = Counter()
    for index in chunk_indexes:
        record = data[index.chunk_start_offset:index.chunk_start_offset + index.chunk_length]
        stream = ReadDataStream(io.BytesIO(record))
        try:
            if len(record) < index.chunk_length or stream.read1() != 0x06 \
                    or stream.read8() != index.chunk_length - 9:
                continue
            inner = breakup_chunk(Chunk.read(stream), validate_crc=True)
        except Exception:   # whatever the library raises: its verdict that the chunk is bad
            continue
        found.update((topics[m.channel_id], m.log_time, m.data)
                     for m in inner if isinstance(m, Message))
    return found


@pytest.mark.parametrize('seed', range(DAMAGES))
def test_every_valid_chunk_is_recovered_and_nothing_else(intact, tmp_path, seed):
    data, chunk_indexes, topics = intact
    kind, damaged = damage(data, chunk_indexes, seed)
    path = tmp_path / 'damaged.mcap'
    path.write_bytes(damaged)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        recording = bag.read_bag(path)
    recovered = Counter((m.topic, m.log_time_ns, m.data) for m in recording)
    assert recovered == valid_chunk_messages(damaged, chunk_indexes, topics), kind
    for problem in recording.problems:
        assert PROBLEM.fullmatch(problem), problem
    assert bool(caught) == bool(recording.problems)
    if kind == 'truncation':
        assert recording.truncated


def test_the_damages_lose_chunks_and_skip_bytes(intact, tmp_path):
    """The 32 damages are not all harmless: some lose chunks, some make the reader skip."""
    data, chunk_indexes, topics = intact
    whole = valid_chunk_messages(data, chunk_indexes, topics).total()
    lost, skipped = 0, 0
    for seed in range(DAMAGES):
        _, damaged = damage(data, chunk_indexes, seed)
        lost += valid_chunk_messages(damaged, chunk_indexes, topics).total() < whole
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', bag.BagWarning)
            path = tmp_path / f'{seed}.mcap'
            path.write_bytes(damaged)
            recording = bag.read_bag(path)
        skipped += any('skipped: no valid record' in p for p in recording.problems)
    assert lost >= DAMAGES // 2 and skipped >= 1


def test_a_file_that_is_not_mcap_is_refused(tmp_path):
    path = tmp_path / 'notes.mcap'
    path.write_bytes(b'no bag here' * 100)
    with pytest.raises(bag.BagError, match='not an MCAP file'):
        bag.read_bag(path)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(bag.BagError, match='a directory without metadata.yaml or .mcap files'):
        bag.read_bag(tmp_path / 'empty')
    with pytest.raises(bag.BagError, match='not an MCAP file'):
        bag.read_bag(tmp_path)   # a directory of .mcap files: read as the parts of one bag
