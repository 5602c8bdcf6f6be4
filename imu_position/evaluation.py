"""Score an estimate against the simulator's truth (ROS-free), as the benchmark and demo do.

Estimate: t (N,), position (N, 3) world, orientation (N, 4) (w, x, y, z) sensor->world, for
example an `imu-position process` output CSV (header t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary).
Truth: imu_position.simulation.Truth (or a truth CSV with its _steps.csv).

How each number is defined:
* Step displacement: the estimate is read at the *end of the rest after each step* (just
  before the next step starts, or at the end of the record), so zero-velocity/drift
  corrections made during the rest count, and consecutive steps chain without gaps.
  along_error_pct = (d_est·u - |d|) / |d| · 100 with u the true step direction; the headline
  "per-step error" is |along_error_pct|. vector_error_pct includes the off-axis error.
* Return-to-start: |p_est - p_true| at the end of the rest after every step that ends where the
  scenario started; the worst of them is reported. End error: |p_est - p_true| at the last sample.
* Lateral / vertical drift: max over the record of the horizontal error perpendicular to the
  current step direction, and of |z_est - z_true|.
* Orientation: tilt error = angle between estimated and true gravity direction in the sensor
  frame; heading error = twist about world z of q_true ⊗ q_est*; RMS after `skip_s` (1 s).
* Noise floor: a move of duration T between two zero-velocity updates, with linear drift
  removal, cannot beat σ = N·√(T³/12) for white acceleration noise of density N (m/s²/√Hz).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import List, Optional, Sequence

import numpy as np

from imu_position.errors import InputError

OUTPUT_HEADER = ['t', 'x', 'y', 'z', 'qw', 'qx', 'qy', 'qz', 'vx', 'vy', 'vz', 'stationary']


@dataclass
class Estimate:
    t: np.ndarray
    position: np.ndarray
    orientation: Optional[np.ndarray] = None
    velocity: Optional[np.ndarray] = None
    stationary: Optional[np.ndarray] = None


def read_output_csv(path) -> Estimate:
    """Read an estimator output CSV (header t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary)."""
    try:
        with open(path, 'r', encoding='ascii', errors='replace') as f:
            header = [h.strip() for h in f.readline().strip().split(',')]
            if header[:len(OUTPUT_HEADER)] != OUTPUT_HEADER:
                raise InputError(f'{path}: expected header {",".join(OUTPUT_HEADER)}')
            arr = np.loadtxt(f, delimiter=',', ndmin=2, usecols=range(len(OUTPUT_HEADER)))
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f'{path}: not a numeric output CSV ({exc})') from None
    return Estimate(arr[:, 0], arr[:, 1:4], arr[:, 4:8], arr[:, 8:11], arr[:, 11] > 0.5)


# --------------------------------------------------------------------------- orientation

def _qmul(p, q):
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw], -1)


def gravity_in_sensor(q):
    """World +z expressed in the sensor frame: third row of R(q)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)


def orientation_errors(q_est: np.ndarray, q_true: np.ndarray):
    """(tilt_deg, heading_deg) per sample; heading signed in (-180, 180]."""
    q_est = q_est / np.linalg.norm(q_est, axis=1, keepdims=True)
    q_true = q_true / np.linalg.norm(q_true, axis=1, keepdims=True)
    g_est, g_true = gravity_in_sensor(q_est), gravity_in_sensor(q_true)
    cosang = np.clip(np.sum(g_est * g_true, axis=1), -1.0, 1.0)
    tilt = np.degrees(np.arccos(cosang))
    err = _qmul(q_est, q_true * np.array([1.0, -1.0, -1.0, -1.0]))   # world-frame error
    heading = np.degrees(2.0 * np.arctan2(err[:, 3], err[:, 0]))
    heading = (heading + 180.0) % 360.0 - 180.0
    return tilt, heading


# --------------------------------------------------------------------------- scoring

def turned_onto(est: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, float]:
    """est (N, 3) turned about the vertical by the angle (rad) that best takes its horizontal
    onto ref's (least squares): a dead-reckoned path's heading is free, so it is scored after
    one fitted yaw. Returns (turned, angle)."""
    h = est[:, :2].T @ ref[:, :2]
    angle = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = math.cos(angle), math.sin(angle)
    turned = np.array(est, float)
    turned[:, 0] = c * est[:, 0] - s * est[:, 1]
    turned[:, 1] = s * est[:, 0] + c * est[:, 1]
    return turned, angle


@dataclass
class StepScore:
    index: int
    t_start: float
    t_end: float
    t_read: float
    length_m: float
    along_error_pct: float
    vector_error_pct: float
    floor_pct: float            # 1σ noise floor of this step, % of its length


@dataclass
class Score:
    steps: List[StepScore] = field(default_factory=list)
    mean_abs_step_error_pct: float = float('nan')
    worst_step_error_pct: float = float('nan')
    return_to_start_m: float = float('nan')     # worst over the returns
    end_error_m: float = float('nan')
    lateral_drift_m: float = float('nan')
    vertical_drift_m: float = float('nan')
    tilt_rms_deg: float = float('nan')
    heading_rms_deg: float = float('nan')
    floor_mean_step_pct: float = float('nan')   # mean 1σ floor over steps
    floor_end_m: float = float('nan')           # quadrature sum of step floors (1σ)

    def as_dict(self) -> dict:
        d = asdict(self)
        return d

    def summary(self) -> dict:
        d = self.as_dict()
        d.pop('steps')
        return d


def step_noise_floor(duration_s: float, accel_noise_density: float) -> float:
    """1σ position error (m) of a ZUPT-bounded move: N·√(T³/12), N in m/s²/√Hz."""
    return accel_noise_density * math.sqrt(duration_s ** 3 / 12.0)


def score(estimate: Estimate, truth, accel_noise_density: Optional[float] = None,
          skip_s: float = 1.0, read_margin_s: float = 0.02) -> Score:
    """Score an estimate against truth (see module docstring for the definitions)."""
    t_true = np.asarray(truth.t, dtype=float)
    t_est = np.asarray(estimate.t, dtype=float)
    if len(t_est) < 2:
        raise InputError('estimate has fewer than 2 samples')
    pos_est = np.column_stack([np.interp(t_true, t_est, estimate.position[:, i]) for i in range(3)])
    err = pos_est - truth.position
    out = Score()
    steps = list(truth.steps)

    # ---- step displacements read at the end of the following rest
    def read_time(k):
        nxt = steps[k + 1].t_start if k + 1 < len(steps) else t_true[-1] + read_margin_s
        return max(steps[k].t_end, nxt - read_margin_s)

    def at(t):
        i = min(np.searchsorted(t_true, t), len(t_true) - 1)
        return i

    prev_i = at(steps[0].t_start - read_margin_s) if steps else 0
    for k, s in enumerate(steps):
        i = at(read_time(k))
        d_true = np.asarray(s.end_position) - np.asarray(s.start_position)
        length = float(np.linalg.norm(d_true))
        if length == 0:
            prev_i = i
            continue
        u = d_true / length
        d_est = pos_est[i] - pos_est[prev_i]
        floor = (step_noise_floor(s.t_end - s.t_start, accel_noise_density) / length * 100.0
                 if accel_noise_density else float('nan'))
        out.steps.append(StepScore(k, s.t_start, s.t_end, float(t_true[i]), length,
                                   float((d_est @ u - length) / length * 100.0),
                                   float(np.linalg.norm(d_est - d_true) / length * 100.0), floor))
        prev_i = i
    if out.steps:
        along = np.abs([s.along_error_pct for s in out.steps])
        out.mean_abs_step_error_pct = float(along.mean())
        out.worst_step_error_pct = float(along.max())
        if accel_noise_density:
            out.floor_mean_step_pct = float(np.mean([s.floor_pct for s in out.steps]))
            out.floor_end_m = float(math.sqrt(sum(
                step_noise_floor(s.t_end - s.t_start, accel_noise_density) ** 2 for s in out.steps)))

    # ---- return to start and end error
    origin = truth.position[0]
    returns = [at(read_time(k)) for k, s in enumerate(steps)
               if np.linalg.norm(np.asarray(s.end_position) - origin) < 1e-9]
    if returns:
        out.return_to_start_m = float(max(np.linalg.norm(err[i]) for i in returns))
    out.end_error_m = float(np.linalg.norm(err[-1]))

    # ---- drift: vertical, and horizontal perpendicular to the current step direction
    out.vertical_drift_m = float(np.abs(err[:, 2]).max())
    direction = np.zeros((len(t_true), 2))
    for s in steps:
        d = (np.asarray(s.end_position) - np.asarray(s.start_position))[:2]
        if np.linalg.norm(d) > 1e-12:
            direction[t_true >= s.t_start] = d / np.linalg.norm(d)
    have = np.linalg.norm(direction, axis=1) > 0
    lateral = np.linalg.norm(err[:, :2], axis=1)       # no step yet: all horizontal error
    perp = np.column_stack([-direction[:, 1], direction[:, 0]])
    lateral[have] = np.abs(np.sum(err[have, :2] * perp[have], axis=1))
    out.lateral_drift_m = float(lateral.max())

    # ---- orientation after the first second
    if estimate.orientation is not None and truth.orientation is not None:
        idx = np.clip(np.searchsorted(t_est, t_true), 0, len(t_est) - 1)
        tilt, heading = orientation_errors(np.asarray(estimate.orientation)[idx], truth.orientation)
        sel = t_true >= t_true[0] + skip_s
        if sel.any():
            out.tilt_rms_deg = float(np.sqrt(np.mean(tilt[sel] ** 2)))
            out.heading_rms_deg = float(np.sqrt(np.mean(heading[sel] ** 2)))
    return out


def format_steps_table(sc: Score) -> str:
    lines = ['| step | length (m) | along error (%) | vector error (%) | 1σ floor (%) |',
             '|---:|---:|---:|---:|---:|']
    for s in sc.steps:
        lines.append(f'| {s.index + 1} | {s.length_m:.2f} | {s.along_error_pct:+.2f} | '
                     f'{s.vector_error_pct:.2f} | {s.floor_pct:.2f} |')
    return '\n'.join(lines)


def aggregate(scores: Sequence[Score]) -> dict:
    """Means over seeds of the summary numbers, plus the worst values where targets are 'every seed'."""
    keys = list(scores[0].summary().keys())
    out = {}
    for k in keys:
        vals = np.array([getattr(s, k) for s in scores], dtype=float)
        out[k] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float('nan')
        out[k + '_max'] = float(np.nanmax(vals)) if np.isfinite(vals).any() else float('nan')
    return out


# --------------------------------------------------------------------------- command line

def format_summary(sc: Score) -> str:
    """A short human-readable block: the headline numbers (and the floor when known)."""
    lines = []
    if sc.steps:
        lines.append(f'steps: {len(sc.steps)}, mean |error| {sc.mean_abs_step_error_pct:.2f} %, '
                     f'worst {sc.worst_step_error_pct:.2f} %'
                     + (f' (1σ floor {sc.floor_mean_step_pct:.2f} %)'
                        if math.isfinite(sc.floor_mean_step_pct) else ''))
    if math.isfinite(sc.return_to_start_m):
        lines.append(f'return to start: {sc.return_to_start_m * 100:.2f} cm')
    lines.append(f'end error: {sc.end_error_m * 100:.2f} cm'
                 + (f' (1σ floor {sc.floor_end_m * 100:.2f} cm)' if math.isfinite(sc.floor_end_m) else ''))
    lines.append(f'drift: lateral {sc.lateral_drift_m * 100:.2f} cm, vertical '
                 f'{sc.vertical_drift_m * 100:.2f} cm')
    if math.isfinite(sc.tilt_rms_deg):
        lines.append(f'orientation RMS after 1 s: tilt {sc.tilt_rms_deg:.2f}°, heading '
                     f'{sc.heading_rms_deg:.2f}°')
    return '\n'.join(lines)


def main(argv=None) -> int:
    """python -m imu_position.evaluation OUT.csv TRUTH.csv [--steps STEPS.csv] [--noise-density N]"""
    import argparse
    import json
    import sys
    ap = argparse.ArgumentParser(prog='python -m imu_position.evaluation',
                                 description='score an estimator output CSV against a truth CSV')
    ap.add_argument('output', help='estimator output CSV (t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary)')
    ap.add_argument('truth', help='truth CSV of the simulator (same header)')
    ap.add_argument('--steps', help='steps CSV (default: <truth stem>_steps.csv beside it)')
    ap.add_argument('--noise-density', type=float, default=None, metavar='N',
                    help='accelerometer white noise (m/s^2/√Hz) for the floor; default: the '
                         'simulator model\'s')
    ap.add_argument('--json', action='store_true', help='print the full score as JSON')
    args = ap.parse_args(argv)
    try:
        from imu_position.simulation.sensor_model import XimuSensorModel
        from imu_position.simulation.writers import read_truth_csv
        density = (args.noise_density if args.noise_density is not None
                   else XimuSensorModel().accel_noise_density_si)
        truth = read_truth_csv(args.truth, args.steps)
        sc = score(read_output_csv(args.output), truth, accel_noise_density=density)
    except (InputError, OSError) as exc:
        print(f'evaluation: error: {exc}', file=sys.stderr)
        return 2
    try:
        if args.json:
            print(json.dumps(sc.as_dict(), indent=1))
        else:
            print(format_summary(sc))
            if sc.steps:
                print(format_steps_table(sc))
        sys.stdout.flush()
    except BrokenPipeError:             # `... | head`: the reader has all it wanted
        from imu_position.errors import closed_stdout
        return closed_stdout()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
