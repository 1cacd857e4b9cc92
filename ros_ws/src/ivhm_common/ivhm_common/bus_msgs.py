"""ROS side of the bus contract (:mod:`ivhm_common.bus` holds the names): QoS profiles and
message <-> array conversions, as ROS messages and as their serialized CDR bytes
(:class:`JointStateCdr`, what the nodes publish and subscribe). docs/data_path.md.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from builtin_interfaces.msg import Time
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ivhm_common import bus

_NS_PER_S = 1_000_000_000
#: CDR encapsulation header of a little-endian plain-CDR message.
_CDR_LE = b'\x00\x01\x00\x00'
#: builtin_interfaces/Time (int32 sec, uint32 nanosec), the first field of both types.
_TIME = struct.Struct('<iI')
_TIME_END = len(_CDR_LE) + _TIME.size
_UINT32 = struct.Struct('<I')
#: Where a plain little-endian sample with a std_msgs/Header first has its frame_id (the
#: run id, bus.RUN_ID_FIELD): right after the stamp.
HEADER_RUN_AT = _TIME_END

BUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=bus.BUS_QOS_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=bus.LATCHED_QOS_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def qos_for(topic: bus.Topic) -> QoSProfile:
    """The contract QoS of a topic."""
    return LATCHED_QOS if topic.qos == 'latched' else BUS_QOS


def seconds_to_ns(t_s: float) -> int:
    """Vehicle time (s) -> integer nanoseconds, rounded: a sample's stamp."""
    return int(round(t_s * 1e9))


def stamp_to_time(t_s: float) -> Time:
    """Vehicle time (s) -> builtin Time, rounded to the nanosecond."""
    sec, nanosec = divmod(seconds_to_ns(t_s), _NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def time_to_ns(stamp: Time) -> int:
    """builtin Time -> integer nanoseconds (exact key for matching samples by stamp)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def joint_state(t_s: float, channels: Sequence[str], values: Sequence[float],
                run_id: str = '') -> JointState:
    """A JointState sample of run ``run_id`` with stamp ``t_s``, channel names and values
    (positions)."""
    msg = JointState()
    msg.header.stamp = stamp_to_time(t_s)
    msg.header.frame_id = run_id
    msg.name = list(channels)
    msg.position = [float(v) for v in values]
    return msg


class BadSample(ValueError):
    """A bus sample that does not fit its topic's contract (names, NaN/Inf)."""


def values_of(msg: JointState, channels: Sequence[str]) -> list[float]:
    """The values of ``channels`` in a JointState, by name; raises BadSample on a
    missing or misspelled channel or a non-finite value."""
    if len(msg.name) != len(msg.position):
        raise BadSample(f'{len(msg.name)} names but {len(msg.position)} values')
    by_name = dict(zip(msg.name, msg.position))
    try:
        values = [by_name[c] for c in channels]
    except KeyError as missing:
        raise BadSample(f'missing channel {missing.args[0]!r}') from None
    for c, v in zip(channels, values):
        if not math.isfinite(v):
            raise BadSample(f'non-finite value {v} in channel {c!r}')
    return values


def clock_cdr(t_ns: int) -> bytes:
    """The serialized rosgraph_msgs/Clock of time ``t_ns``."""
    return _CDR_LE + _TIME.pack(*divmod(t_ns, _NS_PER_S))


def _align(body: bytearray, size: int) -> None:
    """Pad to a multiple of ``size`` (CDR aligns from the end of the encapsulation header)."""
    body.extend(bytes(-(len(body) - len(_CDR_LE)) % size))


def _uint32(body: bytearray, value: int) -> None:
    _align(body, 4)
    body.extend(_UINT32.pack(value))


def _string(body: bytearray, text: str) -> None:
    data = text.encode() + b'\x00'
    _uint32(body, len(data))
    body.extend(data)


def run_id_of(cdr: bytes, msg_type: type = JointState) -> str:
    """The run id of a serialized sample with a std_msgs/Header first (JointState,
    DiagnosticArray: its header.frame_id, bus.RUN_ID_FIELD); '' if it has none."""
    if cdr[:len(_CDR_LE)] == _CDR_LE and len(cdr) >= _TIME_END + _UINT32.size:
        (size,) = _UINT32.unpack_from(cdr, _TIME_END)
        start = _TIME_END + _UINT32.size
        if 0 < size <= len(cdr) - start:
            return cdr[start:start + size - 1].decode('utf-8', errors='replace')
    try:
        return deserialize_message(cdr, msg_type).header.frame_id
    except Exception:   # undecodable bytes belong to no run
        return ''


def run_prefix(run_id: str) -> bytes:
    """What a sample of run ``run_id`` in plain little-endian CDR begins with after its
    stamp: the serialized header.frame_id."""
    body = bytearray(_TIME_END)
    _string(body, run_id)
    return bytes(body[_TIME_END:])


class JointStateCdr:
    """The serialized (CDR) form of the samples of one JointState topic of run ``run_id``:
    stamp, frame_id = the run id (bus.RUN_ID_FIELD), the channel names in ``name`` and the
    values in ``position``, nothing else.

    :meth:`encode` fills a layout made once (plain CDR, little-endian, zero padding: what
    deserialize_message reads as :func:`joint_state`); :meth:`values` reads a sample in
    that layout with struct, and any other (another byte order or padding, a frame_id,
    velocities, other or missing names) through deserialize_message and :func:`values_of`.
    The nodes publish and subscribe these bytes (``raw=True``), which skips rclpy's
    conversion between Python and C messages (why: docs/data_path.md)."""

    def __init__(self, channels: Sequence[str], run_id: str = ''):
        self.channels = tuple(channels)
        self.run_id = run_id
        body = bytearray(_TIME_END)
        _string(body, run_id)                # header.frame_id
        _uint32(body, len(self.channels))    # name
        for channel in self.channels:
            _string(body, channel)
        _uint32(body, len(self.channels))    # position
        _align(body, 8)
        self._names = bytes(body[_TIME_END:])
        self._run = run_prefix(run_id)
        self._values_at = len(body)
        self._values = struct.Struct(f'<{len(self.channels)}d')
        self._tail = _UINT32.pack(0) * 2     # velocity, effort: empty

    def encode(self, t_ns: int, values: Sequence[float]) -> bytes:
        """The CDR bytes of a sample stamped ``t_ns`` (one value per channel)."""
        return b''.join((_CDR_LE, _TIME.pack(*divmod(t_ns, _NS_PER_S)), self._names,
                         self._values.pack(*values), self._tail))

    def is_own(self, cdr: bytes) -> bool:
        """Whether a sample is of this codec's run (its frame_id, bus.RUN_ID_FIELD); one
        comparison of bytes for a sample in the layout of :meth:`encode`."""
        return cdr.startswith(self._run, _TIME_END) or run_id_of(cdr) == self.run_id

    def stamp_ns(self, cdr: bytes) -> int:
        """A sample's header.stamp (ns)."""
        if cdr[:len(_CDR_LE)] == _CDR_LE and len(cdr) >= _TIME_END:
            sec, nanosec = _TIME.unpack_from(cdr, len(_CDR_LE))
            return sec * _NS_PER_S + nanosec
        return time_to_ns(deserialize_message(cdr, JointState).header.stamp)

    def values(self, cdr: bytes) -> list[float]:
        """The values of the channels in a sample, by name; raises BadSample as
        :func:`values_of` does."""
        end = self._values_at + self._values.size
        if (cdr[:len(_CDR_LE)] == _CDR_LE and cdr[_TIME_END:self._values_at] == self._names
                and cdr[end:end + len(self._tail)] == self._tail):
            values = self._values.unpack_from(cdr, self._values_at)
            if all(map(math.isfinite, values)):
                return list(values)
        return values_of(deserialize_message(cdr, JointState), self.channels)
