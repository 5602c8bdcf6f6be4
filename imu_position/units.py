"""Unit constants. Everything inside the package is SI (REP 103)."""
import math

STANDARD_GRAVITY = 9.80665          # m/s^2 per g (x-io states no value; see spec Part C.4)
DEG_TO_RAD = math.pi / 180.0
RAD_TO_DEG = 180.0 / math.pi
GAUSS_TO_TESLA = 1e-4
