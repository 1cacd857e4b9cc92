"""The console progress of a distributed flight, from the files the central node and the
prognosis node append to: vehicle time diagnosed, real-time factor, every estimate update
with its alert levels and every prognosis."""
from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path

from ivhm_common import bus
from ivhm_cli.results import traffic
from ivhm_cli.results.summary import read_update_line


def central_updates_file(counts_dir: Path) -> Path:
    """Where the central node appends its updates (one JSON line each) during a run."""
    return counts_dir / f"{bus.NODE_NAMES['central_ivhm']}.updates.jsonl"


def prognosis_file(counts_dir: Path) -> Path:
    """Where the prognosis node appends its prognoses (one JSON line each) during a run."""
    return counts_dir / f"{bus.NODE_NAMES['ascent_prognosis']}.prognosis.jsonl"


class Progress:
    """Live progress from the central node's files: the vehicle time diagnosed so far
    (its counts file, every PROGRESS_PERIOD_S of vehicle time) with the real-time factor
    since the first sample, and every estimate update with its alert levels (the lines it
    appends to its updates file)."""

    PROGRESS_PERIOD_S = 30.0

    def __init__(self, counts_file: Path, updates_file: Path, prognosis_file: Path):
        self._counts_file = counts_file
        self._updates_file = updates_file
        self._prognosis_file = prognosis_file
        self._read_to = {updates_file: 0, prognosis_file: 0}   # bytes of each file shown
        self._first: tuple[float, float] | None = None   # (wall, vehicle time) of the first
        self._shown_t = -math.inf

    def show(self) -> None:
        t = (traffic.read_counts(self._counts_file) or {}).get('newest_stamp_s')
        if t is not None:
            now = time.monotonic()
            if self._first is None:
                self._first = (now, t)
            if t >= self._shown_t + self.PROGRESS_PERIOD_S:
                self._shown_t = t
                elapsed = now - self._first[0]
                rtf = f'  ({(t - self._first[1]) / elapsed:.1f}x real time)' if elapsed > 0 else ''
                print(f'  flight time {t:6.1f} s{rtf}', flush=True)
        for update, levels in self._new_lines(self._updates_file, read_update_line):
            print(f'    estimate t={update.t:.1f} s ' + ' '.join(
                f'{f}={update.estimate[f]:.3f}+-{update.sigma[f]:.2g} {levels[f]}'
                for f in bus.FAULTS), flush=True)
        for record in self._new_lines(self._prognosis_file, json.loads):
            print(f"    prognosis t={record['t']:.1f} s {record['advisory']}: "
                  f"{record['message']}", flush=True)

    def _new_lines(self, path: Path, parse: Callable[[str], object]) -> list:
        """What the complete lines appended to ``path`` since the last call parse to."""
        try:
            with path.open('rb') as file:
                file.seek(self._read_to[path])
                data = file.read()
        except FileNotFoundError:
            return []
        complete = data[:data.rfind(b'\n') + 1]
        self._read_to[path] += len(complete)
        parsed = []
        for line in complete.decode('utf-8', errors='replace').splitlines():
            try:
                parsed.append(parse(line))
            except (ValueError, TypeError, KeyError):
                continue   # a line cut short by a full disk: the summary reports it
        return parsed
