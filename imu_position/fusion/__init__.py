"""ROS-free orientation and position estimation.

kernel/       the per-sample chain, once (numba modules per concern: kernel/__init__.py)
pipeline      PositionPipeline: streaming, sample by sample or in blocks
batch         run_batch: a whole log, live or paper mode
paper         the paper's offline chain, for comparison
engine        compiled or interpreted, the entry points, the warm-up
state         the kernel's records; the parameters packed from config
results       Estimate, SegmentCorrection, BatchResult
conditioning  the low-pass design (scipy); offline deadband and low-pass
config        every core parameter as a ParameterSpec
profiles      the motion profiles: presets (config/profiles/NAME.yaml) under the user's values
"""
