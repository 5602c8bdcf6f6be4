# Motion profile "rail": a linear unit or gantry (the paper's bench). The carriage cruises at a
# constant speed between its acceleration pulses and stays on one line.
estimator:
  ros__parameters:
    motion_profile: "rail"
