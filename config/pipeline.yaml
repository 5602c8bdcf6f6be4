# Parameters of the one-process pipeline's own node (`ros2 run imu_position pipeline`;
# imu_position/estimator/pipeline.py holds the specs; test/test_pipeline.py checks that this
# file mirrors every default). The driver, calibrator and estimator nodes of the same process
# take their usual files (config/driver.yaml, calibrator.yaml, estimator.yaml).
pipeline:
  ros__parameters:
    # publish every N-th estimate on imu/data, pose, odom and TF ([1, 1e+06])
    output_every: 1
    # also publish the intermediate topics on DDS, each only while something subscribes
    # [start-up only]
    intermediate_topics: false
    # a replay (source file, not looping): end the process once the log has been replayed
    # and the last estimates are acknowledged (exit 0); false keeps it running until a signal
    # [start-up only]
    shutdown_when_done: true
    # seconds between /diagnostics messages of the pipeline node (samples handed over,
    # estimates published and skipped, Imu-in to pose-out latency in process) ([0.05, 3600])
    diagnostics_period: 1.0
