"""The main job, run as a user runs it: `imu-position demo` in its own process."""
import os
import re
import subprocess
import sys

import pytest

VENV_BIN = os.path.dirname(sys.executable)


def metric(text, label):
    """(live, corrected) numbers of a row of the bench metrics table."""
    m = re.search(r'\| ' + re.escape(label) + r' \| ([-+\d.]+) \| ([-+\d.]+) \|', text)
    assert m, f'no row {label!r} in:\n{text}'
    return float(m.group(1)), float(m.group(2))


@pytest.fixture(scope='module')
def demo_output(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp('demo')
    proc = subprocess.run([os.path.join(VENV_BIN, 'imu-position'), 'demo', '--out-dir',
                           str(out_dir), '--record'], capture_output=True, text=True, timeout=700)
    return proc, out_dir


def test_demo_runs_and_loses_nothing(demo_output):
    proc, out_dir = demo_output
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    assert '== 1. Simulated paper bench' in text and '== 2. Real x-IMU log' in text
    sent = re.findall(r'(\d+) samples sent, (\d+) taken by the estimator, (\d+) lost', text)
    assert sent == [('6592', '6592', '0'), ('9963', '9963', '0')]
    assert 'samples lost between the nodes: 0' in text
    assert 'Traceback' not in proc.stderr


def test_demo_bench_table_against_truth(demo_output):
    text = demo_output[0].stdout
    steps = re.findall(r'^\| (\d+) \| (0\.\d+) \| (-?\d\.\d+) \| ([-+]\d+\.\d) \| (\d+\.\d) \|$',
                       text, re.M)
    assert [s[0] for s in steps] == [str(i) for i in range(1, 11)]
    assert [float(s[1]) for s in steps] == [0.1] * 4 + [0.4] + [0.1] * 4 + [0.4]
    # a working chain gets each step within a few centimetres of its length
    for _, true, est, _, _ in steps:
        assert abs(float(est) - float(true)) < 0.03
    assert metric(text, 'end error (m)')[1] < 0.05
    assert metric(text, 'return-to-start error (m)')[1] < 0.05
    assert metric(text, 'tilt RMS (deg)')[0] < 2.0


def test_demo_walk_summary(demo_output):
    text = demo_output[0].stdout
    walked = float(re.search(r'distance walked, horizontal path length \(m\) \| ([\d.]+)',
                             text).group(1))
    straightness = float(re.search(r'straightness \(net / walked\) \| ([\d.]+)', text).group(1))
    stops = int(re.search(r"stationary periods detected \(the start's rest and each stance\) "
                          r'\| (\d+)', text).group(1))
    # a walk in a straight line: the path is nearly straight, the foot rests at every step
    assert straightness > 0.9
    assert 5.0 < walked < 50.0
    assert stops >= 10


def test_demo_says_what_its_one_run_is_against_the_headline(demo_output):
    """Issue 21 item 2: the demo's bench errors are one seed at 256 Hz, the README's headline a
    mean over five seeds at 512 Hz; the demo says so, and where the walk's figures come from."""
    text = demo_output[0].stdout
    assert 'one simulated run (seed 1 at 256 Hz)' in text
    assert 'mean over 5 seeds at 512 Hz' in text and 'docs/accuracy.md' in text
    assert 'imu-position process --profile foot' in text


def test_demo_plot(demo_output):
    import matplotlib.image as mpimg
    _, out_dir = demo_output
    path = os.path.join(out_dir, 'demo.png')
    image = mpimg.imread(path)
    height, width = image.shape[:2]
    assert width > 2 * height > 600            # three panels side by side
    assert image[..., :3].std() > 0.05         # not blank


def test_demo_bad_arguments_are_one_line():
    proc = subprocess.run([os.path.join(VENV_BIN, 'imu-position'), 'demo', '--window', '0'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        'imu-position demo: error: --window must be at least 1']


def test_demo_records_the_outputs(demo_output):
    """--record: the estimator's outputs of each run land in an MCAP bag, decodable."""
    from imu_position.bag import bag_topics, iter_messages
    proc, out_dir = demo_output
    for name, samples in (('demo_bench.mcap', 6592), ('demo_walk.mcap', 9963)):
        topics = bag_topics(os.path.join(out_dir, name))
        assert {'/pose', '/odom', '/path', '/stationary', '/imu/data'} <= set(topics)
        assert topics['/odom'].msgtype == 'nav_msgs/msg/Odometry'
        # one pose per estimate: every sample but the few of the initial alignment
        assert samples - 300 < topics['/pose'].count <= samples
        assert topics['/odom'].count == topics['/pose'].count
    last = None
    for _, _, _, msg in iter_messages(os.path.join(out_dir, 'demo_bench.mcap'), ['/pose']):
        last = msg
    final = re.search(r'final position \(corrected\): x ([-+\d.]+) y ([-+\d.]+)', proc.stdout)
    # the live pose ends near the corrected one (both near the start of the bench)
    assert abs(last.pose.position.x - float(final.group(1))) < 0.03
    assert abs(last.pose.position.y - float(final.group(2))) < 0.03
