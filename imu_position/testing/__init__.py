"""Helpers for robustness testing (fault injection). ROS-free; used by tests and benchmarks."""
