"""Read rosbag2 bags (a directory with metadata.yaml, MCAP or sqlite3 storage) or a
bare .mcap file, without rosbag2, and turn x-IMU topics back into an ImuLog.

Messages are decoded with the rosbags Jazzy typestore; types the typestore lacks
are registered from the definitions stored in the bag.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterable, Iterator, Optional, Tuple

import numpy as np

from imu_position.bag.writer import jazzy_typestore, normalise_msgtype, register_msgdef
from imu_position.data import ImuLog
from imu_position.errors import InputError

LOG = logging.getLogger('imu_position.io')


@dataclass(frozen=True)
class TopicInfo:
    topic: str            # with leading slash
    msgtype: str          # e.g. sensor_msgs/msg/Imu
    count: int
    msgdef: str           # ros2msg text ('' when the bag stores none)


class BagContents(dict):
    """Topic name -> TopicInfo, and `cut_short`: a note when the file ended early and only
    the messages before the cut could be read ('' otherwise)."""
    cut_short = ''


def is_bag_path(path) -> bool:
    p = Path(path)
    return (p.is_dir() and (p / 'metadata.yaml').is_file()) or (p.is_file() and p.suffix == '.mcap')


def _check_path(path) -> Path:
    from imu_position.io.files import check_input_file
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise InputError(f'{p}: no such bag')
    check_input_file(str(p), allow_directory=True)    # a FIFO .mcap would block the open
    if p.is_dir():
        if not (p / 'metadata.yaml').is_file():
            raise InputError(f'{p}: not a rosbag2 bag (no metadata.yaml)')
    elif p.suffix != '.mcap':
        raise InputError(f'{p}: not a bag (expected a rosbag2 directory or a .mcap file)')
    return p


def _norm_topic(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def _one_line(exc: Exception) -> str:
    """A library's message in one line (rosbags quotes a YAML error over five or more)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def _check_metadata(path: Path) -> None:
    """metadata.yaml read strictly first (safe_yaml: bounded, one line with the line number;
    a FIFO refused): rosbags' own YAML errors span five lines or more."""
    from imu_position.safe_yaml import load_yaml_file
    meta = path / 'metadata.yaml'
    doc = load_yaml_file(str(meta), 'bag metadata file')
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise InputError(f'{meta}: not rosbag2 metadata (no rosbag2_bagfile_information '
                         'mapping)')


# -- raw access -------------------------------------------------------------------------
def _iter_directory(path: Path, topics: Optional[set]):
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    _check_metadata(path)
    try:
        with Reader(path) as reader:
            infos = BagContents((c.topic, TopicInfo(c.topic, c.msgtype, c.msgcount,
                                                    getattr(c.msgdef, 'data', '') or ''))
                                for c in reader.connections)
            yield infos
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, t_ns, data in reader.messages(connections=conns):
                yield conn.topic, t_ns, conn.msgtype, data
    except InputError:
        raise
    except ReaderError as exc:
        raise InputError(f'{path}: unreadable bag: {_one_line(exc)}') from None
    except Exception as exc:  # noqa: BLE001 - a corrupt file may fail anywhere in the parser
        raise InputError(f'{path}: unreadable bag ({type(exc).__name__}: {_one_line(exc)})') from None


def _salvage_cut_mcap(path: Path, topics: Optional[set]):
    """Read a cut MCAP file (no summary: a recorder killed or a copy stopped) record by
    record up to the cut. Every complete chunk's messages are kept; the chunk the cut
    falls in is lost (it is compressed as a whole)."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas, channels, messages = {}, {}, []
    with open(path, 'rb') as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                kind = type(record)
                if kind is Schema:
                    schemas[record.id] = record
                elif kind is Channel:
                    channels[record.id] = record
                elif kind is Message:
                    messages.append(record)
        except Exception:  # noqa: BLE001 - the cut (or damage) ends the readable part
            pass
    infos = BagContents()
    counts: Dict[int, int] = {}
    for m in messages:
        counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
    for cid, ch in channels.items():
        schema = schemas.get(ch.schema_id)
        if schema is not None:
            infos[ch.topic] = TopicInfo(ch.topic, normalise_msgtype(schema.name),
                                        counts.get(cid, 0), schema.data.decode())
    if not messages:
        raise InputError(f'{path}: unreadable MCAP file: the file ends early (cut short, e.g. a '
                         'recorder that was killed) and no complete message precedes the cut')
    infos.cut_short = (f'{path}: the file ends early (cut short at {path.stat().st_size} bytes, '
                       f'e.g. a recorder that was killed): {len(messages)} complete messages '
                       'kept, the rest is lost')
    yield infos
    messages.sort(key=lambda m: m.log_time)
    for m in messages:
        ch = channels.get(m.channel_id)
        if ch is None or ch.topic not in infos or (topics is not None and ch.topic not in topics):
            continue
        yield ch.topic, m.log_time, infos[ch.topic].msgtype, m.data


def _has_summary(path: Path) -> bool:
    from mcap.reader import make_reader
    try:
        with open(path, 'rb') as f:
            make_reader(f).get_summary()
        return True
    except Exception:  # noqa: BLE001 - EndOfFile or a damaged footer: no usable summary
        return False


def _iter_mcap_file(path: Path, topics: Optional[set]):
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    if path.stat().st_size == 0:
        raise InputError(f'{path}: empty file')
    if not _has_summary(path):
        with open(path, 'rb') as f:
            magic = f.read(8)
        if magic == b'\x89MCAP0\r\n':
            yield from _salvage_cut_mcap(path, topics)
            return
    try:
        with open(path, 'rb') as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            infos = BagContents()
            if summary is not None:
                counts = summary.statistics.channel_message_counts if summary.statistics else {}
                for cid, ch in summary.channels.items():
                    schema = summary.schemas.get(ch.schema_id)
                    infos[ch.topic] = TopicInfo(
                        ch.topic, normalise_msgtype(schema.name) if schema else '',
                        counts.get(cid, 0), schema.data.decode() if schema else '')
            yield infos
            for schema, channel, message in reader.iter_messages(
                    topics=None if topics is None else list(topics), log_time_order=True):
                if schema is None:
                    continue
                if channel.topic not in infos:
                    infos[channel.topic] = TopicInfo(channel.topic, normalise_msgtype(schema.name),
                                                     0, schema.data.decode())
                yield channel.topic, message.log_time, normalise_msgtype(schema.name), message.data
    except InputError:
        raise
    except (McapError, ValueError, EOFError) as exc:
        # mcap's EndOfFile has no message: say what it means (a cut file, e.g. a killed recorder)
        reason = str(exc) or ('the file ends early (cut short, e.g. a recorder that was killed)'
                              if type(exc).__name__ in ('EndOfFile', 'EOFError')
                              else type(exc).__name__)
        raise InputError(f'{path}: unreadable MCAP file: {reason.splitlines()[0]}') from None
    except Exception as exc:  # noqa: BLE001 - a corrupt file may fail anywhere in the parser
        raise InputError(f'{path}: unreadable MCAP file ({type(exc).__name__}: '
                         f'{_one_line(exc)})') from None


def _raw(path, topics: Optional[Iterable[str]]):
    p = _check_path(path)
    wanted = None if topics is None else {_norm_topic(t) for t in topics}
    if p.is_dir():
        stored = sorted(p.glob('*.mcap'))
        if len(stored) == 1 and not _has_summary(stored[0]):
            p = stored[0]          # a cut recording: salvage its file (metadata.yaml is stale)
    gen = _iter_directory(p, wanted) if p.is_dir() else _iter_mcap_file(p, wanted)
    infos = next(gen)
    return infos, gen


def bag_topics(path) -> Dict[str, TopicInfo]:
    """Topics of a bag: name -> TopicInfo (type, message count, stored definition)."""
    infos, gen = _raw(path, topics=[])
    gen.close()
    return infos


def iter_serialized(path, topics: Optional[Iterable[str]] = None
                    ) -> Iterator[Tuple[str, int, str, bytes]]:
    """Yield (topic, t_ns, msgtype, cdr_bytes) in recorded-time order."""
    _, gen = _raw(path, topics)
    yield from gen


def iter_messages(path, topics: Optional[Iterable[str]] = None) -> Iterator[Tuple[str, int, str, object]]:
    """Yield (topic, t_ns, msgtype, message) with messages decoded (rosbags objects)."""
    typestore = jazzy_typestore()
    infos, gen = _raw(path, topics)
    for topic, t_ns, msgtype, data in gen:
        if msgtype not in typestore.types:
            msgdef = infos.get(topic).msgdef if topic in infos else ''
            if not msgdef:
                raise InputError(f'{path}: {topic} has type {msgtype} without a definition')
            register_msgdef(typestore, msgtype, msgdef)
        try:
            msg = typestore.deserialize_cdr(data, msgtype)
        except Exception as exc:  # noqa: BLE001 - any decode failure is a bad bag, one line
            raise InputError(f'{path}: cannot decode a {msgtype} message on {topic}: {exc}') from None
        yield topic, t_ns, msgtype, msg


# -- ImuLog ------------------------------------------------------------------------------
def stamp_ns(header) -> Optional[int]:
    """The header's stamp in ns; None when it is no time (nanosec >= 1e9: imu_position.timing)."""
    from imu_position.timing import stamp_ns as valid_stamp_ns
    return valid_stamp_ns(int(header.stamp.sec), int(header.stamp.nanosec))


def _invalid_note(counts: dict) -> str:
    n = counts.get('invalid_stamps', 0)
    return f' with a valid stamp ({n} with nanosec of 1e9 or more)' if n else ''


def _note_invalid(path, counts: dict, meta: dict) -> None:
    """Messages dropped for an invalid stamp: counted in meta, one warning."""
    if counts.get('invalid_stamps'):
        meta['invalid_stamps'] = counts['invalid_stamps']
        LOG.warning(f'{path}: {counts["invalid_stamps"]} message(s) with an invalid stamp '
                    '(nanosec of 1e9 or more) dropped')


def _imu_records(path, imu_topic: str, mag_topic: str, orientation_topic: str,
                 counts: Optional[dict] = None):
    """(infos, records): the bag's topics, and ('imu', t_ns, gyro, accel), ('mag', t_ns,
    field) and ('orientation', t_ns, (w, x, y, z)) in recorded order. t_ns is the header
    stamp (the sample clock), the bag's receive time only when the stamp is zero."""
    topics = [_norm_topic(t) for t in (imu_topic, mag_topic, orientation_topic)]
    infos = bag_topics(path)
    if topics[0] not in infos:
        have = ', '.join(sorted(infos)) or 'none'
        raise InputError(f'{path}: no topic {topics[0]} (topics: {have})')

    def records():
        for topic, t_ns, msgtype, msg in iter_messages(path, topics):
            stamp = stamp_ns(msg.header) if hasattr(msg, 'header') else 0
            if stamp is None:       # nanosec >= 1e9: no time; dropped, counted (`counts`)
                if counts is not None:
                    counts['invalid_stamps'] = counts.get('invalid_stamps', 0) + 1
                continue
            t = stamp if stamp > 0 else t_ns
            if topic == topics[0] and msgtype.endswith('/Imu'):
                w, a = msg.angular_velocity, msg.linear_acceleration
                yield 'imu', t, (w.x, w.y, w.z), (a.x, a.y, a.z)
            elif topic == topics[1] and msgtype.endswith('/MagneticField'):
                f = msg.magnetic_field
                yield 'mag', t, (f.x, f.y, f.z)
            elif topic == topics[2] and msgtype.endswith('/QuaternionStamped'):
                q = msg.quaternion
                yield 'orientation', t, (q.w, q.x, q.y, q.z)
    return infos, records()


def _attach_mag(t_ns: np.ndarray, mag_t, mag) -> np.ndarray:
    """Each magnetometer reading on the first inertial sample stamped at or after it (NaN
    rows elsewhere; a later reading for the same sample wins: it is newer)."""
    n = len(t_ns)
    out = np.full((n, 3), np.nan)
    if mag_t:
        idx = np.searchsorted(t_ns, np.asarray(mag_t, dtype=np.int64), side='left')
        for i, row in zip(idx, mag):
            if i < n:
                out[i] = row
    return out


def _median_rate(t: np.ndarray) -> float:
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else 0.0


def read_imu_bag(path, imu_topic: str = 'imu/data_raw', mag_topic: str = 'imu/mag',
                 orientation_topic: str = 'imu/device_orientation',
                 sample_rate: Optional[float] = None) -> ImuLog:
    """Read x-IMU topics of a bag as an ImuLog (SI, sensor frame, t from 0).

    Times are the header stamps (the sample clock); bag receive times are used only
    when a stamp is zero. Each magnetometer message is attached to the first inertial
    sample stamped at or after it (NaN rows elsewhere), the device orientation is the
    latest one at each sample. sample_rate defaults to 1 / median stamp spacing.
    """
    imu_t, gyro, accel = [], [], []
    mag_t, mag = [], []
    ori_t, ori = [], []
    counts = {'invalid_stamps': 0}
    infos, records = _imu_records(path, imu_topic, mag_topic, orientation_topic, counts)
    for record in records:
        kind, t = record[0], record[1]
        if kind == 'imu':
            imu_t.append(t)
            gyro.append(record[2])
            accel.append(record[3])
        elif kind == 'mag':
            mag_t.append(t)
            mag.append(record[2])
        else:
            ori_t.append(t)
            ori.append(record[2])
    if not imu_t:
        raise InputError(f'{path}: topic {_norm_topic(imu_topic)} holds no sensor_msgs/Imu '
                         'messages' + _invalid_note(counts))
    order = np.argsort(np.asarray(imu_t), kind='stable')
    t_ns = np.asarray(imu_t, dtype=np.int64)[order]
    gyro_a = np.asarray(gyro, dtype=float)[order]
    accel_a = np.asarray(accel, dtype=float)[order]
    n = len(t_ns)
    mag_a = _attach_mag(t_ns, mag_t, mag)

    orientation = None
    if ori_t:
        o_t = np.asarray(ori_t, dtype=np.int64)
        o_order = np.argsort(o_t, kind='stable')
        o_t, o_v = o_t[o_order], np.asarray(ori, dtype=float)[o_order]
        idx = np.searchsorted(o_t, t_ns, side='right') - 1
        orientation = np.full((n, 4), np.nan)
        ok = idx >= 0
        orientation[ok] = o_v[idx[ok]]

    t = (t_ns - t_ns[0]) * 1e-9
    if sample_rate is None:
        sample_rate = _median_rate(t)
    meta = {'format': 'rosbag2', 'start_time_ns': int(t_ns[0]),
            'mag_messages': len(mag_t), 'orientation_messages': len(ori_t)}
    _note_invalid(path, counts, meta)
    if infos.cut_short:
        meta['cut_short'] = infos.cut_short
        LOG.warning(infos.cut_short)
    return ImuLog(t=t, gyro=gyro_a, accel=accel_a, mag=mag_a, sample_rate=float(sample_rate),
                  orientation=orientation, source=str(path), meta=meta)


# Samples held back from a block so that a magnetometer reading recorded after its inertial
# sample, or an inertial message recorded late, still lands where read_imu_bag puts it.
BAG_HOLDBACK = 4096


def imu_bag_blocks(path, block_rows: int = 16_384, imu_topic: str = 'imu/data_raw',
                   mag_topic: str = 'imu/mag'):
    """The inertial samples of a bag as LogBlocks (imu_position.io.logs), read block by block:
    the samples of read_imu_bag (sorted by stamp, each magnetometer reading on the first
    sample stamped at or after it) as long as no message is recorded more than BAG_HOLDBACK
    samples out of order (such a message is dropped and counted in meta: 'imu_late',
    'mag_late'). The sample rate is that of the first block's stamps. No device
    orientation (the estimator does not use it)."""
    from imu_position.io.logs import LogBlocks
    meta = {'format': 'rosbag2', 'mag_messages': 0, 'imu_late': 0, 'mag_late': 0}
    counts = {'invalid_stamps': 0}
    infos, records = _imu_records(path, imu_topic, mag_topic, '', counts)
    state = {'t0': None, 'last': None, 'rate': 0.0}

    def block_of(imu_t, gyro, accel, mag_t, mag, count):
        order = np.argsort(np.asarray(imu_t, dtype=np.int64), kind='stable')
        t_ns = np.asarray(imu_t, dtype=np.int64)[order]
        cut = len(t_ns) if count is None else count
        emitted = t_ns[:cut]
        keep_mag = [k for k, mt in enumerate(mag_t) if mt <= emitted[-1]]
        block_mag = _attach_mag(emitted, [mag_t[k] for k in keep_mag], [mag[k] for k in keep_mag])
        if state['t0'] is None:
            state['t0'] = int(emitted[0])
            meta['start_time_ns'] = state['t0']
        state['last'] = int(emitted[-1])
        rest = order[cut:]
        later = [k for k in range(len(mag_t)) if mag_t[k] > emitted[-1]]
        block = ImuLog(t=(emitted - state['t0']) * 1e-9,
                       gyro=np.asarray(gyro, dtype=float)[order[:cut]],
                       accel=np.asarray(accel, dtype=float)[order[:cut]], mag=block_mag,
                       sample_rate=state['rate'] or 1.0, source=str(path))
        return (block, [imu_t[k] for k in rest], [gyro[k] for k in rest],
                [accel[k] for k in rest], [mag_t[k] for k in later], [mag[k] for k in later])

    def blocks():
        imu_t, gyro, accel, mag_t, mag = [], [], [], [], []
        for record in records:
            kind, t = record[0], record[1]
            late = state['last'] is not None and t <= state['last']
            if kind == 'imu':
                if late:
                    meta['imu_late'] += 1
                    continue
                imu_t.append(t)
                gyro.append(record[2])
                accel.append(record[3])
                if len(imu_t) >= block_rows + BAG_HOLDBACK:
                    block, imu_t, gyro, accel, mag_t, mag = block_of(
                        imu_t, gyro, accel, mag_t, mag, block_rows)
                    yield block
            elif kind == 'mag':
                meta['mag_messages'] += 1
                if late:
                    meta['mag_late'] += 1
                    continue
                mag_t.append(t)
                mag.append(record[2])
        if imu_t:
            yield block_of(imu_t, gyro, accel, mag_t, mag, None)[0]
        elif state['t0'] is None:
            raise InputError(f'{path}: topic {_norm_topic(imu_topic)} holds no '
                             'sensor_msgs/Imu messages' + _invalid_note(counts))
        _note_invalid(path, counts, meta)
        for what in ('imu_late', 'mag_late'):
            if meta[what]:
                LOG.warning(f'{path}: {meta[what]} {what[:-5]} messages recorded more than '
                            f'{BAG_HOLDBACK} samples out of order were dropped')

    gen = blocks()
    first = next(gen)
    state['rate'] = _median_rate(first.t)
    first.sample_rate = state['rate'] or 1.0
    if infos.cut_short:
        meta['cut_short'] = infos.cut_short
        LOG.warning(infos.cut_short)

    def all_blocks():
        yield first
        for block in gen:
            block.sample_rate = first.sample_rate
            yield block
    total = infos[_norm_topic(imu_topic)].count
    return LogBlocks(str(path), first.sample_rate, meta, all_blocks(), total or len(first))


def read_pose_topic(path, topic: str = '/ground_truth/pose') -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns stamps, positions (N,3), orientations (N,4) w,x,y,z) of a PoseStamped topic."""
    ts, pos, quat = [], [], []
    for _, t_ns, msgtype, msg in iter_messages(path, [topic]):
        p, q = msg.pose.position, msg.pose.orientation
        stamp = stamp_ns(msg.header)
        if stamp is None:
            continue                      # no time: dropped, as in read_imu_bag
        ts.append(stamp if stamp > 0 else t_ns)
        pos.append((p.x, p.y, p.z))
        quat.append((q.w, q.x, q.y, q.z))
    return (np.asarray(ts, dtype=np.int64), np.asarray(pos, dtype=float).reshape(-1, 3),
            np.asarray(quat, dtype=float).reshape(-1, 4))
