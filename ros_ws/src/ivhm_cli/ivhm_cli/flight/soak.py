"""The soak of ``ivhm replay BAG --loop N``: every node's memory and CPU sampled while the
loops run, the figures per node, and the central node's updates cut into loops for
summary.json's ``soak`` (docs/soak.md). ROS-free."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

from ivhm_cli.flight.resources import process_sample

#: Wall time between two resource samples (s).
SAMPLE_PERIOD_S = 1.0
#: The Python heap's growth is counted from the end of this loop: the first loop leaves
#: what a first flight creates once (caches, compiled kernels), the second what the first
#: new flight does (the estimator replaced, the joiners' flight state).
HEAP_BASELINE_LOOP = 2


@dataclass(frozen=True)
class Sample:
    """One node at one moment."""

    wall_s: float       # since the sampler started
    rss_kb: int
    cpu_s: float
    received: int       # messages received so far (all its input topics)
    python_heap_bytes: int | None = None   # while the nodes trace their heap


@dataclass(frozen=True)
class NodeProgress:
    """What a node's counts file says at one moment."""

    received: int
    python_heap_bytes: int | None = None


class ResourceSampler:
    """Samples of node processes: ``sample(pids, progress)`` with the pid of each node by
    name and a function giving its :class:`NodeProgress` (None before its first counts);
    at most one sample per SAMPLE_PERIOD_S unless forced."""

    def __init__(self, period_s: float = SAMPLE_PERIOD_S):
        self.period_s = period_s
        self.samples: dict[str, list[Sample]] = {}
        self._start = time.monotonic()
        self._last: float | None = None

    def sample(self, pids: dict[str, int], progress: Callable[[str], NodeProgress | None],
               force: bool = False) -> None:
        now = time.monotonic()
        if not force and self._last is not None and now - self._last < self.period_s:
            return
        self._last = now
        for name, pid in pids.items():
            process, counts = process_sample(pid), progress(name)
            if process is not None and counts is not None:
                self.samples.setdefault(name, []).append(
                    Sample(round(now - self._start, 3), process.rss_kb, process.cpu_s,
                           counts.received, counts.python_heap_bytes))


def _cpu_per_message_us(first: Sample, last: Sample) -> float | None:
    messages = last.received - first.received
    return 1e6 * (last.cpu_s - first.cpu_s) / messages if messages > 0 else None


def soak_figures(samples: Sequence[Sample], loops: int) -> dict:
    """RSS (kB) after the first loop and at the end, and CPU per received message (us)
    over the first loop and over the last, of one node. A loop's bounds are where the
    node's received count passes multiples of total / loops (the node's own progress: the
    player runs ahead of the nodes)."""
    total = samples[-1].received
    per_loop = total / loops

    def first_at(count: float) -> Sample:
        return next(s for s in samples if s.received >= count)

    started = next(s for s in samples if s.received > 0)
    after_first, before_last = first_at(per_loop), first_at((loops - 1) * per_loop)
    figures = {
        'received': total,
        'rss_kb_after_first_loop': after_first.rss_kb,
        'rss_kb_end': samples[-1].rss_kb,
        'rss_growth_kb': samples[-1].rss_kb - after_first.rss_kb,
        'cpu_us_per_message_first_loop': _cpu_per_message_us(started, after_first),
        'cpu_us_per_message_last_loop': _cpu_per_message_us(before_last, samples[-1]),
        'samples': len(samples),
    }
    if samples[-1].python_heap_bytes is not None and loops >= HEAP_BASELINE_LOOP + 1:
        baseline = first_at(HEAP_BASELINE_LOOP * per_loop)
        figures.update(_heap_growth(baseline, samples[-1]))
    return figures


def _heap_growth(baseline: Sample, last: Sample) -> dict:
    grown, messages = (last.python_heap_bytes - baseline.python_heap_bytes,
                       last.received - baseline.received)
    return {'python_heap_bytes_baseline': baseline.python_heap_bytes,
            'python_heap_bytes_end': last.python_heap_bytes,
            'python_heap_growth_bytes_per_message': grown / messages if messages else None}


def split_loops(updates: Sequence[dict]) -> list[list[dict]]:
    """The updates of a looped replay, loop by loop: a loop starts where ``t`` goes back."""
    loops: list[list[dict]] = []
    for update in updates:
        if not loops or update['t'] <= loops[-1][-1]['t']:
            loops.append([])
        loops[-1].append(update)
    return loops


def soak_summary(updates: Sequence[dict], loops: int, sampler: ResourceSampler) -> dict:
    """summary.json's ``soak``: loops run, updates per loop, which loops' estimates equal
    the first's (every field of every update), and the figures and samples per node."""
    by_loop = split_loops(updates)
    return {
        'loops': loops,
        'loops_seen': len(by_loop),
        'updates_per_loop': [len(loop) for loop in by_loop],
        'equal_to_first': [loop == by_loop[0] for loop in by_loop],
        'nodes': {name: {**soak_figures(samples, loops),
                         'series': [asdict(s) for s in samples]}
                  for name, samples in sampler.samples.items() if samples[-1].received},
    }


def _per_message(value: float | None) -> str:
    return '-' if value is None else f'{value:.2f}'


def soak_table(soak: dict) -> str:
    """The soak's figures, one line per node."""
    def us(value: float | None) -> str:
        return '-' if value is None else f'{value:.0f}'

    heap = any('python_heap_growth_bytes_per_message' in node for node in soak['nodes'].values())
    head = (f"{'node':<15} {'received':>9} {'RSS kB loop 1':>14} {'RSS kB end':>11} "
            f"{'growth kB':>10} {'CPU us/msg loop 1':>18} {'last loop':>10}"
            + (f" {'heap B/msg':>11}" if heap else ''))
    lines = [f"soak: {soak['loops_seen']} of {soak['loops']} loops, updates per loop "
             f"{soak['updates_per_loop']}, estimates equal to the first loop's: "
             f"{sum(soak['equal_to_first'])} of {len(soak['equal_to_first'])}", head,
             '-' * len(head)]
    for name, node in soak['nodes'].items():
        lines.append(f"{name:<15} {node['received']:>9} {node['rss_kb_after_first_loop']:>14} "
                     f"{node['rss_kb_end']:>11} {node['rss_growth_kb']:>10} "
                     f"{us(node['cpu_us_per_message_first_loop']):>18} "
                     f"{us(node['cpu_us_per_message_last_loop']):>10}"
                     + (f" {_per_message(node.get('python_heap_growth_bytes_per_message')):>11}"
                        if heap else ''))
    return '\n'.join(lines)
