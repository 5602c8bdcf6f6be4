"""The estimator's per-sample chain, once: numba functions over named state records.

One module per concern (the layout of x-io's Fusion), each with the record of its state:
  jit          njit with the kernel's cache, the interpreted twins, CPython's pow/hypot/min/max
  choices      the codes of the string parameters (filter type, world frame, motion model)
  quaternion   Hamilton quaternion algebra on scalars, initial attitude
  frames       ENU -> NED of the outputs (the only place)
  orientation  complementary, Mahony and Madgwick filters (and a replayed orientation)
  levelling    the rest Kalman filter: tilt and accelerometer bias at rest (χ² gate, angle cap)
  rejection    accelerometer and magnetometer rejection with recovery (as Fusion's)
  stationary   the windowed stationary detector
  lowpass      the streaming Butterworth sections, the deadband
  buffers      the rings and linear buffers (one float64 array, grown by Python)
  rest         alignment, gyro bias, at-rest mean and offset, zero-rate update, re-levelling
  integration  position: integration, look-back, cruise pulses, the rail, the segment
  drift        a segment's drift correction when a motion ends (level strides, a cruise start)
  highpass     position by a causal high-pass chain (motion about a point)
  step         the step that composes them; update_one and run_rows, the entry points

The Python side (records allocated, parameters packed, buffers grown, the low-pass designed)
is fusion/state.py and pipeline.py; choices.py imports nothing (config.py uses it).
"""
