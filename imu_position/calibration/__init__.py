"""Sensor calibration (ROS-free): magnetometer ellipsoid fit, gyro bias, six-orientation
accelerometer fit, the calibration file, and applying a calibration.

    from imu_position.calibration import fit_calibration, load_calibration, save_calibration
"""
from imu_position.calibration.model import Calibration, CalibrationError  # noqa: F401
from imu_position.calibration.calibration_file import (load_calibration,  # noqa: F401
                                                       save_calibration)
from imu_position.calibration.apply import apply_to_log, apply_to_sample, fit_calibration  # noqa: F401
