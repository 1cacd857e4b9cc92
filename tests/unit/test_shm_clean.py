"""The launcher's clean-up of Fast DDS shared memory at start (processes.clean_stale_shm):
only the files of owners that are gone (their ``_el`` lock free), as ``fastdds shm clean``."""
from __future__ import annotations

import fcntl

from ivhm_cli.flight import processes


def test_only_segments_whose_owner_is_gone_are_removed(tmp_path):
    for name in ('fastrtps_dead', 'fastrtps_dead_el', 'fastrtps_port7011', 'fastrtps_port7011_el',
                 'sem.fastrtps_port7011_mutex', 'fastrtps_live', 'fastrtps_live_el',
                 'fastrtps_nolock', 'sem.mp-other', 'other_segment', 'other_segment_el'):
        (tmp_path / name).write_bytes(b'x')
    with (tmp_path / 'fastrtps_live_el').open('rb') as held:
        fcntl.flock(held, fcntl.LOCK_EX)   # a live participant holds its lock
        assert processes.clean_stale_shm(tmp_path) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'fastrtps_live', 'fastrtps_live_el', 'fastrtps_nolock', 'other_segment',
        'other_segment_el', 'sem.mp-other']


def test_no_shared_memory_directory_is_nothing_to_clean(tmp_path):
    assert processes.clean_stale_shm(tmp_path / 'absent') == 0
