"""What a run's processes and its disk have to offer, from /proc and statvfs: the file system
a path is on with its free space (:func:`disk_of`), one process's memory and CPU time
(:func:`process_sample`). ROS-free."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


def mount_point(path: Path) -> Path:
    """The mount point of the file system ``path`` (or its nearest existing parent) is on."""
    mount = Path(path).resolve()
    while not mount.exists():
        mount = mount.parent
    while not os.path.ismount(mount):
        mount = mount.parent
    return mount


def disk_of(path: Path) -> str:
    """'MOUNT (TYPE, F kB free of S kB)' for the file system ``path`` is on."""
    mount = mount_point(path)
    fstype = '?'
    with open('/proc/mounts', encoding='utf-8') as mounts:
        for line in mounts:   # the last entry for a mount point is the one in effect
            fields = line.split()
            if len(fields) > 2 and fields[1] == str(mount):
                fstype = fields[2]
    stat = os.statvfs(mount)
    return (f'{mount} ({fstype}, {stat.f_bavail * stat.f_frsize // 1024} kB free of '
            f'{stat.f_blocks * stat.f_frsize // 1024} kB)')


@dataclass(frozen=True)
class ProcessSample:
    """One process at one moment: resident memory (kB) and CPU seconds (user + system)."""

    rss_kb: int
    cpu_s: float


def process_sample(pid: int) -> ProcessSample | None:
    """The process's VmRSS (/proc/PID/status) and utime + stime (/proc/PID/stat), or None
    once it is gone."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
        stat = Path(f'/proc/{pid}/stat').read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    rss_kb = next((int(line.split()[1]) for line in status.splitlines()
                   if line.startswith('VmRSS:')), None)
    if rss_kb is None:   # a zombie: the memory is gone
        return None
    # Fields 14 and 15 of proc(5) (utime, stime), counted after the ')' of the name.
    fields = stat.rsplit(')', 1)[1].split()
    return ProcessSample(rss_kb, (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK'))
