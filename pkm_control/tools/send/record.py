"""pkm-send --record: the node set's topics to an MCAP file that ROS tools open.

The messages are written serialized (CDR) as they arrive, on channels named
by their resolved topic, with the ``ros2msg`` schema of each type as
rosbag2 writes it: the type's ``.msg`` text, then each dependency after a
line of 80 '=' and ``MSG: pkg/Type``.  :func:`message_definition` builds
that text from the packages' installed ``msg/*.msg`` files, so that
``ros2 bag``, Foxglove and ``mcap_ros2`` decode the file without the
sender's Python types.  The MCAP writer (mcap-ros2-support) is an optional
extra, ``pip install .[record]``.
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
import time

from ament_index_python.packages import get_package_share_directory

__all__ = ['message_definition', 'type_name', 'Recorder']

PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8',
                        'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string',
                        'wstring'})
# 'int32[3]', 'float64[]', 'string[<=5]' -> the element type; 'string<=10' -> 'string'.
_ARRAY = re.compile(r'\[.*\]$')
_BOUNDED = re.compile(r'<=\d+$')
SEPARATOR = '=' * 80


def _share_dirs(package: str) -> list:
    """Folders that may hold ``package``'s share: the ament index, then the prefixes."""
    dirs = []
    try:
        dirs.append(get_package_share_directory(package))
    except (LookupError, OSError, ValueError):
        pass  # no ament index (PyPI wheels without AMENT_PREFIX_PATH): look in the prefixes
    prefixes = [sys.prefix] + [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(
        os.pathsep) if p]
    return dirs + [os.path.join(prefix, 'share', package) for prefix in prefixes]


def _read_definition(package: str, name: str) -> str:
    """The text of ``package/msg/name.msg``.

    :raises FileNotFoundError: naming the folders searched.
    """
    folders = _share_dirs(package)
    for folder in folders:
        candidate = os.path.join(folder, 'msg', name + '.msg')
        if os.path.isfile(candidate):
            with open(candidate, encoding='utf-8') as handle:
                return handle.read()
    raise FileNotFoundError(f'no definition of {package}/msg/{name} under {folders}')


def _dependencies(package: str, text: str) -> list:
    """The (package, Type) of every non-primitive field of a ``.msg`` text, in order."""
    found = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        if '=' in line.split(None, 1)[-1] and field_type in PRIMITIVES:
            continue  # a constant
        base = _BOUNDED.sub('', _ARRAY.sub('', field_type))
        if base in PRIMITIVES:
            continue
        if '/' in base:  # 'pkg/Type' (or 'pkg/msg/Type')
            dep_package, dep_name = base.split('/')[0], base.split('/')[-1]
        else:  # a type of the same package
            dep_package, dep_name = package, base
        found.append((dep_package, dep_name))
    return found


def message_definition(type_name: str) -> str:
    """The ros2msg schema text of ``pkg/msg/Type`` with its dependencies, as rosbag2 writes it.

    Read from the packages' installed ``msg/*.msg`` files (``share/<pkg>``),
    each dependency (once, breadth first) after a line of 80 '=' and
    ``MSG: pkg/Type``.

    :raises FileNotFoundError: when a definition file cannot be found.
    """
    package, _, name = type_name.split('/')
    main_text = _read_definition(package, name)
    parts, seen = [], {(package, name)}
    queue = _dependencies(package, main_text)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = _read_definition(*dep)
        parts.append(f'{SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n' + text)
        queue += _dependencies(dep[0], text)
    return '\n'.join([main_text.rstrip('\n')] + [p.rstrip('\n') for p in parts]) + '\n'


def type_name(msg_type) -> str:
    """``pkg/msg/Type`` of an rclpy message class."""
    module = msg_type.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_type.__name__}'


def _compression(kinds):
    """The best MCAP compression whose codec is installed (zstd, then lz4), else none."""
    for kind, module in (('ZSTD', 'zstandard'), ('LZ4', 'lz4')):
        if importlib.util.find_spec(module) is not None:
            return getattr(kinds, kind)
    return kinds.NONE


class Recorder:
    """Writes the serialized messages of the node set's topics to an MCAP file.

    :param node: The rclpy node that subscribes (raw, no deserialization).
    :param filename: The MCAP file, overwritten.
    :param topics: (topic, message class, QoS) of each topic to record.
    """

    def __init__(self, node, filename: str, topics):
        # The MCAP writer is an optional extra (pip install .[record]), needed
        # only for --record, which the command line checks before anything runs.
        from mcap.writer import CompressionType, Writer
        self._handle = open(filename, 'wb')
        self._writer = Writer(self._handle, compression=_compression(CompressionType))
        self._writer.start(profile='ros2', library='pkm_control pkm-send')
        self._node = node
        self._subscriptions = []
        self._schemas = {}
        self.count = 0
        for topic, msg_type, qos in topics:
            name = type_name(msg_type)
            if name not in self._schemas:
                self._schemas[name] = self._writer.register_schema(
                    name, 'ros2msg', message_definition(name).encode())
            resolved = node.resolve_topic_name(topic)
            channel = self._writer.register_channel(resolved, 'cdr', self._schemas[name])
            self._subscriptions.append(node.create_subscription(
                msg_type, topic, self._writer_for(channel), qos, raw=True))

    def _writer_for(self, channel):
        def write(data):
            stamp = time.time_ns()
            self._writer.add_message(channel, log_time=stamp, data=bytes(data),
                                     publish_time=stamp)
            self.count += 1
        return write

    def close(self) -> None:
        """Stop recording and finish the file (its summary and index)."""
        for subscription in self._subscriptions:
            self._node.destroy_subscription(subscription)
        self._subscriptions = []
        self._writer.finish()
        self._handle.close()
