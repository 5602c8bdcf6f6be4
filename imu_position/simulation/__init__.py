"""The paper's linear-unit bench as a digital twin, and an x-IMU sensor model (ROS-free).

    from imu_position.simulation import simulate, SCENARIOS
    result = simulate('paper_bench', seed=1)          # rate_hz=512.0 by default
    result.log      # ImuLog (SI, sensor frame; mag NaN where no new reading)
    result.truth    # Truth: t, position, velocity, orientation, steps, stationary
"""
from imu_position.simulation.scenarios import SCENARIOS, linear_bench
from imu_position.simulation.sensor_model import XimuSensorModel, describe_model
from imu_position.simulation.simulate import SimulationResult, Truth, simulate
from imu_position.simulation.trajectory import (Segment, Step, Trajectory, build_trajectory,
                                                from_waypoints, hold, mount_orientation, move,
                                                specific_force, turn)

__all__ = ['SCENARIOS', 'linear_bench', 'XimuSensorModel', 'describe_model', 'SimulationResult',
           'Truth', 'simulate', 'Segment', 'Step', 'Trajectory', 'build_trajectory',
           'from_waypoints', 'hold', 'mount_orientation', 'move', 'specific_force', 'turn']
