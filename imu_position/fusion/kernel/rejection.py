"""What the accelerometer and the magnetometer may correct, sample by sample (as Fusion does).

* Acceleration rejection with recovery. While moving, the accelerometer corrects the tilt with
  the time constant moving_accel_time_constant, on a sample whose |a| is within
  accel_rejection·g of g and whose gravity direction is within accel_rejection_angle of the
  estimate's (otherwise it is linear acceleration, and rejected: accel_rejected). After
  accel_recovery_time with every moving sample rejected the estimate itself may be what is off:
  the accelerometer is used again whatever the angle, until the two agree (accel_recoveries).
* Magnetic rejection with recovery. A reading is never used outside 15-100 µT (the Earth's
  field is 25-65 µT: a saturated or uncalibrated sensor, a magnet). The reference magnitude is
  mag_field_strength, or the alignment's mean field; the reference dip (the field's angle to
  the horizontal) is the alignment's. A reading off either by more than mag_rejection or
  mag_dip_rejection is rejected (mag_rejected); after mag_recovery_time with every plausible
  reading rejected, the present field is the new reference (mag_recoveries).
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel.jit import njit, py_hypot, py_max, py_min
from imu_position.fusion.kernel.quaternion import q_rotate, q_rotate_inverse

EARTH_FIELD_MIN = 15e-6     # T: below, not the Earth's field (a magnet nearby, a bad unit)
EARTH_FIELD_MAX = 100e-6    # T: above, a saturated or uncalibrated sensor
RAD_TO_DEG = 180.0 / math.pi
EV_LOG_MAG = 64             # event: the magnetometer became unusable, or a new reference
EV_LOG_ACCEL = 256          # event: acceleration recovery started

GATE_FIELDS = [
    ('accel_rejected_since', np.float64),   # t of the first of the rejected run (NaN: none)
    ('accel_recovering', np.bool_),
    ('mag_has_reference', np.bool_),
    ('mag_reference', np.float64),          # |B| (T)
    ('mag_dip', np.float64),                # the field's angle to the horizontal (deg)
    ('mag_rejected_since', np.float64),
    ('mag_implausible', np.float64),        # |B| of the last implausible reading (0: none)
    ('mag_said_implausible', np.bool_),     # the log line about it was asked for
]


@njit
def reset(gate):
    gate.accel_rejected_since = math.nan
    gate.accel_recovering = False
    gate.mag_has_reference = False
    gate.mag_rejected_since = math.nan
    gate.mag_implausible = 0.0
    gate.mag_said_implausible = False


@njit
def accel_usable(gate, p, st, out, q, tx, ty, tz, t):
    """Whether this moving sample may correct the tilt (see the module docstring)."""
    g = p.g
    na = math.sqrt(tx * tx + ty * ty + tz * tz)
    vx, vy, vz = q_rotate(q[0], q[1], q[2], q[3], tx, ty, tz)
    angle = math.atan2(py_hypot(vx, vy), vz) * RAD_TO_DEG
    if abs(na - g) <= p.accel_rejection * g and angle <= p.accel_rejection_angle:
        gate.accel_rejected_since = math.nan
        gate.accel_recovering = False
        return True
    st.accel_rejected += 1
    if math.isnan(gate.accel_rejected_since):
        gate.accel_rejected_since = t
    if gate.accel_recovering:
        return True
    if p.accel_recovery_time > 0.0 and t - gate.accel_rejected_since >= p.accel_recovery_time:
        gate.accel_recovering = True
        st.accel_recoveries += 1
        out.events |= EV_LOG_ACCEL
        return True
    return False


@njit
def plausible(mx, my, mz):
    n = math.sqrt(mx * mx + my * my + mz * mz)
    return EARTH_FIELD_MIN <= n <= EARTH_FIELD_MAX


@njit
def dip(q, mx, my, mz):
    """The field's angle to the horizontal (deg; negative: pointing down) for attitude q."""
    n = math.sqrt(mx * mx + my * my + mz * mz)
    ux, uy, uz = q_rotate_inverse(q[0], q[1], q[2], q[3], 0.0, 0.0, 1.0)
    s = (mx * ux + my * uy + mz * uz) / n
    return math.asin(py_max(-1.0, py_min(1.0, s))) * RAD_TO_DEG


@njit
def set_reference(gate, p, q, mx, my, mz):
    n = math.sqrt(mx * mx + my * my + mz * mz)
    gate.mag_reference = p.mag_field_strength if p.mag_field_strength > 0.0 else n
    gate.mag_dip = dip(q, mx, my, mz)
    gate.mag_has_reference = True
    gate.mag_rejected_since = math.nan


@njit
def implausible(gate, st, out, mx, my, mz):
    """A reading no Earth field gives (saturated, uncalibrated): counted, logged once."""
    if plausible(mx, my, mz):
        return False
    st.mag_rejected += 1
    gate.mag_implausible = math.sqrt(mx * mx + my * my + mz * mz)
    if not gate.mag_said_implausible:
        gate.mag_said_implausible = True
        out.events |= EV_LOG_MAG
    return True


@njit
def mag_usable(gate, p, st, out, q, mx, my, mz, t):
    """Whether this magnetometer reading may correct the heading (see the module docstring)."""
    if implausible(gate, st, out, mx, my, mz):
        return False
    if not gate.mag_has_reference:
        set_reference(gate, p, q, mx, my, mz)
        return True
    n = math.sqrt(mx * mx + my * my + mz * mz)
    ref = gate.mag_reference
    if abs(n - ref) <= p.mag_rejection * ref and \
            abs(dip(q, mx, my, mz) - gate.mag_dip) <= p.mag_dip_rejection:
        gate.mag_rejected_since = math.nan
        return True
    st.mag_rejected += 1
    if math.isnan(gate.mag_rejected_since):
        gate.mag_rejected_since = t
    if p.mag_recovery_time > 0.0 and t - gate.mag_rejected_since >= p.mag_recovery_time:
        set_reference(gate, p, q, mx, my, mz)
        st.mag_recoveries += 1
        out.events |= EV_LOG_MAG
        return True
    return False
