"""Bags of several files read as one (bag.read_bag): a bag with the parts a restarted
recorder split beside it, and a rosbag2 bag directory written by the rosbags library."""
from __future__ import annotations

from collections import Counter

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ivhm_bag import bag
from ivhm_common import bus
from ivhm_common.bus_msgs import clock_cdr

STATE = bus.VEHICLE_STATE


def write_part(path, first: int, last: int) -> None:
    with bag.BagWriter(path) as writer:
        writer.add_metadata('run', {'part': path.name})
        writer.add_topic(bus.CLOCK.name, bus.CLOCK.type, [bag.QosOffer()])
        for k in range(first, last):
            writer.write(bus.CLOCK.name, k * 100_000_000, clock_cdr(k * 100_000_000))


def test_a_bag_with_its_split_parts_reads_as_one(tmp_path):
    first = tmp_path / 'flight.mcap'
    write_part(first, 0, 30)
    write_part(bag.split_name(first, 1), 40, 70)
    write_part(bag.split_name(first, 2), 70, 75)
    assert bag.split_name(first, 1).name == 'flight_1.mcap'
    assert bag.bag_files(first) == [first, tmp_path / 'flight_1.mcap', tmp_path / 'flight_2.mcap']
    recording = bag.read_bag(first, strict=True)
    stamps = [m.log_time_ns for m in recording]
    assert stamps == [k * 100_000_000 for k in (*range(30), *range(40, 75))]
    assert recording.files == bag.bag_files(first) and recording.complete
    assert len(bag.read_bag_file(first).messages) == 30
    # The directory of the parts, without metadata.yaml: the same bag.
    assert [m.log_time_ns for m in bag.read_bag(tmp_path)] == stamps


def test_a_rosbag2_directory_written_by_rosbags_is_read(tmp_path):
    store = get_typestore(Stores.ROS2_JAZZY)
    Clock = store.types['rosgraph_msgs/msg/Clock']
    Time = store.types['builtin_interfaces/msg/Time']
    directory = tmp_path / 'rosbag2_bag'
    with Writer(directory, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(bus.CLOCK.name, bus.CLOCK.type, typestore=store)
        for k in range(12):
            msg = Clock(clock=Time(sec=k, nanosec=5))
            writer.write(connection, k * 1_000_000_000 + 5,
                         store.serialize_cdr(msg, bus.CLOCK.type))
    recording = bag.read_bag(directory)
    assert (directory / 'metadata.yaml').is_file()
    assert Counter(m.topic for m in recording) == {bus.CLOCK.name: 12}
    assert [m.data for m in recording] == [clock_cdr(k * 1_000_000_000 + 5) for k in range(12)]
