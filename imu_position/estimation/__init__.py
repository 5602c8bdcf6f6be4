"""ROS-free orientation and position estimation (issue 3).

quaternion    Hamilton quaternion helpers, (w, x, y, z), sensor -> world
orientation   complementary (on quaternions), Mahony and Madgwick filters; ENU/NED
stationary    windowed stationary detector with minimum duration
conditioning  deadband and a causal, streaming Butterworth low-pass
integration   rectangle-rule integration helpers
drift         per-segment velocity-drift correction
paper         the paper's offline chain, for comparison
pipeline      PositionPipeline (streaming) and run_batch
config        every core parameter as a ParameterSpec
"""
