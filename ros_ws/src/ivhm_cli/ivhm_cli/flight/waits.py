"""The wait loops of a distributed flight: a node's start-up line, the flight under
supervision, and the drain (every consumer has received what was published)."""
from __future__ import annotations

import sys
import time
from collections.abc import Callable

from ivhm_common import bus
from ivhm_cli.flight import processes
from ivhm_cli.flight.pipeline import Pipeline, RunError
from ivhm_cli.flight.progress import Progress, central_updates_file, prognosis_file
from ivhm_cli.interrupts import OrderlyStop
from ivhm_cli.results import traffic

#: Drain (s): once the source is done, the counts files are polled every DRAIN_POLL_S until
#: they balance; counts that stop changing for DRAIN_QUIET_S unbalanced mean a loss.
DRAIN_QUIET_S = 3.0
DRAIN_POLL_S = 0.05
DRAIN_TIMEOUT_S = 120.0


def wait_for_log(node: processes.NodeProcess, text: str, timeout_s: float = 60.0) -> None:
    """Wait until the node's log has a line with ``text`` and echo that line."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if node.returncode is not None:
            raise RunError(f'node {node.name} failed (exit status {node.returncode}); '
                           f'last log lines:\n{node.log_tail(20)}')
        for line in node.log_tail(50).splitlines():
            if text in line:
                print(f'  {line[line.index(text):]}', flush=True)
                return
        time.sleep(0.05)
    raise RunError(f'node {node.name} did not start within {timeout_s:.0f} s')


def wait_for_flight(pipeline: Pipeline, source: processes.NodeProcess, what: str,
                     sample: Callable[[], None] | None = None,
                     stop: OrderlyStop | None = None) -> Progress:
    """Supervise the nodes until the source is done, showing the progress; ``sample``
    the resources meanwhile. Raises Interrupted when ``stop`` is requested. Returns the
    progress, to show what the nodes finish after the source."""
    progress = Progress(pipeline.counts_dir / f"{bus.NODE_NAMES['central_ivhm']}.json",
                        central_updates_file(pipeline.counts_dir),
                        prognosis_file(pipeline.counts_dir))
    while source.returncode is None:
        if stop is not None:
            stop.check()
        pipeline.supervise(done=source)
        progress.show()
        if sample is not None:
            sample()
        time.sleep(0.2)
    progress.show()
    if source.returncode != 0:
        print(f'warning: {what} died (exit status {source.returncode}); last log lines:\n'
              f'{source.log_tail(20)}', file=sys.stderr, flush=True)
        raise RunError(f'{what} ({source.name}) died (exit status {source.returncode})')
    return progress

def wait_for_drain(pipeline: Pipeline, source: processes.NodeProcess,
                    read_topics: Callable[[], dict[str, dict]]) -> None:
    """Wait until every consumer and the recorder have received everything that was
    published (:func:`traffic.drained`, from the counts files the nodes rewrite while they
    change). If the counts stop changing for DRAIN_QUIET_S without balancing, samples were
    lost: go on; the summary counts the loss from the nodes' final counts, and that one
    figure is what the console and the warning say (:func:`traffic.loss_line`)."""
    deadline = time.monotonic() + DRAIN_TIMEOUT_S
    last, quiet_since = None, time.monotonic()
    while time.monotonic() < deadline:
        pipeline.supervise(done=source)
        topics = read_topics()
        if traffic.drained(topics):
            return
        # /diagnostics keeps coming: only the counted topics tell whether data still flow.
        counted = {t.name: topics[t.name] for t in traffic.COUNTED_TOPICS}
        if counted != last:
            last, quiet_since = counted, time.monotonic()
        elif time.monotonic() - quiet_since > DRAIN_QUIET_S:
            return
        time.sleep(DRAIN_POLL_S)
    raise RunError(f'the pipeline did not drain within {DRAIN_TIMEOUT_S:.0f} s')
