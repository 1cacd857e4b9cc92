"""The append-only line files of the nodes (the central node's updates, the prognosis
records) lose no line when the disk is full for a while: what a write could not take is
written before the next line, or at close."""
import errno

from ivhm_common.node_support import LineFile


def on_full_disk(lines: LineFile, room: int) -> 'FullDisk':
    lines._file.close()
    lines._file = FullDisk(room)
    return lines._file


class FullDisk:
    """A file whose writes take ``room`` bytes, then fail with ENOSPC until ``room`` grows."""

    def __init__(self, room: int):
        self.room, self.data, self.closed = room, b'', False

    def write(self, data: bytes) -> int:
        if self.room == 0:
            raise OSError(errno.ENOSPC, 'No space left on device')
        taken = data[:self.room]
        self.data += taken
        self.room -= len(taken)
        return len(taken)

    def close(self):
        self.closed = True


def test_lines_a_full_disk_refused_are_written_in_order_once_there_is_room(tmp_path):
    lines = LineFile(tmp_path / 'updates.jsonl')
    disk = on_full_disk(lines, room=12)
    assert lines.append('{"t": 5.0}')                    # 11 bytes: fits
    assert not lines.append('{"t": 25.0}')               # 1 byte of it, then full
    assert not lines.append('{"t": 35.0}')
    assert disk.data == b'{"t": 5.0}\n{'
    disk.room = 1000                                     # the recorder freed its reserve
    assert lines.append('{"t": 45.0}')
    assert disk.data == b'{"t": 5.0}\n{"t": 25.0}\n{"t": 35.0}\n{"t": 45.0}\n'


def test_close_writes_what_is_kept(tmp_path):
    path = tmp_path / 'updates.jsonl'
    lines = LineFile(path)
    disk = on_full_disk(lines, room=0)
    assert not lines.append('{"t": 365.0}')
    disk.room = 100
    assert lines.close() and disk.closed
    assert disk.data == b'{"t": 365.0}\n'


def test_a_real_file_gets_every_line(tmp_path):
    path = tmp_path / 'updates.jsonl'
    lines = LineFile(path)
    for t in (5.0, 25.0):
        assert lines.append(f'{{"t": {t}}}')
    assert path.read_bytes() == b'{"t": 5.0}\n{"t": 25.0}\n'   # on disk before close
    assert lines.close()
