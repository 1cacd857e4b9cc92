"""The soak's figures from resource samples: loop bounds by the node's own received count,
RSS and CPU per message over the first and the last loop, and the Python heap's growth per
message after the second loop (when the nodes trace it)."""
from __future__ import annotations

import pytest

from ivhm_cli.flight.soak import HEAP_BASELINE_LOOP, Sample, soak_figures

PER_LOOP = 1000
LOOPS = 4


def samples(heap: bool) -> list[Sample]:
    """Two samples per loop (mid-loop and at its end); CPU 100 us per message in the first
    loop, 50 after; RSS +300 kB in the first loop, then +10 kB per loop; heap +1,000 bytes
    per loop after the second (1 byte per message)."""
    out = [Sample(0.0, 1000, 0.0, 0, 5000 if heap else None)]
    cpu = 0.0
    for loop in range(LOOPS):
        for half in (1, 2):
            received = loop * PER_LOOP + half * PER_LOOP // 2
            cpu += (100e-6 if loop == 0 else 50e-6) * PER_LOOP / 2
            rss = 1300 + 10 * loop if half == 2 else 1300 + 10 * loop - 5
            grown = max(0, loop + 1 - HEAP_BASELINE_LOOP) * PER_LOOP if half == 2 else 0
            out.append(Sample(float(received), rss, cpu, received,
                              20000 + grown if heap else None))
    return out


def test_rss_and_cpu_per_message_of_the_first_and_last_loop():
    figures = soak_figures(samples(heap=False), LOOPS)
    assert figures['received'] == LOOPS * PER_LOOP
    assert figures['rss_kb_after_first_loop'] == 1300
    assert figures['rss_kb_end'] == 1330
    assert figures['rss_growth_kb'] == 30
    assert figures['cpu_us_per_message_first_loop'] == pytest.approx(100.0)
    assert figures['cpu_us_per_message_last_loop'] == pytest.approx(50.0)
    assert figures['samples'] == 1 + 2 * LOOPS
    assert 'python_heap_growth_bytes_per_message' not in figures


def test_heap_growth_per_message_after_the_second_loop():
    figures = soak_figures(samples(heap=True), LOOPS)
    assert figures['python_heap_bytes_baseline'] == 20000
    assert figures['python_heap_bytes_end'] == 20000 + (LOOPS - HEAP_BASELINE_LOOP) * PER_LOOP
    assert figures['python_heap_growth_bytes_per_message'] == pytest.approx(1.0)


def test_no_heap_figure_without_a_loop_after_the_baseline():
    few = [s for s in samples(heap=True) if s.received <= HEAP_BASELINE_LOOP * PER_LOOP]
    figures = soak_figures(few, HEAP_BASELINE_LOOP)
    # The figures of the loops that ran are there; only the heap growth has no loop to use.
    assert figures['received'] == HEAP_BASELINE_LOOP * PER_LOOP
    assert figures['samples'] == len(few) == 1 + 2 * HEAP_BASELINE_LOOP
    assert figures['rss_kb_after_first_loop'] == 1300
    assert figures['rss_kb_end'] == 1300 + 10 * (HEAP_BASELINE_LOOP - 1)
    assert figures['cpu_us_per_message_first_loop'] == pytest.approx(100.0)
    assert figures['cpu_us_per_message_last_loop'] == pytest.approx(50.0)
    assert not {'python_heap_bytes_baseline', 'python_heap_bytes_end',
                'python_heap_growth_bytes_per_message'} & set(figures)
