"""What a replay plays and what it knows of the original flight, ROS-free: the vehicle-bus
messages of a bag in publishing order, and the flight facts of the run that recorded it."""
from __future__ import annotations

import json
from pathlib import Path

from ivhm_bag import bag
from ivhm_common import bus

#: Publishing order of messages with equal stamps: the simulator's.
_ORDER = {topic.name: k for k, topic in enumerate(bus.BUS_TOPICS)}


def bus_messages(recording: bag.Bag) -> list[bag.BagMessage]:
    """The vehicle-bus messages of a bag in publishing order (stamp, then the simulator's
    topic order, then file order), less each /clock whose stamp has no /vehicle/state:
    the recorder keeps a /clock only with its stamp's state, so such a /clock is what a
    damaged chunk left of a sample, and the recorder would drop it again. Raises BagError
    for a bus topic of the wrong type."""
    for topic in bus.BUS_TOPICS:
        recorded_type = recording.topics.get(topic.name)
        if recorded_type not in (None, topic.type):
            raise bag.BagError(f'{recording.path}: {topic.name} is recorded as '
                               f'{recorded_type}, the contract says {topic.type}')
    messages = [m for m in recording if m.topic in _ORDER]
    states = {m.log_time_ns for m in messages if m.topic == bus.VEHICLE_STATE.name}
    return sorted((m for m in messages if m.topic != bus.CLOCK.name or m.log_time_ns in states),
                  key=lambda m: (m.log_time_ns, _ORDER[m.topic]))


def recorded_run_id(messages: list[bag.BagMessage]) -> str:
    """The run id (bus.RUN_ID_FIELD) of a bag's first /vehicle/state sample: a replay
    runs as that run, so that its nodes take the bag's samples as their own ('' for a bag
    recorded before runs had ids, or without that topic)."""
    from ivhm_common.bus_msgs import run_id_of
    return next((run_id_of(m.data) for m in messages if m.topic == bus.VEHICLE_STATE.name), '')


def original_summary(bag_path: Path) -> dict:
    """The summary.json next to a bag (the run that recorded it), or {} if none is readable."""
    try:
        summary = json.loads((bag_path.parent / 'summary.json').read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return {}
    return summary if isinstance(summary, dict) else {}


def flight_facts(summary: dict, last_stamp_s: float | None) -> dict:
    """Scenario name, staging and cut-off times and orbit of the original flight (its
    summary.json), as far as the replay reaches: if it ends before the original flight
    did, an event after its last stamp is null (cut-off falls between two samples, so it
    is kept when the whole flight is replayed)."""
    duration_s = summary.get('duration_s')
    whole = (last_stamp_s is not None and isinstance(duration_s, (int, float))
             and last_stamp_s >= duration_s - bus.STAMP_TOLERANCE_S)

    def reached(t_s: object) -> float | None:
        if not isinstance(t_s, (int, float)) or last_stamp_s is None:
            return None
        return float(t_s) if whole or t_s <= last_stamp_s else None

    cutoff = reached(summary.get('cutoff_time_s'))
    return {'scenario': summary.get('scenario'),
            'staging_time_s': reached(summary.get('staging_time_s')),
            'cutoff_time_s': cutoff,
            'orbit_nmi': summary.get('orbit_nmi') if cutoff is not None else None}
