"""Per-topic sample accounting of a distributed run: summary.json ``topics``, ``lost`` and
``unaccounted`` from the counts files of every node and of the recorder. ROS-free. What each
figure counts: docs/data_path.md; a recorder that stopped writing: docs/recording_failures.md."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from ivhm_common import bus

#: Topics whose every sample each consumer must receive. /diagnostics is left out: it is a
#: periodic status, and the last ones of a node that stops race the recorder's own stop.
COUNTED_TOPICS: tuple[bus.Topic, ...] = tuple(t for t in bus.ALL_TOPICS if t is not bus.DIAGNOSTICS)
RECORDER = 'recorder'


def read_counts(path: Path) -> dict | None:
    """A node's counts file, or None if the node never wrote one."""
    try:
        return json.loads(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        return None


def merge_counts(parts: list[dict]) -> dict:
    """The counts of a node that ran several times (restarted): published and received
    added up, CPU seconds too; the rest from the last incarnation."""
    merged = dict(parts[-1])
    for key in ('published', 'received'):
        merged[key] = dict(sum((Counter(p[key]) for p in parts), Counter()))
    if any('cpu_s' in p for p in parts):
        merged['cpu_s'] = sum(p.get('cpu_s', 0.0) for p in parts)
    return merged


def merge_recorder_counts(parts: list[dict]) -> dict | None:
    """The counts of a recorder that ran several times (restarted: one bag part each):
    per topic received, recorded and foreign added up; the first ``recording`` entry (a
    part that stopped short)."""
    if not parts:
        return None
    merged: dict = {}
    for part in parts:
        for topic, counts in part.items():
            if topic.startswith('/'):
                entry = merged.setdefault(topic, Counter())
                entry.update(counts)
            elif topic == 'recording':
                merged.setdefault('recording', counts)
    return {k: dict(v) if isinstance(v, Counter) else v for k, v in merged.items()}


def topic_counts(node_counts: dict[str, dict | None], recorder_counts: dict | None,
                 source: str) -> dict[str, dict]:
    """summary.json ``topics``: per topic, what its publisher published, what every consumer
    received and what the recorder recorded. ``source`` is the node that publishes the
    vehicle bus (the simulator or the bag player)."""
    topics = {}
    for topic in bus.ALL_TOPICS:
        entry: dict[str, object] = {}
        if topic in COUNTED_TOPICS:
            producer = source if topic in bus.BUS_TOPICS else bus.PRODUCERS[topic.name]
            counts = node_counts.get(producer)
            entry['published'] = None if counts is None else counts['published'].get(topic.name, 0)
            entry['received'] = {
                consumer: None if node_counts.get(consumer) is None
                else node_counts[consumer]['received'].get(topic.name, 0)
                for consumer in bus.CONSUMERS.get(topic.name, ())}
        entry['foreign'] = {name: counts['foreign'][topic.name]
                            for name, counts in node_counts.items()
                            if counts and counts.get('foreign', {}).get(topic.name)}
        if recorder_counts is not None:
            entry['foreign'][RECORDER] = recorder_counts[topic.name].get('foreign', 0)
            entry['recorded'] = recorder_counts[topic.name]['recorded']
            if 'recording' in recorder_counts:
                entry['received_by_recorder'] = recorder_counts[topic.name]['received']
        topics[topic.name] = entry
    return topics


def losses(topics: dict[str, dict]) -> list[tuple[str, str, int]]:
    """(topic, subscriber, samples published but not received) wherever some were lost,
    the recorder included; counts that are missing are not guessed."""
    found = []
    for topic, entry in topics.items():
        published = entry.get('published')
        if published is None:
            continue
        got = {**entry.get('received', {}), RECORDER: _recorder_got(entry)}
        found += [(topic, name, published - n) for name, n in got.items()
                  if n is not None and n < published]
    return found


def lost(topics: dict[str, dict]) -> int:
    """Samples published but not received, summed over topics and subscribers (recorder
    included): summary.json ``lost``, the one loss figure of a run."""
    return sum(n for *_, n in losses(topics))


def loss_line(topics: dict[str, dict]) -> str | None:
    """The console's warning of what was lost, where (None if nothing was)."""
    found = losses(topics)
    if not found:
        return None
    return (f'{lost(topics)} samples lost: '
            + ', '.join(f'{topic} -> {name} {n}' for topic, name, n in found))


def drained(topics: dict[str, dict]) -> bool:
    """Whether every consumer and the recorder have received every sample published so far.
    Once the bus source has finished, this means the pipeline is idle: each node writes
    its counts between callbacks, so a node that has received all of its inputs has also
    published everything they lead to."""
    for topic in COUNTED_TOPICS:
        entry = topics[topic.name]
        published = entry.get('published')
        if published is None or _recorder_got(entry) != published or any(
                n != published for n in entry.get('received', {}).values()):
            return False
    return True


def _recorder_got(entry: dict) -> int | None:
    """What the recorder took of a topic: recorded, or received once it stopped writing."""
    return entry.get('received_by_recorder', entry.get('recorded'))


def unaccounted(node_counts: dict[str, dict | None]) -> list[str]:
    """Nodes whose counts are missing."""
    return sorted(name for name, counts in node_counts.items() if counts is None)
