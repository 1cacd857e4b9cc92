"""Monte Carlo campaigns on Dask (``ivhm campaign``): every flight flown offline
(:func:`ivhm_offline.flight.run_offline`) in batches per task, each written to
DIR/flights.jsonl as it comes back, then DIR/campaign.json (docs/campaigns.md: tasks,
interruptions, resume)."""
from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from ascent_sim.scenario import parse_scenario
from ivhm_cli.campaigns import statistics
from ivhm_cli.campaigns.spec import Campaign
from ivhm_cli.interrupts import OrderlyStop

#: Tasks handed to the scheduler at a time per worker: enough to keep every worker busy
#: while the results are written, few enough that a huge campaign is not all in memory.
TASKS_PER_WORKER = 4
#: Least CPU time (s) of one task: consecutive flights are batched into a task until their
#: measured CPU time reaches it, so that the scheduler's per-task cost and the state it
#: keeps of every task it ran (in this process, for a local cluster: docs/campaigns.md)
#: stay small beside the work.
TASK_CPU_S = 4.0
#: Most flights in one task (what a worker that dies mid-task costs again).
MAX_BATCH = 16
#: Least time (s) between two progress lines.
PROGRESS_PERIOD_S = 2.0


class CampaignError(Exception):
    """A campaign that cannot go on (one-line message; what was written is kept)."""


class SpecMismatch(CampaignError):
    """DIR holds another campaign's flights: bad input."""


def fly(index: int, seed: int, group: str, scenario: dict,
        estimator: dict[str, bool | int | float | str]) -> dict:
    """One flight of a campaign, offline: its record for flights.jsonl. Runs on a worker."""
    from ivhm_offline.flight import run_offline
    from ivhm_cli.results.summary import update_record

    start = time.process_time()
    parsed = parse_scenario(scenario, f'flight {index}')
    result = run_offline(parsed, estimator_options=estimator)
    updates = [update_record(u, parsed) for u in result.updates]
    return {'index': index, 'seed': seed, 'group': group, 'scenario': scenario,
            'staging_time_s': result.flight.staging_time_s, 'updates': updates,
            'prognosis': result.prognosis, 'outcome': result.outcome,
            'cpu_s': time.process_time() - start}


def fly_batch(flights: list[tuple[int, int, str, dict]],
              estimator: dict[str, bool | int | float | str]) -> list[dict]:
    """Several flights (index, seed, group, scenario) of a campaign in one task."""
    return [fly(*flight, estimator) for flight in flights]


def batch_size(cpu_s: list[float]) -> int:
    """Flights per task from the CPU seconds of the flights done so far (1 until one is)."""
    if not cpu_s:
        return 1
    return max(1, min(MAX_BATCH, round(TASK_CPU_S / max(sum(cpu_s) / len(cpu_s), 1e-6))))


class FlightsFile:
    """DIR/flights.jsonl: the indices already in it, and appending one flight at a time.

    An unfinished last line (a write cut short) is cut off on opening. A failed write
    truncates the file back to its last whole line and raises CampaignError."""

    def __init__(self, path: Path):
        self.path = path
        self.done: set[int] = set()
        good = 0
        if path.exists():
            with path.open('rb') as lines:
                for line in lines:
                    if not line.endswith(b'\n'):
                        break
                    self.done.add(json.loads(line)['index'])
                    good += len(line)
        self._file = path.open('ab')
        self._file.truncate(good)
        self._size = good

    def append(self, record: dict) -> None:
        line = (json.dumps(record, allow_nan=False) + '\n').encode()
        try:
            self._file.write(line)
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as err:
            self._cut_back()
            raise CampaignError(f'{self.path}: {err.strerror or err}: stopped with '
                                f'{len(self.done)} flights kept; --resume continues') from None
        self._size += len(line)
        self.done.add(record['index'])

    def _cut_back(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass   # the close flushes the buffer that just failed
        os.truncate(self.path, self._size)

    def close(self) -> None:
        self._file.close()


def _spec(campaign: Campaign, estimator: dict) -> dict:
    """What the flights are drawn and flown from; ``flights`` may change on resume."""
    spec = dataclasses.asdict(campaign)
    spec.pop('flights')
    return json.loads(json.dumps({'campaign': spec, 'estimator': estimator}))


def _check_spec(out: Path, spec: dict, resume: bool) -> None:
    path = out / 'spec.json'
    if not resume:
        if (out / 'flights.jsonl').exists():
            raise SpecMismatch(f'--out {out}: already holds a campaign (flights.jsonl); '
                               f'--resume to complete it, or another --out')
    elif path.exists():
        recorded = json.loads(path.read_text())
        for key in ('campaign', 'estimator'):
            if recorded.get(key) != spec[key]:
                what = next((k for k in spec[key] if recorded.get(key, {}).get(k) != spec[key][k]),
                            key)
                raise SpecMismatch(f'--resume: {out} holds a campaign with another {what} '
                                   f'than this one')
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(spec, indent=1))


def _client(workers: int, scheduler: str | None):
    """A Dask client: on the scheduler at ``scheduler``, or on a new local cluster of
    ``workers`` single-threaded worker processes (closed with the client)."""
    from distributed import Client, LocalCluster
    if scheduler is not None:
        return Client(scheduler, timeout='20s')
    # Only critical Dask logs: a failed flight is reported by the campaign itself, and an
    # interrupt makes the scheduler log the flights it forgets.
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.CRITICAL)
    client = Client(cluster)
    client.close_cluster = True
    return client


class Progress:
    """Flights done, flights per minute (of this session), running false alarms."""

    def __init__(self, total: int, done_before: int, write: Callable[[str], None]):
        self.total, self.done, self.write = total, done_before, write
        self.fresh = 0
        self.fault_free = self.false_alarms = 0
        self.start = self.last = time.monotonic()
        self.shown = -1

    def count(self, record: dict) -> None:
        facts = statistics.flight_facts(record)
        self.fault_free += facts.fault_free
        self.false_alarms += facts.false_alarm
        self.done += 1
        self.fresh += 1

    def show(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.shown == self.done or (not force and now - self.last < PROGRESS_PERIOD_S):
            return
        self.last, self.shown = now, self.done
        rate = self.flights_per_min
        left = f', {(self.total - self.done) / rate:.1f} min left' if self.done < self.total else ''
        self.write(f'campaign: {self.done}/{self.total} flights, {rate:.1f} flights/min{left}, '
                   f'false alarms {self.false_alarms} of {self.fault_free} fault-free flights')

    @property
    def flights_per_min(self) -> float:
        return 60.0 * self.fresh / max(time.monotonic() - self.start, 1e-9)


def run_campaign(campaign: Campaign, out: Path, *, flights: int | None = None, workers: int = 2,
                 scheduler: str | None = None, resume: bool = False,
                 estimator: dict | None = None, stop: OrderlyStop | None = None,
                 progress: Callable[[str], None] = print) -> dict:
    """Fly the campaign's missing flights into ``out`` and write campaign.json; returns it.
    A ``stop`` requested ends it (:class:`Interrupted`) once the flights that finished
    meanwhile are written; the cluster closes with it."""
    from dask.base import tokenize
    from distributed import as_completed
    estimator = dict(estimator or {})
    total = flights if flights is not None else campaign.flights
    _check_spec(out, _spec(campaign, estimator), resume)
    results = FlightsFile(out / 'flights.jsonl')
    todo = [i for i in range(total) if i not in results.done]
    meter = Progress(total, total - len(todo), progress)
    start = time.monotonic()
    #: CPU seconds of the latest flights, for the batch size.
    recent: deque[float] = deque(maxlen=4 * MAX_BATCH)
    try:
        with _client(workers, scheduler) as client:
            n_workers = len(client.scheduler_info()['workers'])
            pending = iter(todo)
            window = max(1, n_workers) * TASKS_PER_WORKER

            def submit():
                batch = []
                for index in itertools.islice(pending, batch_size(list(recent))):
                    group, scenario = campaign.draw(index)
                    batch.append((index, campaign.flight_seed(index), group, scenario))
                if not batch:
                    return None
                # The key names the inputs: a scheduler shared by several campaigns never
                # hands one campaign's result to another.
                key = f'flights-{batch[0][0]}-{batch[-1][0]}-{tokenize(batch, estimator)}'
                return client.submit(fly_batch, batch, estimator, key=key)

            running = as_completed([f for f in (submit() for _ in range(window)) if f])
            for future in running:
                try:
                    records = future.result()
                except Exception as failure:
                    raise CampaignError(f'{future.key}: {type(failure).__name__}: '
                                        f'{failure}') from None
                future.release()
                for record in records:
                    results.append(record)
                    meter.count(record)
                    recent.append(record['cpu_s'])
                meter.show()
                if stop is not None:
                    stop.check()
                following = submit()
                if following is not None:
                    running.add(following)
    finally:
        results.close()
    meter.show(force=True)
    summary = {'campaign': campaign.name, 'flights': total, 'seed': campaign.seed,
               'wall_s': time.monotonic() - start, 'workers': n_workers,
               'flights_per_min': meter.flights_per_min, 'estimator': estimator,
               **statistics.campaign_file_statistics(out / 'flights.jsonl', below=total)}
    _write_json(out / 'campaign.json', summary)
    return summary


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix('.json.partial')
    try:
        tmp.write_text(json.dumps(data, indent=1, allow_nan=False))
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise CampaignError(f'{path}: {err.strerror or err}: the flights are kept in '
                            f'{path.parent / "flights.jsonl"}; --resume writes it') from None
