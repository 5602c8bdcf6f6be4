"""Write rosbag2 bags (MCAP storage, metadata version 9) without rosbag2.

Uses rosbags with the ROS 2 Jazzy typestore, so schemas (ros2msg), CDR encoding,
type description hashes and metadata.yaml match what Jazzy's rosbag2 writes and
`ros2 bag play` reads.

A path ending in `.mcap` gives a single bare MCAP file (rosbag2 on Jazzy plays
those too); any other path gives a rosbag2 directory with metadata.yaml.

As Jazzy's rosbag2 (rosbag2_storage_mcap) writes them, each MCAP channel carries
`offered_qos_profiles` and `topic_type_hash` (the type's RIHS01 hash) in its metadata, and
the embedded `rosbag2` metadata record, like metadata.yaml, says `ros_distro: jazzy`
(rosbags writes only the QoS and its own name: JazzyMcap below adds the rest).
"""
from __future__ import annotations

import os
import shutil
import tempfile
from functools import lru_cache
from io import BytesIO
from pathlib import Path
from typing import Dict, Optional

from imu_position.errors import InputError


@lru_cache(maxsize=1)
def jazzy_typestore():
    """The rosbags typestore of ROS 2 Jazzy (shared; extended with types found in bags)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def reliable_qos(depth: int = 100):
    """The offered QoS stored per topic: reliable, volatile, keep-last (what our nodes offer)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    zero = QosTime(sec=0, nsec=0)  # rmw "unspecified": the middleware default (no limit)
    return Qos(history=QosHistory.KEEP_LAST, depth=depth,
               reliability=QosReliability.RELIABLE, durability=QosDurability.VOLATILE,
               deadline=zero, lifespan=zero,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=zero,
               avoid_ros_namespace_conventions=False)


class JazzyMcap:
    """Makes rosbags' MCAP storage (rosbags.rosbag2.storage_mcap.McapWriter, rosbags 0.11)
    write what Jazzy's rosbag2 writes: channel metadata with topic_type_hash, and
    `ros_distro: jazzy` in the embedded metadata. Installed on an opened rosbags Writer."""

    def __init__(self, writer):
        from rosbags.rosbag2 import storage_mcap
        self._mcap = storage_mcap
        self.storage = writer.storage
        if not isinstance(self.storage, storage_mcap.McapWriter):
            return                                  # sqlite3: nothing to add
        self._close = self.storage.close
        self.storage.add_connection = self.add_connection
        self.storage.close = self.close

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        m, storage = self._mcap, self.storage
        metadata = BytesIO()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest or '')):
            m.write_string(metadata, key)
            m.write_string(metadata, value)
        storage.channels.append(m.Channel(connection.id, connection.msgtype, connection.topic,
                                          connection.ext.serialization_format,
                                          metadata.getvalue()))
        storage.channel_stats[connection.id] = 0
        m.write_channel(storage.chunk.bio, storage.channels[-1], storage.schemas)

    def close(self, version: int, metadata: str) -> None:
        self._close(version, metadata.replace('ros_distro: rosbags', 'ros_distro: jazzy'))


class BagWriter:
    """Context manager writing one bag; topics are added on first use or explicitly.

        with BagWriter('out/bench') as bag:
            bag.add_topic('imu/data_raw', 'sensor_msgs/msg/Imu')
            bag.write('imu/data_raw', t_ns, msg)          # a rosbags message object
            bag.write_serialized('imu/data_raw', t_ns, cdr_bytes)

    Topic names are stored with a leading slash, as rosbag2 records them.
    """

    def __init__(self, path, overwrite: bool = False):
        self.path = Path(path)
        self.single_file = self.path.suffix == '.mcap'
        if self.path.exists() or self.path.is_symlink():
            if not overwrite:
                raise InputError(f'{self.path} exists already; choose another output or --force')
            if self.single_file and self.path.is_dir():
                raise InputError(f'{self.path}: is a directory; a .mcap output is a file')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # The bag is written beside the target and moved into place by close(): an existing
        # bag is replaced only by a complete one, and a failed run leaves nothing.
        beside = (Path(os.path.realpath(self.path)).parent if self.single_file
                  else self.path.parent)
        self._tmpdir = Path(tempfile.mkdtemp(prefix='.bagtmp_', dir=beside))
        self._bagdir = self._tmpdir / (self.path.stem if self.single_file else self.path.name)
        self.typestore = jazzy_typestore()
        self._writer = None
        self._connections: Dict[str, object] = {}
        self.counts: Dict[str, int] = {}

    # -- lifecycle -----------------------------------------------------------------
    def open(self) -> 'BagWriter':
        from rosbags.rosbag2 import StoragePlugin, Writer
        self._writer = Writer(self._bagdir, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.set_custom_data('writer', 'imu_position (rosbags)')
        self._writer.open()
        JazzyMcap(self._writer)
        return self

    def close(self) -> None:
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        # rosbags stamps its own name as the distribution; these bags are made for Jazzy.
        meta = self._bagdir / 'metadata.yaml'
        meta.write_text(meta.read_text().replace('ros_distro: rosbags', 'ros_distro: jazzy'))
        from imu_position.io.outputs import fsync_directory, replace_tree
        for item in self._bagdir.iterdir():
            with open(item, 'rb') as f:
                os.fsync(f.fileno())
        fsync_directory(str(self._bagdir))
        if self.single_file:
            mcaps = sorted(self._bagdir.glob('*.mcap'))
            target = os.path.realpath(self.path)          # through a symlink to its target
            os.replace(mcaps[0], target)
            fsync_directory(os.path.dirname(target))
        else:
            replace_tree(str(self._bagdir), str(self.path))
        shutil.rmtree(self._tmpdir, ignore_errors=True)

    def abort(self) -> None:
        """Close after an error and remove the partial output."""
        try:
            if self._writer is not None:
                self._writer.close()
        except Exception:  # noqa: BLE001 - already failing; leave nothing half-written
            pass
        self._writer = None
        shutil.rmtree(self._tmpdir, ignore_errors=True)

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # -- topics and messages -----------------------------------------------------------
    @staticmethod
    def normalise_topic(topic: str) -> str:
        return topic if topic.startswith('/') else '/' + topic

    def add_topic(self, topic: str, msgtype: str, msgdef: Optional[str] = None,
                  qos_depth: int = 100) -> None:
        """Declare a topic. msgdef (ros2msg text) is needed only for types Jazzy lacks."""
        topic = self.normalise_topic(topic)
        if topic in self._connections:
            return
        msgtype = normalise_msgtype(msgtype)
        if msgtype not in self.typestore.types:
            if msgdef is None:
                raise InputError(f'message type {msgtype} is unknown and no definition was given')
            register_msgdef(self.typestore, msgtype, msgdef)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, serialization_format='cdr',
            offered_qos_profiles=[reliable_qos(qos_depth)])
        self.counts[topic] = 0

    def msgtype_of(self, topic: str) -> str:
        return self._connections[self.normalise_topic(topic)].msgtype

    def write(self, topic: str, t_ns: int, msg, msgtype: Optional[str] = None) -> None:
        """Serialise a rosbags message object (see jazzy_typestore().types) and write it."""
        topic = self.normalise_topic(topic)
        if topic not in self._connections:
            self.add_topic(topic, msgtype or msg.__msgtype__)
        conn = self._connections[topic]
        self.write_serialized(topic, t_ns, self.typestore.serialize_cdr(msg, conn.msgtype))

    def write_serialized(self, topic: str, t_ns: int, data: bytes) -> None:
        topic = self.normalise_topic(topic)
        self._writer.write(self._connections[topic], int(t_ns), data)
        self.counts[topic] += 1


def normalise_msgtype(msgtype: str) -> str:
    """'sensor_msgs/Imu' or 'sensor_msgs/msg/Imu' -> 'sensor_msgs/msg/Imu'."""
    parts = msgtype.split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return msgtype


def register_msgdef(typestore, msgtype: str, msgdef: str) -> None:
    """Register a ros2msg definition (with its '=====' separated dependencies)."""
    from rosbags.typesys import get_types_from_msg
    types = {}
    main, *deps = msgdef.split('=' * 80)
    types.update(get_types_from_msg(main, msgtype))
    for dep in deps:
        lines = dep.strip().splitlines()
        if not lines or not lines[0].startswith('MSG: '):
            continue
        name = normalise_msgtype(lines[0][5:].strip())
        types.update(get_types_from_msg('\n'.join(lines[1:]), name))
    typestore.register({k: v for k, v in types.items() if k not in typestore.types})
