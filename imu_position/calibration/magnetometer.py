"""Magnetometer hard- and soft-iron calibration by an ellipsoid fit.

A distorted magnetometer reads m = D h + b, with h the true field in the sensor
frame (|h| = local field magnitude F), b the hard-iron offset and D the soft-iron
distortion. Over all orientations the readings lie on the ellipsoid
(m - b)^T E (m - b) = 1. We fit it as a general quadric by linear least squares
(on centred, scaled points, for conditioning), refine the centre and shape
geometrically (radial residual), and return the symmetric A = R E^(1/2) that maps
the ellipsoid onto a sphere of radius R: A (m - b) has length R for every reading.

A rotation of the sensor frame cannot be seen in magnetometer data alone, so
only the symmetric A (the one with no extra rotation) is determined. R is the
field magnitude when given, else the geometric mean of the semi-axes (the
sphere with the ellipsoid's volume), the "mean radius" of the fit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from imu_position.calibration.model import CalibrationError

MIN_POINTS = 50
MIN_COVERAGE = 0.3
COVERAGE_CELLS = 100
# Below this ratio of the smallest to the largest spread the points are a plane (or line).
PLANAR_RATIO = 0.05
MAX_RESIDUAL = 0.1
MAX_AXIS_RATIO = 10.0
# The fit's error grows with this (and, for a partial cap, with the square of the noise:
# a bias, not only scatter). In the benchmark's sweep at the measured 0.4 uT noise, full and
# hemisphere collections and three single turns about x, y, z (only 44 % coverage) gave 2-9
# and offset errors <= 0.3 %; tilts limited to 60 deg gave ~39 and 2-4 %. So conditioning,
# not coverage alone, decides acceptance.
MAX_CONDITION = 30.0


@dataclass
class MagnetometerFit:
    offset: np.ndarray            # (3,) hard iron b, same unit as the points
    soft_iron: np.ndarray         # (3, 3) symmetric A
    radius: float                 # R, same unit as the points
    points: int
    residual_rms: float           # RMS of |A(m - b)| - R, relative to R
    coverage: float               # share of the sphere's direction cells with a reading
    condition_number: float       # of the scaled Jacobian of the geometric fit
    axis_ratio: float             # longest / shortest semi-axis of the raw ellipsoid

    def correct(self, mag: np.ndarray) -> np.ndarray:
        return (np.asarray(mag, dtype=float) - self.offset) @ self.soft_iron.T


def fibonacci_directions(count: int = COVERAGE_CELLS) -> np.ndarray:
    """`count` nearly evenly spread unit vectors; their Voronoi cells have about equal area."""
    i = np.arange(count) + 0.5
    z = 1.0 - 2.0 * i / count
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


_CELLS = fibonacci_directions()


def direction_coverage(vectors: np.ndarray, cells: np.ndarray = _CELLS) -> float:
    """Share of equal-area direction cells that hold at least one of `vectors` (N, 3)."""
    v = np.asarray(vectors, dtype=float)
    v = v[np.isfinite(v).all(axis=1)]
    norms = np.linalg.norm(v, axis=1)
    v = v[norms > 0] / norms[norms > 0, None]
    if len(v) == 0:
        return 0.0
    hit = np.zeros(len(cells), dtype=bool)
    for chunk in range(0, len(v), 4096):   # bounded memory for long collections
        hit[np.argmax(v[chunk:chunk + 4096] @ cells.T, axis=1)] = True
    return float(hit.mean())


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Offset-only fit: centre c and radius r of the least-squares sphere |p - c| = r."""
    p = _finite(points)
    if len(p) < 4:
        raise CalibrationError(f'too few magnetometer points for a sphere fit: {len(p)}')
    mean = p.mean(axis=0)
    q = p - mean
    design = np.column_stack([2.0 * q, np.ones(len(q))])
    sol, *_ = np.linalg.lstsq(design, (q * q).sum(axis=1), rcond=None)
    centre = sol[:3]
    radius = float(np.sqrt(max(sol[3] + centre @ centre, 0.0)))
    return centre + mean, radius


@dataclass
class Coverage:
    """How much of the field's directions a collection covers, as the fit counts it."""
    coverage: float               # share of direction cells (0..1)
    shape_known: bool             # in the frame of the fitted ellipsoid (else a rough figure)
    problem: Optional[str] = None   # why the ellipsoid is not determined yet (the fit's refusal)


def collection_coverage(points: np.ndarray, field_magnitude: Optional[float] = None,
                        min_points: int = MIN_POINTS, max_residual: float = MAX_RESIDUAL
                        ) -> Coverage:
    """The coverage figure of a collection: the one fit_ellipsoid checks against min_coverage
    and reports, so that live feedback (the calibrator's ~/coverage) and a fit agree.

    When the ellipsoid is determined (the geometric fit succeeds), the directions of the
    calibrated readings; a collection that never rotated is then a few cells, wherever the
    fit puts the centre of its noise. Otherwise a rough figure (shape_known False, problem
    says why): directions about a quick algebraic ellipsoid or sphere, counted only when the
    readings lie on that surface (a blob of noise is no shell, and its centre says nothing
    about directions: 0).
    """
    p = _finite(points)
    try:
        shape = _fit_shape(p, field_magnitude, min_points, max_residual)
    except CalibrationError as exc:
        return Coverage(_rough_coverage(p, max_residual), False, str(exc))
    return Coverage(shape.coverage, True, None)


def estimate_coverage(points: np.ndarray) -> float:
    return collection_coverage(points).coverage


def coverage_estimate(points: np.ndarray) -> tuple[float, bool]:
    """(coverage, shape_known) of collection_coverage (kept for callers of the old name)."""
    c = collection_coverage(points)
    return c.coverage, c.shape_known


def _rough_coverage(p: np.ndarray, max_residual: float) -> float:
    if len(p) < 10:
        return 0.0
    mean = p.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((p - mean) ** 2, axis=1))))
    if scale > 0 and len(p) >= 20:
        try:
            centre, shape = _algebraic_ellipsoid((p - mean) / scale)
            eigval, eigvec = np.linalg.eigh(shape)
            if eigval.min() > 0 and np.sqrt(eigval.max() / eigval.min()) <= MAX_AXIS_RATIO:
                root = eigvec @ np.diag(np.sqrt(eigval)) @ eigvec.T
                unit = ((p - mean) / scale - centre) @ root
                if _on_shell(np.linalg.norm(unit, axis=1), max_residual):
                    return direction_coverage(unit)
        except (CalibrationError, np.linalg.LinAlgError):
            pass
    try:
        centre, radius = fit_sphere(p)
    except (CalibrationError, np.linalg.LinAlgError):
        return 0.0
    d = p - centre
    if not radius > 0 or not _on_shell(np.linalg.norm(d, axis=1) / radius, max_residual):
        return 0.0
    return direction_coverage(d)


def _on_shell(radii: np.ndarray, max_residual: float) -> bool:
    """Whether relative radii (1 = on the surface) have an RMS deviation within max_residual."""
    return bool(np.sqrt(np.mean((radii - 1.0) ** 2)) <= max_residual)


def sphere_baseline(points: np.ndarray, field_magnitude: Optional[float] = None) -> MagnetometerFit:
    """The offset-only calibration (hard iron only), as a baseline for the ellipsoid fit."""
    p = _finite(points)
    centre, r = fit_sphere(p)
    radius = float(field_magnitude) if field_magnitude else r
    soft = np.eye(3) * (radius / r)
    resid = np.linalg.norm((p - centre) @ soft.T, axis=1) - radius
    return MagnetometerFit(centre, soft, radius, len(p), float(np.sqrt(np.mean(resid ** 2)) / radius),
                           direction_coverage(p - centre), float('nan'), 1.0)


def fit_ellipsoid(points: np.ndarray, field_magnitude: Optional[float] = None,
                  min_points: int = MIN_POINTS, min_coverage: float = MIN_COVERAGE,
                  max_residual: float = MAX_RESIDUAL,
                  max_condition: float = MAX_CONDITION) -> MagnetometerFit:
    """Fit hard iron b and symmetric soft iron A to raw readings (N, 3); NaN rows are ignored.

    Raises CalibrationError, naming the reason, for too few points, points on a
    plane or a line, poor coverage of directions, a quadric that is not an
    ellipsoid, readings that do not lie on one, or a fit that the readings
    determine too poorly (condition number above max_condition).
    """
    p = _finite(points)
    try:
        shape = _fit_shape(p, field_magnitude, min_points, max_residual)
    except _ShapeError as exc:
        rough = _rough_coverage(p, max_residual)
        if exc.coverage_first and rough < min_coverage:
            # the same figure the live feedback shows for this collection (collection_coverage)
            raise CalibrationError(_poor_coverage(rough, min_coverage)) from None
        raise
    if shape.coverage < min_coverage:
        raise CalibrationError(_poor_coverage(shape.coverage, min_coverage))
    if not shape.condition <= max_condition:
        raise CalibrationError(f'the readings determine the ellipsoid poorly (condition number '
                               f'{shape.condition:.0f}, limit {max_condition:g}; coverage '
                               f'{shape.coverage:.0%}): rotate the sensor through more orientations')
    return MagnetometerFit(shape.offset, shape.soft_iron, shape.radius, len(p), shape.residual_rms,
                           shape.coverage, shape.condition, shape.axis_ratio)


def _poor_coverage(coverage: float, min_coverage: float) -> str:
    return (f'poor coverage: readings span {coverage:.0%} of directions (need '
            f'{min_coverage:.0%}); rotate the sensor through more orientations')


class _ShapeError(CalibrationError):
    """The ellipsoid is not determined. coverage_first: a refusal that poor coverage explains
    (too few orientations), reported as poor coverage when the rough figure is below the
    minimum (coverage is checked first); not for too few readings, a bad field magnitude,
    readings on a plane or a line, or readings off any ellipsoid."""

    def __init__(self, message: str, coverage_first: bool = True):
        super().__init__(message)
        self.coverage_first = coverage_first


@dataclass
class _Shape:
    offset: np.ndarray
    soft_iron: np.ndarray
    radius: float
    residual_rms: float
    coverage: float
    condition: float
    axis_ratio: float


def _fit_shape(p: np.ndarray, field_magnitude: Optional[float], min_points: int,
               max_residual: float) -> _Shape:
    """The ellipsoid of finite readings p (N, 3), the directions its calibrated readings cover
    and the fit's conditioning; _ShapeError when it is not determined."""
    if len(p) < min_points:
        raise _ShapeError(f'too few magnetometer readings: {len(p)} (need at least {min_points});'
                          ' rotate the sensor through many orientations', coverage_first=False)
    if field_magnitude is not None and not (field_magnitude > 0 and np.isfinite(field_magnitude)):
        raise _ShapeError(f'field magnitude must be positive, got {field_magnitude!r}',
                          coverage_first=False)

    mean = p.mean(axis=0)
    spread = np.linalg.svd(p - mean, compute_uv=False)
    if spread[0] <= 0 or spread[2] / spread[0] < PLANAR_RATIO:
        what = 'a line or a point' if spread[0] <= 0 or spread[1] / spread[0] < PLANAR_RATIO \
            else 'a plane'
        raise _ShapeError(f'magnetometer readings lie on {what} (thickness '
                          f'{0 if spread[0] <= 0 else spread[2] / spread[0]:.1%} of width): '
                          'rotate the sensor about more than one axis', coverage_first=False)

    scale = float(np.sqrt(np.mean(np.sum((p - mean) ** 2, axis=1))))
    x = (p - mean) / scale
    try:
        centre, shape = _algebraic_ellipsoid(x)
    except CalibrationError as exc:
        raise _ShapeError(str(exc)) from None
    centre, shape, jac = _refine(x, centre, shape)

    eigval, eigvec = np.linalg.eigh(shape)
    if eigval.min() <= 0:
        raise _ShapeError('the geometric refinement did not converge to an ellipsoid; '
                          'rotate the sensor through more orientations')
    semi_axes = 1.0 / np.sqrt(eigval)
    axis_ratio = float(semi_axes.max() / semi_axes.min())
    if axis_ratio > MAX_AXIS_RATIO:
        raise _ShapeError(f'implausible ellipsoid (axis ratio {axis_ratio:.1f}): the readings '
                          'do not cover enough orientations, or the field changed while collecting')

    unit_map = eigvec @ np.diag(np.sqrt(eigval)) @ eigvec.T / scale   # raw units -> unit sphere
    offset = mean + scale * centre
    radius = float(field_magnitude) if field_magnitude else float(scale * np.exp(np.mean(np.log(semi_axes))))
    soft_iron = radius * unit_map
    soft_iron = 0.5 * (soft_iron + soft_iron.T)

    calibrated = (p - offset) @ soft_iron.T
    resid = np.linalg.norm(calibrated, axis=1) / radius - 1.0
    residual_rms = float(np.sqrt(np.mean(resid ** 2)))
    if residual_rms > max_residual:
        raise _ShapeError(f'readings do not lie on an ellipsoid (residual {residual_rms:.1%} of '
                          f'the radius, limit {max_residual:.0%}): the field changed while '
                          'collecting (nearby iron, moving magnets?)', coverage_first=False)
    # Conditioning of the scaled problem: large when the readings barely constrain the fit.
    sv = np.linalg.svd(jac, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float('inf')
    return _Shape(offset, soft_iron, radius, residual_rms, direction_coverage(calibrated),
                  condition, axis_ratio)


def _finite(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise CalibrationError(f'magnetometer readings must be an (N, 3) array, got shape {p.shape}')
    return p[np.isfinite(p).all(axis=1)]


def _algebraic_ellipsoid(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """General quadric x^T Q x + 2 v^T x + d = 0 by total least squares; returns centre c and E
    with (x - c)^T E (x - c) = 1."""
    X, Y, Z = x.T
    design = np.column_stack([X * X, Y * Y, Z * Z, 2 * X * Y, 2 * X * Z, 2 * Y * Z,
                              2 * X, 2 * Y, 2 * Z, np.ones(len(x))])
    _, _, vt = np.linalg.svd(design, full_matrices=False)
    a, b, c, h, g, f, p, q, r, d = vt[-1]
    quad = np.array([[a, h, g], [h, b, f], [g, f, c]])
    lin = np.array([p, q, r])
    eig = np.linalg.eigvalsh(quad)
    if eig.max() <= 0:
        quad, lin, d = -quad, -lin, -d
        eig = -eig[::-1]
    if eig.min() <= 0:
        raise CalibrationError('magnetometer readings do not form an ellipsoid (the fitted quadric '
                               'is open): they cover too few orientations; rotate the sensor '
                               'through more of them')
    centre = -np.linalg.solve(quad, lin)
    k = centre @ quad @ centre - d
    if not k > 0:
        raise CalibrationError('magnetometer readings do not form an ellipsoid (empty quadric): '
                               'rotate the sensor through more orientations')
    return centre, quad / k


_UPPER = np.triu_indices(3)


def _refine(x: np.ndarray, centre: np.ndarray, shape: np.ndarray):
    """Geometric refinement: minimise the radial residual |L (x - c)| - 1 over c and symmetric L."""
    eigval, eigvec = np.linalg.eigh(shape)
    root = eigvec @ np.diag(np.sqrt(np.clip(eigval, 1e-12, None))) @ eigvec.T

    def unpack(theta):
        m = np.zeros((3, 3))
        m[_UPPER] = theta[3:]
        return theta[:3], m + np.triu(m, 1).T

    def residual(theta):
        c, m = unpack(theta)
        return np.linalg.norm((x - c) @ m, axis=1) - 1.0

    rows, cols = _UPPER

    def jacobian(theta):
        # r = |u| - 1, u = L d, d = x - c, L symmetric: dr/dc = -L u/|u|, dr/dL_jk = (u_j d_k + u_k d_j)/|u|
        # for j < k and u_j d_j/|u| on the diagonal.
        c, m = unpack(theta)
        d = x - c
        u = d @ m
        norm = np.linalg.norm(u, axis=1)
        norm[norm == 0] = 1e-12
        unit = u / norm[:, None]
        dl = unit[:, rows] * d[:, cols] + np.where(rows != cols, unit[:, cols] * d[:, rows], 0.0)
        return np.column_stack([-unit @ m, dl])

    theta0 = np.concatenate([centre, root[_UPPER]])
    try:
        # Bounded effort: a fit that needs more is ill-determined and the checks refuse it.
        from scipy.optimize import least_squares   # 0.8 s to import: only when fitting
        sol = least_squares(residual, theta0, jac=jacobian, method='lm', max_nfev=200)
        theta, jac = sol.x, sol.jac
        if not np.isfinite(theta).all():
            raise ValueError
    except (ValueError, np.linalg.LinAlgError):
        theta = theta0
        jac = _numeric_jacobian(residual, theta0)
    c, m = unpack(theta)
    return c, m @ m, jac


def _numeric_jacobian(fun, theta, step=1e-6):
    f0 = fun(theta)
    cols = []
    for i in range(len(theta)):
        t = theta.copy()
        t[i] += step
        cols.append((fun(t) - f0) / step)
    return np.column_stack(cols)
