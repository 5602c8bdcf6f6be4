"""Run `imu-position process` on a log as a user would (written as a bag first) and return
what it printed to stderr. Used by the magnetometer tests."""
from imu_position.bag.conversions import write_log_bag
from imu_position.cli import main


def process_stderr(log, tmp_path, capsys, use_magnetometer: bool = True) -> str:
    bag = tmp_path / 'log.mcap'
    if not bag.exists():
        write_log_bag(log, bag)
    args = ['process', str(bag), '-o', str(tmp_path / 'o.csv'), '--no-progress']
    if use_magnetometer:
        params = tmp_path / 'p.yaml'
        params.write_text('estimator:\n  ros__parameters:\n    use_magnetometer: true\n')
        args += ['--params', str(params)]
    capsys.readouterr()                   # only this run's lines
    assert main(args) == 0
    return capsys.readouterr().err
