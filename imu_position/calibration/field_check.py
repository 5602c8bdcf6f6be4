"""Whether a magnetometer in use is calibrated: a live check on the readings themselves.

The Earth field has one magnitude in every orientation, so a calibrated magnetometer's readings
lie on a sphere centred on zero. A hard-iron offset b (an uncalibrated sensor, a magnet or a
phone carried with it) moves that sphere: the readings then lie on |m - b| = F, and the 9D
heading turns towards b by up to tens of degrees (5 µT across a 17 µT horizontal field: 17°).
Only rotation shows it: at one attitude an offset reads as another field direction.

FieldCheck keeps the latest reading in each of CELLS equal-area direction cells (so memory is
bounded and a long still spell fills one cell), and refits the sphere every REFIT readings. It
reports an offset when the fit is sound (the readings fill MIN_COVERAGE of the cells, the
sphere's radius is an Earth field, the readings lie within MAX_RESIDUAL of it, and the centre
explains the magnitude's spread) and the centre is more than OFFSET_RATIO of the field from
zero. The cells are the readings' directions from a centre, zero until then: an offset larger
than the field (a magnet attached at 1 cm: 58 µT on a 44 µT field, BROAD trial 32) keeps the
directions from zero within a cone of a sixth of the cells at most. So when the cells cover
PROVISIONAL but not MIN_COVERAGE, a robust fit (the sphere through four readings that most
readings lie on, refitted on those: readings from before the magnet, or taken while it was
being attached, lie on no sphere with them) that zero lies outside moves the cells' centre to
its sphere's, and later ones keep it there; the fits of cells so moved are robust too. A
disturbance that comes and goes (a magnet passing) fits no sphere: that is VQF's magnetic
rejection's to handle, not this check's. On BROAD (benchmarks/broad_witnesses.py), as
recorded, only trial 32 is reported, while its magnet is attached (the phone of 26 and the
stationary magnet of 28 are not); with (15, -10, 8) µT added, every trial that turns and is
not disturbed is, at 19-20 µT, and 32.

add() returns each sound fit with the row of its last reading: the estimator takes an offset's
centre off the readings its heading uses from the next row on (mag_hard_iron_correction, VQF
engine), and nothing once a fit finds the readings centred (their magnitude itself within
MAX_RESIDUAL: calibrated, e.g. by the calibrator node's ~/fit_and_save while running). Readings
that leave the latest sphere (more than half of a window of DEPART binned readings further
than OFF_SPHERE of its radius from it, twice what a sound fit allows: a calibration applied
upstream, or a lasting disturbance) clear the cells, so the next fit is of the readings as they
are now, not a mix of both. Once they have left a sound sphere, its field is known: the Earth
field's magnitude does not change when a magnet is removed or a calibration applied. So
readings whose magnitude alone is that field, on PROVISIONAL of the cells, are a centred fit,
and nothing is taken off any more (trial 32: the magnet's offset no longer taken off from 98 s,
where it was to the end: VQF rejected the field for 60 s, then took a wrong one). Offsets
themselves are taken from sound fits only: a robust fit on a tenth of the cells is fooled by a
disturbance that drifts with the sensor's place (docs/estimator.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from imu_position.calibration.magnetometer import fibonacci_directions, fit_sphere

CELLS = 300
EVERY = 4                   # one reading in EVERY is binned (neighbours say the same)
REFIT = 500                 # readings between fits
MIN_COVERAGE = 0.3          # of the cells, by the readings' own directions
MAX_RESIDUAL = 0.05         # rms of |m - c| - r, as a share of r
OFFSET_RATIO = 0.1          # a centre this far from zero, as a share of r, is reported
EXPLAINED = 2.0             # the raw magnitude's spread at least this many times the fit's
OFF_SPHERE = 0.1            # a reading this far off the latest sphere (share of its radius;
DEPART = 64                 # twice what a fit allows), more than half of a window of DEPART
                            # binned ones: the readings have left it
EARTH_FIELD = (15e-6, 100e-6)   # T
PROVISIONAL = 0.1           # of the cells: a robust fit that only places the cells' centre
DRAWS = 200                 # its random draws of four readings (a fixed seed: reproducible)
_CELLS = fibonacci_directions(CELLS)


@dataclass
class FieldOffset:
    centre: np.ndarray       # T, sensor frame: the sphere's centre (the hard-iron offset)
    radius: float            # T: the field magnitude the sphere gives
    residual: float          # T: rms of the readings off the sphere
    readings: int            # readings the fit used
    hard_iron: bool = True   # False: the readings are centred (calibrated): nothing to take off
    provisional: bool = False   # judged on fewer cells than a sound fit (_provisional): centred

    @property
    def ratio(self) -> float:
        return float(np.linalg.norm(self.centre)) / self.radius


class FieldCheck:
    """Feed it the magnetometer readings used (tesla, sensor frame); `offset` is a FieldOffset
    once the readings show one (see the module docstring), else None."""

    def __init__(self):
        self._cell = np.zeros((CELLS, 3))
        self._filled = np.zeros(CELLS, bool)
        self._centre = np.zeros(3)       # T: the cells are directions from it
        self._seen = 0                   # readings offered (EVERY-th of them binned)
        self._since_fit = 0
        self._sphere: Optional[FieldOffset] = None   # the latest sound fit
        self._off_n = 0                  # binned readings of the present window, and how
        self._off_count = 0              # many of them are off the sphere
        self.departures = 0              # times the readings left it (the cells cleared)
        self._left_radius = 0.0          # T: the field of the sound sphere the readings left
        self.sound_fits = 0
        self.offset: Optional[FieldOffset] = None

    def add(self, readings: np.ndarray) -> list:
        """Readings (K, 3) in time order; NaN rows (no reading) are skipped. A fit follows
        every REFIT-th reading, however the readings are cut into calls. Returns the fits this
        call made, [(row, FieldOffset)]: the sound ones, and a provisional centred one once the
        readings left a sphere (_provisional); row indexes `readings` (the reading that
        completed the fit), so a caller can apply an offset from the next row on."""
        m = np.asarray(readings, float).reshape(-1, 3)
        rows = np.flatnonzero(np.isfinite(m).all(axis=1))
        rows = rows[np.linalg.norm(m[rows], axis=1) > 0.0]
        m = m[rows]
        found = []
        pos = 0
        while pos < len(m):
            chunk = m[pos:pos + REFIT - self._since_fit]
            self._bin(chunk)
            self._since_fit += len(chunk)
            pos += len(chunk)
            if self._since_fit == REFIT:
                self._since_fit = 0
                fit = self._fit()
                if fit is not None:
                    self.sound_fits += not fit.provisional
                    self._sphere, self._off_n, self._off_count = fit, 0, 0
                    self.offset = fit if fit.hard_iron else None
                    found.append((int(rows[pos - 1]), fit))
        return found

    @property
    def coverage(self) -> float:
        """The share of the direction cells the readings fill now (MIN_COVERAGE to fit)."""
        return float(self._filled.mean())

    def _bin(self, m: np.ndarray) -> None:
        """Every EVERY-th reading (counted from the first ever) into its direction cell."""
        pick = np.arange((-self._seen) % EVERY, len(m), EVERY)
        self._seen += len(m)
        if not len(pick):
            return
        v = m[pick]
        if self._sphere is not None:
            v = v[self._after_departure(v):]
            if not len(v):
                return
        self._put(v)

    def _put(self, v: np.ndarray) -> None:
        """Readings v (time order) into the cells of their directions from self._centre."""
        d = v - self._centre
        n = np.linalg.norm(d, axis=1)
        v, d, n = v[n > 0.0], d[n > 0.0], n[n > 0.0]
        if not len(v):
            return
        cells = np.argmax((d / n[:, None]) @ _CELLS.T, axis=1)
        # the latest reading of each cell: the last occurrence in time order
        last = len(cells) - 1 - np.unique(cells[::-1], return_index=True)[1]
        self._cell[cells[last]] = v[last]
        self._filled[cells[last]] = True

    def _recentre(self, centre: np.ndarray) -> None:
        """The cells as directions from centre, the readings in them kept."""
        kept = self._cell[self._filled].copy()
        self._filled[:] = False
        self._centre = np.array(centre, float)
        self._put(kept)

    def _after_departure(self, v: np.ndarray) -> int:
        """Where in the binned readings v the readings left the latest sphere (the end of the
        first window of DEPART, counted across calls, more than half of whose readings are
        further than OFF_SPHERE from it), the cells then cleared; 0 when they did not."""
        s = self._sphere
        # counted, not summed: corrupt readings (fewer than half of a window) cannot do it
        off = np.abs(np.linalg.norm(v - s.centre, axis=1) - s.radius) > OFF_SPHERE * s.radius
        cs = np.concatenate(([0], np.cumsum(off)))
        ends = np.arange(DEPART - self._off_n - 1, len(v), DEPART)   # rows closing a window
        sums = cs[ends + 1] - cs[np.maximum(ends + 1 - DEPART, 0)]
        if len(ends):
            sums[0] += self._off_count
        left = np.flatnonzero(2 * sums > DEPART)
        if len(left):
            self._left_radius = s.radius
            self._filled[:] = False
            self._centre = np.zeros(3)
            self._sphere, self.offset = None, None
            self._off_n, self._off_count = 0, 0
            self.departures += 1
            return int(ends[left[0]]) + 1
        if len(ends):
            self._off_count = int(cs[-1] - cs[ends[-1] + 1])
            self._off_n = len(v) - int(ends[-1]) - 1
        else:
            self._off_count += int(cs[-1])
            self._off_n += len(v)
        return 0

    def _fit(self) -> Optional[FieldOffset]:
        coverage = self._filled.mean()
        if PROVISIONAL <= coverage < MIN_COVERAGE:
            return self._provisional()
        if coverage < MIN_COVERAGE:
            return None
        p = self._cell[self._filled]
        norm = np.linalg.norm(p, axis=1)
        if np.std(norm) <= MAX_RESIDUAL * np.mean(norm) and \
                EARTH_FIELD[0] <= np.mean(norm) <= EARTH_FIELD[1]:
            # the magnitude alone is constant: centred on zero (calibrated)
            return FieldOffset(np.zeros(3), float(np.mean(norm)), float(np.std(norm)), len(p),
                               False)
        if self._centre.any():
            # cells moved to a robust fit's centre: fitted robustly too (they may keep readings
            # of the sphere before, in cells the sensor has not turned through since)
            sphere = robust_sphere(p)
            if sphere is None:
                return None
            centre, radius = sphere
            on = np.abs(np.linalg.norm(p - centre, axis=1) - radius) <= OFF_SPHERE * radius
            p, norm = p[on], norm[on]
        else:
            centre, radius = fit_sphere(p)
        if not EARTH_FIELD[0] <= radius <= EARTH_FIELD[1]:
            return None
        residual = float(np.sqrt(np.mean((np.linalg.norm(p - centre, axis=1) - radius) ** 2)))
        if residual > MAX_RESIDUAL * radius or np.std(norm) < EXPLAINED * residual:
            return None
        found = FieldOffset(centre, radius, residual, len(p))
        if found.ratio <= OFFSET_RATIO:      # sound, and too small to take off or report
            found.hard_iron = False
        return found

    def _provisional(self) -> Optional[FieldOffset]:
        """On too few cells to judge a sphere by (PROVISIONAL to MIN_COVERAGE): after the
        readings left a sound fit's sphere, their magnitude alone that sphere's field (the
        Earth field's magnitude is what it was: a magnet removed, a calibration applied
        upstream) is a centred fit, nothing to take off any more. Else a robust fit's sphere
        places the cells' centre: moved there when zero (or the present centre) lies outside
        it, or, once moved, when it moved by more than OFF_SPHERE of its radius. Such a fit is
        not taken off: a disturbance that drifts with the sensor's place fits one for a while
        too (docs/estimator.md, the fits tried on a tenth of the cells)."""
        p = self._cell[self._filled]
        left = self._left_radius
        if left:
            norm = np.linalg.norm(p, axis=1)
            mean, spread = float(np.mean(norm)), float(np.std(norm))
            if spread <= MAX_RESIDUAL * mean and abs(mean - left) <= MAX_RESIDUAL * left:
                self._left_radius = 0.0
                return FieldOffset(np.zeros(3), mean, spread, len(p), False, provisional=True)
        sphere = robust_sphere(p)
        if sphere is None:
            return None
        centre, radius = sphere
        moved = float(np.linalg.norm(centre - self._centre))
        if moved > radius or (self._centre.any() and moved > OFF_SPHERE * radius):
            self._recentre(centre)
        return None


def robust_sphere(p: np.ndarray):
    """(centre, radius) of the Earth-field sphere most of the points p lie on (within
    OFF_SPHERE of its radius; at least half of them), least-squares on those and within
    MAX_RESIDUAL of it; None if there is none. The spheres tried pass through four points
    drawn at random, DRAWS times, with a fixed seed."""
    n = len(p)
    if n < 8:
        return None
    rng = np.random.default_rng(0)
    q = p[np.argsort(rng.random((DRAWS, n)), axis=1)[:, :4]]      # (DRAWS, 4, 3): 4 distinct
    # |x - c|² = r² through four points: 2 (q_i - q_0)·c = |q_i|² - |q_0|²
    a = 2.0 * (q[:, 1:] - q[:, :1])
    b = (q[:, 1:] ** 2).sum(axis=2) - (q[:, :1] ** 2).sum(axis=2)
    # four points nearly in a plane (a sensor turning about one axis: a circle) fix no sphere
    scale = np.abs(a).max(axis=(1, 2)) ** 3
    solvable = np.abs(np.linalg.det(a)) > 1e-6 * scale
    if not solvable.any():
        return None
    try:
        c = np.linalg.solve(a[solvable], b[solvable][..., None])[..., 0]      # (K, 3)
    except np.linalg.LinAlgError:
        return None
    r = np.linalg.norm(q[solvable][:, 0] - c, axis=1)
    earth = (r >= EARTH_FIELD[0]) & (r <= EARTH_FIELD[1])
    if not earth.any():
        return None
    c, r = c[earth], r[earth]
    inliers = np.abs(np.linalg.norm(p[None] - c[:, None], axis=2) - r[:, None]) \
        <= OFF_SPHERE * r[:, None]
    best = inliers[int(np.argmax(inliers.sum(axis=1)))]
    if 2 * best.sum() < n or best.sum() < 8:
        return None
    centre, radius = fit_sphere(p[best])
    residual = np.sqrt(np.mean((np.linalg.norm(p[best] - centre, axis=1) - radius) ** 2))
    if not (EARTH_FIELD[0] <= radius <= EARTH_FIELD[1] and residual <= MAX_RESIDUAL * radius):
        return None
    return centre, radius


OFFSET_PREFIX = 'the magnetometer is not calibrated'


def offset_reason(offset: FieldOffset, removed_t: Optional[float] = None,
                  left: bool = False) -> str:
    """What /diagnostics and `imu-position process` say about it (removed_t: s, when the
    estimator began to take it off the readings, mag_hard_iron_correction; None: it does not;
    left: the readings have left its sphere since, and it is still taken off)."""
    c = offset.centre * 1e6
    since = ('; the readings have left that sphere since, and it stays taken off until they '
             'show where they lie now' if left else '')
    removed = (f'; taken off the readings the heading uses since t={removed_t:.1f} s '
               f'(mag_hard_iron_correction: a soft iron is not), but '
               if removed_t is not None else '; ')
    return (f'{OFFSET_PREFIX}: its readings {"lay" if left else "lie"} on a sphere centred '
            f'{np.linalg.norm(c):.1f} uT off zero ({c[0]:+.1f}, {c[1]:+.1f}, {c[2]:+.1f} uT; '
            f'{100 * offset.ratio:.0f} % of the {offset.radius * 1e6:.1f} uT field{since}), '
            f'a hard-iron offset (or a magnet or steel that moves with it) that turns the 9D '
            f'heading'
            f'{removed}calibrate it with what it is mounted on (docs/calibration.md)')
