"""The fit figure: magnetometer readings before and after calibration (the paper's figure 3)."""
from __future__ import annotations

import numpy as np

from imu_position.calibration.model import Calibration
from imu_position.errors import InputError

_MAX_POINTS = 4000     # a scatter of more points only slows the plot down


def plot_fit(path: str, raw_mag: np.ndarray, cal: Calibration, title: str = '',
             outputs=None) -> None:
    """Write a 3D scatter of raw (left) and calibrated (right) readings in uT to `path`."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    raw = np.asarray(raw_mag, dtype=float)
    raw = raw[np.isfinite(raw).all(axis=1)]
    if len(raw) > _MAX_POINTS:
        raw = raw[np.linspace(0, len(raw) - 1, _MAX_POINTS).astype(int)]
    fixed = cal.correct_mag(raw)
    fig = plt.figure(figsize=(11, 5.2))
    if title:
        fig.suptitle(title)
    radius = cal.mag_field_magnitude or float(np.mean(np.linalg.norm(fixed, axis=1)))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    sphere = [radius * 1e6 * f for f in (np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v))]
    for k, (points, name, centre) in enumerate(
            ((raw, 'before calibration (raw)', cal.mag_offset),
             (fixed, 'after calibration', np.zeros(3)))):
        ax = fig.add_subplot(1, 2, k + 1, projection='3d')
        p = points * 1e6
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=2, c=p[:, 2], cmap='viridis', depthshade=False)
        if k == 1:
            ax.plot_wireframe(*sphere, color='0.6', linewidth=0.4)
        ax.scatter(*[[c * 1e6] for c in centre], color='red', s=30, marker='+')
        half = max(np.abs(p - centre * 1e6).max(), radius * 1e6) * 1.05
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre * 1e6):
            setter(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel('x (uT)')
        ax.set_ylabel('y (uT)')
        ax.set_zlabel('z (uT)')
        ax.set_title(name)
    fig.text(0.5, 0.02, f'offset [{", ".join(f"{c * 1e6:.1f}" for c in cal.mag_offset)}] uT, '
                        f'sphere radius {radius * 1e6:.1f} uT, residual {cal.mag_residual_rms:.2%}, '
                        f'coverage {cal.mag_coverage:.0%}', ha='center')
    from imu_position.io.outputs import savefig_atomic
    try:
        savefig_atomic(fig, path, outputs, dpi=110)
    except ValueError as exc:       # e.g. an unsupported file extension
        raise InputError(f'cannot write plot {path}: {exc}') from None
    finally:
        plt.close(fig)
