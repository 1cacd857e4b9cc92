"""Matching samples of several topics by stamp (never by arrival order), with the gaps, late
and repeated samples and new flights counted. ROS-free. The rules: docs/data_path.md
("Matching by stamp") and docs/soak.md ("A new flight in the nodes").
"""
from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass
class JoinCounts:
    """What the joiner did with its input, for summaries and /diagnostics."""

    released: int = 0
    incomplete: int = 0       # stamps dropped because a part never arrived (gap)
    leading: int = 0          # incomplete stamps before a flight's first complete one
    duplicate: int = 0        # a second sample of one topic for one stamp
    out_of_order: int = 0     # a sample older than the last released stamp
    new_flights: int = 0      # releases that began a new flight (not the first)


@dataclass
class _TopicFlight:
    """Where one topic's stamps are: its flight number, first and newest stamp in it."""

    flight: int
    first_ns: int
    last_ns: int


class StampJoiner:
    """Collects one sample per topic per stamp; releases complete stamps in stamp order."""

    def __init__(self, topics: Sequence[Hashable]):
        self._topics = tuple(topics)
        self._pending: dict[tuple[int, int], dict[Hashable, Any]] = {}
        self._last_released: tuple[int, int] | None = None
        self._flights: dict[Hashable, _TopicFlight] = {}
        self.counts = JoinCounts()
        #: Whether the last release began a new flight (the first flight does not count).
        self.new_flight = False

    def topic_flight(self, topic: Hashable) -> int:
        """The flight (0, 1, ...) of the newest sample of ``topic`` (0 before any)."""
        state = self._flights.get(topic)
        return 0 if state is None else state.flight

    def _flight_of(self, topic: Hashable, stamp_ns: int) -> int:
        state = self._flights.get(topic)
        if state is None:
            self._flights[topic] = _TopicFlight(0, stamp_ns, stamp_ns)
        elif stamp_ns <= state.first_ns < state.last_ns:
            state.flight, state.first_ns, state.last_ns = state.flight + 1, stamp_ns, stamp_ns
        else:
            state.last_ns = max(state.last_ns, stamp_ns)
        return self._flights[topic].flight

    def add(self, topic: Hashable, stamp_ns: int, value: Any) -> dict[Hashable, Any] | None:
        """Add one sample; returns ``{topic: value}`` for every topic when it completes
        its stamp, else None."""
        self.new_flight = False
        key = (self._flight_of(topic, stamp_ns), stamp_ns)
        if self._last_released is not None and key <= self._last_released:
            if key == self._last_released:
                self.counts.duplicate += 1
            else:
                self.counts.out_of_order += 1
            return None
        parts = self._pending.setdefault(key, {})
        if topic in parts:
            self.counts.duplicate += 1
            return None
        parts[topic] = value
        if len(parts) < len(self._topics):
            return None
        first_of_flight = self._last_released is None or key[0] > self._last_released[0]
        for older in sorted(k for k in self._pending if k < key):
            del self._pending[older]
            if first_of_flight and older[0] == key[0]:
                self.counts.leading += 1
            else:
                self.counts.incomplete += 1
        self.new_flight = first_of_flight and self._last_released is not None
        self.counts.new_flights += self.new_flight
        self._last_released = key
        self.counts.released += 1
        return self._pending.pop(key)

    @property
    def last_released(self) -> int | None:
        """The newest stamp released (ns), None before the first."""
        return None if self._last_released is None else self._last_released[1]

    @property
    def pending(self) -> int:
        """Stamps waiting for a part."""
        return len(self._pending)
