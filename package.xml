<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>imu_position</name>
  <version>0.1.0</version>
  <description>
    Orientation and position from an x-io x-IMU: serial/log driver, magnetometer,
    gyroscope and accelerometer calibration, and a causal VQF-attitude /
    zero-velocity-update estimator (after Nagy, Szalai, Fulop: "Position determination
    with inertial sensors"). ROS-free core with a command line for offline use.
  </description>
  <maintainer email="imu_position@example.com">imu_position developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- The default attitude engine needs the vqf package (PyPI only, no rosdep key): install it
       with `pip install vqf==2.1.0` into the Python ROS uses (numba==0.68.1 likewise, optional:
       the compiled kernel). Without vqf the estimator refuses filter_type vqf in one line and
       runs with filter_type complementary. -->
  <!-- Optional at run time: TF broadcasting and launch files on a full Jazzy install. -->
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
