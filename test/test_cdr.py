"""The CDR writers and reader (pkm_control.ros.cdr) against rclpy's serialiser.

What the nodes publish as bytes must read back, through rclpy and the
type support every subscriber uses, as the message the values describe:
joint_commands and joint_states (JointStateWriter), joint_setpoints
(JointTrajectoryWriter, both its paths, every combination of empty and
non-empty sequences) and what the trajectory node's own reader makes of
them.  Padding is not compared: rmw leaves it as it finds it.  What the
nodes read as bytes (JointStateReader) must give what rclpy's
deserialisation gives, for any JointState rclpy serialises.
"""

import itertools
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pkm_control.ros.cdr import (JointStateReader, JointStateWriter, JointTrajectoryWriter,
                                 joint_state_values)
from pkm_control.ros.setpoint_intake import read_setpoint

NS = 1_000_000_000


def _bits(values):
    """Values as their float64 bit patterns: NaN equals NaN, -0.0 differs from 0.0."""
    return np.asarray(values, dtype=float).view(np.uint64).tolist()


def _names(rng, count):
    # Lengths 1..9 put every residue of the strings' 4-byte alignment in play.
    return [''.join(rng.choice(list('abcxyz_0'), size=int(rng.integers(1, 10))))
            for _ in range(count)]


def _values(rng, shape):
    values = rng.normal(scale=rng.choice([1e-6, 1.0, 1e6]), size=shape)
    flat = values.reshape(-1)
    if flat.size:
        flat[rng.integers(flat.size)] = rng.choice([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324])
    return values


@pytest.mark.parametrize('joints', [1, 2, 3, 5])
def test_joint_state_writer_reads_back_through_rclpy(joints):
    rng = np.random.default_rng(joints)
    for _ in range(50):
        names = _names(rng, joints)
        frame_id = rng.choice(['', 'base', 'workpiece_1'])
        writer = JointStateWriter(names, frame_id)
        stamp_ns = int(rng.choice([0, 1, NS - 1, NS, int(rng.integers(0, 2**31 - 1)) * NS
                                   + int(rng.integers(0, NS))]))
        position, velocity = _values(rng, joints), _values(rng, joints)
        data = writer.serialise(stamp_ns, position.tolist(), tuple(velocity))
        msg = deserialize_message(data, JointState)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp_ns, NS)
        assert msg.header.frame_id == frame_id
        assert list(msg.name) == names
        assert _bits(msg.position) == _bits(position)
        assert _bits(msg.velocity) == _bits(velocity)
        assert len(msg.effort) == 0
        # The writer reuses its buffer: what it returned before must not change.
        again = writer.serialise(stamp_ns + 1, velocity, position)
        assert deserialize_message(data, JointState).header.stamp.nanosec == stamp_ns % NS
        assert _bits(deserialize_message(again, JointState).position) == _bits(velocity)


def test_joint_state_writer_refuses_a_wrong_count():
    import struct
    with pytest.raises(struct.error):
        JointStateWriter(['a', 'b']).serialise(0, [1.0], [1.0, 2.0])


def _duration(t):
    """time_from_start as the message holds it: whole seconds, nanoseconds rounded (clamped)."""
    sec = math.floor(t)
    return sec, min(round((t - sec) * 1e9), NS - 1)


def _check_trajectory(data, names, times, columns, stamp_ns):
    msg = deserialize_message(data, JointTrajectory)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp_ns, NS)
    assert list(msg.joint_names) == names
    assert len(msg.points) == len(times)
    for k, point in enumerate(msg.points):
        for values, got in zip(columns, (point.positions, point.velocities,
                                         point.accelerations)):
            assert _bits(got) == _bits(values[k])
        assert len(point.effort) == 0
        assert (point.time_from_start.sec, point.time_from_start.nanosec) == \
            _duration(times[k])
    return msg


@pytest.mark.parametrize('lengths', list(itertools.product([0, 1, 3], repeat=3)))
def test_joint_trajectory_writer_reads_back_through_rclpy(lengths):
    """Every mix of empty and non-empty sequences, 0 to 40 points (both paths)."""
    rng = np.random.default_rng(sum(k * 10**i for i, k in enumerate(lengths)))
    for points in [0, 1, 2, 3, 4, 15, 16, 17, 40]:
        names = _names(rng, max(lengths[0], 1))
        writer = JointTrajectoryWriter(names)
        # Whole nanoseconds (as ik_node's), with a few just below a whole second.
        times = np.sort(np.round(rng.uniform(0.0, 5.0, points), 9))
        if points:
            times[-1] = rng.choice([times[-1], 2.0 - 1e-10, 1e5 + 0.5e-9])
        columns = [_values(rng, (points, n)) for n in lengths]
        stamp_ns = int(rng.choice([0, int(rng.integers(0, 2**31 - 1)) * NS + 7]))
        data = writer.serialise(times, *columns, stamp_ns=stamp_ns)
        _check_trajectory(data, names, times.tolist(), columns, stamp_ns)
        if points <= writer.SMALL_POINTS:
            writer.SMALL_POINTS = -1  # the strided path writes the same bytes
            assert writer.serialise(times, *columns, stamp_ns=stamp_ns) == data
            del writer.SMALL_POINTS


def test_an_empty_joint_trajectory_ends_a_motion():
    # ik_node's end of a motion: no points at all, from empty sequences.
    msg = deserialize_message(JointTrajectoryWriter(['a', 'b']).serialise((), (), (), ()),
                              JointTrajectory)
    assert list(msg.joint_names) == ['a', 'b'] and len(msg.points) == 0


def test_the_trajectory_nodes_reader_reads_what_ik_node_writes():
    rng = np.random.default_rng(7)
    names = ['slider_1', 'slider_2', 'z']
    writer = JointTrajectoryWriter(names)
    for points in [1, 2, 3, 16, 17, 500]:
        times = np.cumsum(np.round(rng.uniform(1e-3, 0.1, points), 9))
        columns = [rng.normal(size=(points, 3)) for _ in range(3)]
        read = read_setpoint(writer.serialise(times, *columns, stamp_ns=123 * NS + 456))
        assert read is not None
        assert read.stamp_ns == 123 * NS + 456 and read.joint_names == names
        for values, got in zip(columns, (read.positions, read.velocities, read.accelerations)):
            assert got == values.tolist()
        assert np.allclose(read.times, times, rtol=0.0, atol=0.6e-9)


def _random_joint_state(rng):
    msg = JointState()
    msg.header.stamp.sec = int(rng.choice([0, 1, 2**31 - 1, int(rng.integers(0, 2**31))]))
    msg.header.stamp.nanosec = int(rng.integers(0, NS))
    msg.header.frame_id = str(rng.choice(['', 'b', 'base_link', 'w\u00e9']))
    msg.name = _names(rng, int(rng.integers(0, 5)))
    if rng.random() < 0.2:
        msg.name.append('\u00e9\u00e8')  # two bytes a character
    # Lengths independent of the names': a foreign or malformed stream's.
    msg.position, msg.velocity, msg.effort = (
        _values(rng, int(rng.integers(0, 5))).tolist() for _ in range(3))
    return msg


def _same_values(got, expected):
    assert (got.stamp_ns, got.name) == (expected.stamp_ns, expected.name)
    for a, b in zip(got[2:], expected[2:]):
        assert _bits(a) == _bits(b)


def test_joint_state_reader_reads_what_rclpy_reads():
    rng = np.random.default_rng(11)
    reader = JointStateReader()
    previous = None
    for _ in range(600):
        msg = previous if previous is not None and rng.random() < 0.3 else \
            _random_joint_state(rng)
        if previous is not None and rng.random() < 0.3:  # the same names, new values
            msg.name = list(previous.name)
        data = serialize_message(msg)
        expected = joint_state_values(deserialize_message(data, JointState))
        got = reader.read_bytes(data)
        assert got is not None
        _same_values(got, expected)
        got.name.append('changed by the caller')  # must not change the next answer
        previous = msg
    # What it writes, it reads.
    data = JointStateWriter(['a', 'b']).serialise(5 * NS + 6, [1.0, 2.0], [3.0, 4.0])
    assert reader.read(data) == (5 * NS + 6, ['a', 'b'], [1.0, 2.0], [3.0, 4.0], [])


def test_joint_state_reader_never_fails_on_bytes_cut_short():
    rng = np.random.default_rng(12)
    reader = JointStateReader()
    for _ in range(100):
        data = serialize_message(_random_joint_state(rng))
        expected = joint_state_values(deserialize_message(data, JointState))
        for end in range(0, len(data), 3):
            got = reader.read_bytes(data[:end])
            if got is not None:  # only rmw's trailing bytes were cut
                _same_values(got, expected)
    assert reader.read_bytes(b'\x01\x00' + bytes(40)) is None  # big endian: rclpy's to read


def test_joint_state_reader_hands_what_it_cannot_read_to_rclpy(monkeypatch):
    msg = JointState(name=['a'], position=[1.0])
    data = serialize_message(msg)
    reader = JointStateReader()
    monkeypatch.setattr(reader, 'read_bytes', lambda data: None)
    assert reader.read(data) == joint_state_values(msg)
    with pytest.raises(Exception):
        reader.read(b'\x00\x01\x00\x00' + bytes(3))  # no JointState: rclpy says so
