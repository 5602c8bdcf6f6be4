"""rosbag2 MCAP bags written and read without rosbag2 (ROS-free part)."""
import os

import numpy as np
import pytest
import yaml

from imu_position.bag import bag_topics, iter_messages, read_imu_bag, read_pose_topic
from imu_position.bag.conversions import (DEFAULT_START_NS, read_truth_csv, write_log_bag)
from imu_position.bag.writer import BagWriter, jazzy_typestore
from imu_position.cli import main as cli_main
from imu_position.data import ImuLog
from imu_position.errors import InputError


def synthetic_log(n=600, rate=256.0, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    gyro = rng.normal(0, 0.5, (n, 3))
    accel = rng.normal(0, 1.0, (n, 3)) + [0, 0, 9.81]
    mag = np.full((n, 3), np.nan)
    mag[::3] = rng.normal(0, 3e-5, (len(mag[::3]), 3))   # mag arrives at a third of the rate
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[1::2] = q[0::2][:len(q[1::2])]                     # quaternion at half the rate
    return ImuLog(t=t, gyro=gyro, accel=accel, mag=mag, sample_rate=rate, orientation=q)


@pytest.fixture(params=['dir', 'file'])
def bag_path(request, tmp_path):
    return str(tmp_path / ('bag' if request.param == 'dir' else 'bag.mcap'))


def test_round_trip_decoded_fields(bag_path):
    log = synthetic_log()
    counts = write_log_bag(log, bag_path)
    assert counts == {'/imu/data_raw': 600, '/imu/mag': 200, '/imu/device_orientation': 300}
    back = read_imu_bag(bag_path)
    assert len(back) == len(log)
    np.testing.assert_allclose(back.t, log.t, atol=1e-9)          # ns rounding only
    np.testing.assert_array_equal(back.gyro, log.gyro)
    np.testing.assert_array_equal(back.accel, log.accel)
    np.testing.assert_array_equal(np.isnan(back.mag), np.isnan(log.mag))
    np.testing.assert_array_equal(back.mag[::3], log.mag[::3])
    np.testing.assert_array_equal(back.orientation, log.orientation)
    assert back.sample_rate == pytest.approx(256.0)
    assert back.meta['start_time_ns'] == DEFAULT_START_NS


def test_messages_follow_rep145(bag_path):
    write_log_bag(synthetic_log(n=10), bag_path, gyro_stddev=0.01)
    msgs = list(iter_messages(bag_path))
    imu = [m for topic, _, _, m in msgs if topic == '/imu/data_raw']
    mag = [m for topic, _, _, m in msgs if topic == '/imu/mag']
    assert imu[0].orientation_covariance[0] == -1.0                  # no orientation
    np.testing.assert_allclose(imu[0].angular_velocity_covariance, np.diag([1e-4] * 3).ravel())
    assert not np.any(imu[0].linear_acceleration_covariance)          # unknown: all zeros
    assert imu[0].header.frame_id == 'imu_link'
    assert imu[1].header.stamp.nanosec == round(1e9 / 256)
    # bag time equals the header stamp (the sample clock)
    for topic, t_ns, _, m in msgs:
        assert t_ns == m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
    assert len(mag) == 4 and mag[0].header.stamp == imu[0].header.stamp


def test_metadata_as_jazzy_expects(tmp_path):
    path = tmp_path / 'bag'
    write_log_bag(synthetic_log(), str(path))
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == ['bag.mcap']
    assert info['message_count'] == 1100
    assert info['starting_time']['nanoseconds_since_epoch'] == DEFAULT_START_NS
    assert info['duration']['nanoseconds'] == round(599 / 256 * 1e9)
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    imu = topics['/imu/data_raw']
    assert imu['message_count'] == 600
    meta = imu['topic_metadata']
    assert meta['type'] == 'sensor_msgs/msg/Imu'
    assert meta['serialization_format'] == 'cdr'
    assert meta['type_description_hash'].startswith('RIHS01_')
    qos = meta['offered_qos_profiles'][0]                 # v9: a list of mappings, names as text
    assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
    assert info['files'][0]['message_count'] == 1100


def test_mcap_library_reads_our_bags(bag_path):
    """A reader that is not rosbags (mcap + mcap-ros2-support) decodes the same fields."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    log = synthetic_log(n=50)
    write_log_bag(log, bag_path)
    mcap_file = bag_path if bag_path.endswith('.mcap') else os.path.join(bag_path, 'bag.mcap')
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        gyro = [(m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z)
                for _, ch, _, m in reader.iter_decoded_messages(topics=['/imu/data_raw'])]
    np.testing.assert_array_equal(np.array(gyro), log.gyro)


def test_real_log_to_bag_matches_load_log(tmp_path, data_dir):
    from imu_position.io.logs import load_log
    src = os.path.join(data_dir, 'ximu', 'straightLine.BIN')
    out = str(tmp_path / 'real')
    assert cli_main(['to-bag', src, '-o', out]) == 0
    log = load_log(src)
    back = read_imu_bag(out)
    assert len(back) == len(log) == 9963
    np.testing.assert_allclose(back.t, log.t, atol=1e-9)
    np.testing.assert_array_equal(back.gyro, log.gyro)
    np.testing.assert_array_equal(back.accel, log.accel)
    np.testing.assert_array_equal(np.isnan(back.mag), np.isnan(log.mag))
    np.testing.assert_array_equal(back.mag[~np.isnan(log.mag)], log.mag[~np.isnan(log.mag)])
    assert log.orientation is not None
    both = ~np.isnan(log.orientation).any(axis=1)
    np.testing.assert_array_equal(back.orientation[both], log.orientation[both])
    assert back.sample_rate == pytest.approx(256.0)
    # load_log dispatches bags to read_imu_bag
    assert len(load_log(out)) == 9963


def test_truth_topic(tmp_path):
    from imu_position.simulation.simulate import simulate
    from imu_position.simulation.writers import write_simulation
    result = simulate('paper_bench', seed=3, rate_hz=256.0)
    paths = write_simulation(result, tmp_path / 'sim', base='bench')
    out = str(tmp_path / 'bench.mcap')
    assert cli_main(['to-bag', paths['bin'], '-o', out, '--truth', paths['truth']]) == 0
    stamps, pos, quat = read_pose_topic(out)
    truth = read_truth_csv(paths['truth'])
    assert len(pos) == len(truth['t'])
    np.testing.assert_allclose(pos, truth['position'], atol=1e-9)
    np.testing.assert_allclose(quat, truth['orientation'], atol=1e-9)
    np.testing.assert_allclose((stamps - stamps[0]) * 1e-9, truth['t'] - truth['t'][0], atol=1e-9)
    # the final truth position is back at the start (forward 40 cm, back 40 cm, twice)
    assert np.linalg.norm(pos[-1] - pos[0]) < 1e-6
    assert np.ptp(pos, axis=0).max() == pytest.approx(0.4, abs=1e-3)
    topics = set(bag_topics(out))
    assert {'/imu/data_raw', '/imu/mag', '/ground_truth/pose'} <= topics
    assert topics <= {'/imu/data_raw', '/imu/mag', '/ground_truth/pose', '/imu/device_orientation'}


def test_bad_inputs_are_clear_errors(tmp_path, capsys):
    with pytest.raises(InputError, match='no such bag'):
        read_imu_bag(str(tmp_path / 'missing'))
    (tmp_path / 'plain').mkdir()
    with pytest.raises(InputError, match='no metadata.yaml'):
        read_imu_bag(str(tmp_path / 'plain'))
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'\x89MCAP0\r\n' + os.urandom(200))
    with pytest.raises(InputError):
        list(iter_messages(str(junk)))
    good = tmp_path / 'good.mcap'
    write_log_bag(synthetic_log(n=2000), str(good))
    data = good.read_bytes()
    # flip the first chunk record's head: damage to the structure (message payload bytes
    # cannot be told from data: rosbags writes no chunk CRCs)
    at = 8                                   # after the magic: opcode (1), length (8), body
    while data[at] != 0x06:
        at += 9 + int.from_bytes(data[at + 1:at + 9], 'little')
    for name, corrupt in (('cut.mcap', data[:len(data) // 2]), ('tiny.mcap', data[:30]),
                          ('flipped.mcap', data[:at] + bytes(b ^ 0xFF for b in data[at:at + 100])
                           + data[at + 100:])):
        (tmp_path / name).write_bytes(corrupt)
        with pytest.raises(InputError, match='unreadable'):
            read_imu_bag(str(tmp_path / name))
    bad_meta = tmp_path / 'badmeta'
    write_log_bag(synthetic_log(n=5), str(bad_meta))
    (bad_meta / 'metadata.yaml').write_text('rosbag2_bagfile_information: [')
    # one line naming the file and the line (was rosbags' five-line YAML message)
    with pytest.raises(InputError, match=r'metadata.yaml is not valid YAML: line 1, column'):
        read_imu_bag(str(bad_meta))
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    with pytest.raises(InputError):
        read_imu_bag(str(empty))
    out = str(tmp_path / 'b.mcap')
    write_log_bag(synthetic_log(n=5), out)
    with pytest.raises(InputError, match='no topic /imu/other'):
        read_imu_bag(out, imu_topic='imu/other')
    with pytest.raises(InputError, match='exists already'):
        write_log_bag(synthetic_log(n=5), out)
    assert cli_main(['to-bag', str(tmp_path / 'nope.BIN'), '-o', str(tmp_path / 'x')]) == 2
    assert cli_main(['to-bag', out, '-o', out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith('imu-position to-bag: error:') for line in err)
    # the input is never the output, --force or not (issue 13)
    assert cli_main(['to-bag', out, '-o', out, '--force', '--start-time', '5']) == 2
    assert 'is the input' in capsys.readouterr().err
    again = str(tmp_path / 'again.mcap')
    assert cli_main(['to-bag', out, '-o', again, '--start-time', '5']) == 0
    assert read_imu_bag(again).meta['start_time_ns'] == 5_000_000_000


def test_unknown_type_registered_from_definition(tmp_path):
    """A type the Jazzy typestore lacks is written with its definition and read back."""
    from rosbags.typesys import Stores, get_typestore
    msgdef = 'float64 value\nstring label\n'
    out = str(tmp_path / 'custom.mcap')
    with BagWriter(out) as bag:
        bag.add_topic('/custom', 'my_pkg/msg/Reading', msgdef=msgdef)
        cls = bag.typestore.types['my_pkg/msg/Reading']
        bag.write('/custom', 10, cls(value=1.5, label='a'))
    # a fresh typestore (as another process would have) learns the type from the bag
    jazzy_typestore.cache_clear()
    try:
        assert 'my_pkg/msg/Reading' not in get_typestore(Stores.ROS2_JAZZY).types
        (_, t_ns, msgtype, msg), = list(iter_messages(out))
        assert (t_ns, msgtype, msg.value, msg.label) == (10, 'my_pkg/msg/Reading', 1.5, 'a')
    finally:
        jazzy_typestore.cache_clear()


REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize('name', ['paper_bench', 'ximu_straight_line'])
def test_shipped_bags_are_jazzy_bags_under_5_mb(name):
    path = os.path.join(REPO, 'bags', name)
    size = sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path))
    assert size < 5 * 1024 * 1024
    info = yaml.safe_load(open(os.path.join(path, 'metadata.yaml')))['rosbag2_bagfile_information']
    assert (info['version'], info['storage_identifier'], info['ros_distro']) == (9, 'mcap', 'jazzy')
    assert info['relative_file_paths'] == [f'{name}.mcap']
    for entry in info['topics_with_message_count']:
        assert entry['topic_metadata']['type_description_hash'] == \
            jazzy_typestore().hash_rihs01(entry['topic_metadata']['type'])


def test_shipped_bench_bag_holds_its_source():
    """bags/paper_bench = decoded bags/paper_bench_source/paper_bench.BIN + the truth CSV."""
    from imu_position.io.logs import load_log
    source = os.path.join(REPO, 'bags', 'paper_bench_source')
    bag = os.path.join(REPO, 'bags', 'paper_bench')
    log = load_log(os.path.join(source, 'paper_bench.BIN'))
    back = read_imu_bag(bag)
    np.testing.assert_allclose(back.t, log.t, atol=1e-9)
    np.testing.assert_array_equal(back.gyro, log.gyro)
    np.testing.assert_array_equal(back.accel, log.accel)
    np.testing.assert_array_equal(np.isnan(back.mag), np.isnan(log.mag))
    truth = read_truth_csv(os.path.join(source, 'paper_bench_truth.csv'))
    _, pos, quat = read_pose_topic(bag)
    np.testing.assert_allclose(pos, truth['position'], atol=1e-12)
    np.testing.assert_allclose(quat, truth['orientation'], atol=1e-12)


def test_process_accepts_a_bag(tmp_path):
    out = tmp_path / 'walk.csv'
    bag = os.path.join(REPO, 'bags', 'ximu_straight_line')
    assert cli_main(['process', bag, '-o', str(out), '--no-progress']) == 0
    rows = out.read_text().strip().splitlines()
    assert rows[0].startswith('t,x,y,z,qw,qx,qy,qz')
    assert len(rows) - 1 == 9963


def test_to_bag_from_xio_csv_with_sample_rate(tmp_path, data_dir):
    csv = os.path.join(data_dir, 'ximu', 'straightLine_CalInertialAndMag.csv')
    out = str(tmp_path / 'csv.mcap')
    assert cli_main(['to-bag', csv, '-o', out, '--sample-rate', '128']) == 0
    back = read_imu_bag(out)
    assert len(back) == 9963
    assert back.sample_rate == pytest.approx(128.0)
    np.testing.assert_allclose(np.diff(back.t), 1 / 128, atol=1e-9)
    # |a| at rest in the first second is gravity (the log starts with the foot still)
    assert np.linalg.norm(back.accel[:100], axis=1).mean() == pytest.approx(9.5, abs=0.5)
    assert cli_main(['to-bag', csv, '-o', str(tmp_path / 'y.mcap'), '--sample-rate', '0']) == 2


def test_reads_sqlite3_bags_too(tmp_path):
    """Older rosbag2 recordings (sqlite3 storage) are read like MCAP ones."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from imu_position.bag.conversions import log_messages
    log = synthetic_log(n=50)
    path = tmp_path / 'sqlite_bag'
    store = jazzy_typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {}
        for topic, t_ns, msgtype, msg in log_messages(log):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t_ns, store.serialize_cdr(msg, msgtype))
    assert (yaml.safe_load((path / 'metadata.yaml').read_text())
            ['rosbag2_bagfile_information']['storage_identifier']) == 'sqlite3'
    back = read_imu_bag(str(path))
    np.testing.assert_array_equal(back.gyro, log.gyro)
    np.testing.assert_array_equal(np.isnan(back.mag), np.isnan(log.mag))


def _mcap_channels_and_embedded_metadata(mcap_file):
    from mcap.reader import make_reader
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f)
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        embedded = {m.name: m.metadata for m in reader.iter_metadata()}
    return channels, embedded


def _check_jazzy_mcap(mcap_file, metadata_yaml=None):
    """What rosbag2_storage_mcap on Jazzy writes: each channel's offered_qos_profiles and
    topic_type_hash (RIHS01 of its schema's type), and the embedded rosbag2 metadata record
    with ros_distro jazzy (equal to metadata.yaml when there is one)."""
    channels, embedded = _mcap_channels_and_embedded_metadata(mcap_file)
    assert channels
    for topic, channel in channels.items():
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}, topic
        assert channel.metadata['topic_type_hash'] == jazzy_typestore().hash_rihs01(
            channel.schema_id and _schema_name(mcap_file, channel.schema_id))
    info = yaml.safe_load(embedded['rosbag2']['serialized_metadata'])
    assert info['ros_distro'] == 'jazzy' and info['version'] == 9
    if metadata_yaml is not None:
        on_disk = yaml.safe_load(open(metadata_yaml))['rosbag2_bagfile_information']
        assert on_disk == info


def _schema_name(mcap_file, schema_id):
    from mcap.reader import make_reader
    with open(mcap_file, 'rb') as f:
        return make_reader(f).get_summary().schemas[schema_id].name


def test_mcap_channels_carry_the_type_hash_and_the_distro(tmp_path):
    path = tmp_path / 'bag'
    write_log_bag(synthetic_log(), str(path))
    _check_jazzy_mcap(str(path / 'bag.mcap'), str(path / 'metadata.yaml'))
    single = tmp_path / 'single.mcap'
    write_log_bag(synthetic_log(n=20), str(single))
    _check_jazzy_mcap(str(single))


@pytest.mark.parametrize('name', ['paper_bench', 'ximu_straight_line'])
def test_shipped_bags_carry_type_hashes_in_their_channels(name):
    path = os.path.join(REPO, 'bags', name)
    _check_jazzy_mcap(os.path.join(path, f'{name}.mcap'), os.path.join(path, 'metadata.yaml'))


@pytest.mark.parametrize('content, needle', [
    ('rosbag2_bagfile_information:\n  version: 9\n  relative_file_paths: [x.mcap\n'
     '  duration: {nanoseconds: 5}\n', 'metadata.yaml is not valid YAML: line 4, column 11'),
    ('rosbag2_bagfile_information:\n  version: 9\n  version: 9\n',
     "metadata.yaml: line 3, column 3: duplicate key 'version' (first at line 2)"),
    ('- a\n- b\n', 'metadata.yaml: not rosbag2 metadata'),
    ('rosbag2_bagfile_information: 5\n', 'metadata.yaml: not rosbag2 metadata'),
    ('rosbag2_bagfile_information:\n  version: 9\n', 'unreadable bag: A metadata key is missing'),
])
def test_a_broken_metadata_yaml_is_one_line_naming_the_file_and_line(tmp_path, content, needle):
    """Issue 22 item 10: a malformed bag metadata.yaml printed rosbags' 5-line YAML message
    (a duplicate key 11 lines); every one of these is now a single line."""
    bag = tmp_path / 'bag'
    write_log_bag(synthetic_log(n=5), str(bag))
    (bag / 'metadata.yaml').write_text(content)
    with pytest.raises(InputError) as caught:
        read_imu_bag(str(bag))
    message = str(caught.value)
    assert needle in message and '\n' not in message, message
