#!/usr/bin/env python3
"""Orientation only: the live estimator against the peers, per scenario, over more seeds.

    .venv/bin/python benchmarks/orientation_check.py                         # named scenarios, seeds 0-2
    .venv/bin/python benchmarks/orientation_check.py --scenarios rotation_sweep,square_2d --seeds 8
    .venv/bin/python benchmarks/orientation_check.py --turning 6             # random gantry paths with turns
    .venv/bin/python benchmarks/orientation_check.py --params '{"accel_bias_estimation": false}'
    .venv/bin/python benchmarks/orientation_check.py --scenarios rotation_sweep --seeds 16 --paired

Tilt and heading RMS after the first second (imu_position.evaluation), mean over seeds, for
`run_batch(mode='live')` with the given parameters and for the peers of issue 3 (imufusion,
ahrs Madgwick, Mahony, EKF; benchmarks/peers.py). `--turning N` adds N random trajectories that
docs/accuracy.md does not have: a gantry at a random mounting (roll, pitch within ±25°) doing 3-5
moves of 5-30 cm, each followed by a yaw turn of 30-180° either way at 30-120 °/s; with
`--compare` the row also shows the live estimator with accel_bias_estimation false.
`--paired` adds, per named scenario, the mean over seeds of (live - peer) for each peer with its
standard error and how many seeds the live estimator won: whether a gap is larger than the
seed-to-seed noise.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'benchmarks'))

from imu_position.fusion.batch import run_batch  # noqa: E402
from imu_position.evaluation import orientation_errors  # noqa: E402
from imu_position.simulation import SCENARIOS, simulate  # noqa: E402
from imu_position.simulation.trajectory import (Segment, build_trajectory, hold,  # noqa: E402
                                                mount_orientation, turn)

import peers as peer_mod  # noqa: E402

PEERS = ('imufusion', 'ahrs Madgwick', 'ahrs Mahony', 'ahrs EKF')


def rms_after(q, truth, skip_s=1.0):
    tilt, heading = orientation_errors(np.asarray(q), truth.orientation)
    sel = truth.t >= truth.t[0] + skip_s
    return float(np.sqrt(np.mean(tilt[sel] ** 2))), float(np.sqrt(np.mean(heading[sel] ** 2)))


def turning_gantry(k: int, rate_hz: float = 512.0):
    rng = np.random.default_rng(500 + k)
    roll, pitch = rng.uniform(-25, 25, 2)
    segs = [hold(1.5)]
    heading = 0.0
    for _ in range(int(rng.integers(3, 6))):
        dist = float(rng.uniform(0.05, 0.3))
        u = np.array([math.cos(heading), math.sin(heading), 0.0])
        segs.append(Segment(displacement=tuple(dist * u), speed=float(rng.uniform(0.05, 0.25)),
                            accel=float(rng.uniform(0.5, 1.5))))
        segs.append(hold(float(rng.uniform(0.5, 1.5))))
        angle = float(rng.choice([-1, 1]) * rng.uniform(30, 180))
        segs.append(turn((0, 0, 1), angle, rate_dps=float(rng.uniform(30, 120)), accel_dps2=240.0,
                         is_step=False))
        segs.append(hold(float(rng.uniform(0.5, 1.5))))
        heading += math.radians(angle)
    segs.append(hold(1.0))
    return build_trajectory(segs, rate_hz, mount_orientation(roll, pitch, 0.0),
                            name=f'turning_gantry_{k}')


def evaluate(sims, params, compare, paired=None):
    """Mean (tilt, heading) RMS over sims for live, live without levelling, and each peer.
    With `paired` a list, the per-seed values are appended to it as (live, {peer: values})."""
    live, old, peer = [], [], {p: [] for p in PEERS}
    for sim in sims:
        live.append(rms_after(run_batch(sim.log, params).orientation, sim.truth))
        if compare:
            old.append(rms_after(run_batch(sim.log, dict(params, accel_bias_estimation=False))
                                 .orientation, sim.truth))
        for p in PEERS:
            peer[p].append(rms_after(peer_mod.PEERS[p](sim.log), sim.truth))
    if paired is not None:
        paired.append((np.array(live), {p: np.array(v) for p, v in peer.items()}))
    return np.mean(live, axis=0), (np.mean(old, axis=0) if old else None), {
        p: np.mean(v, axis=0) for p, v in peer.items()}


def row(name, live, old, peer):
    bt = min(PEERS, key=lambda p: peer[p][0])
    bh = min(PEERS, key=lambda p: peer[p][1])
    was = (lambda i: f' (was {old[i]:.3f})') if old is not None else (lambda i: '')
    return (f'| {name} | {live[0]:.3f}{was(0)} | {peer[bt][0]:.3f} ({bt}) | '
            f'{live[1]:.3f}{was(1)} | {peer[bh][1]:.3f} ({bh}) |')


def paired_lines(name, live, peer) -> list:
    """(live - peer) per seed: mean, standard error and seeds won, for tilt and heading."""
    out = []
    for k, what in ((0, 'tilt'), (1, 'heading')):
        for p in PEERS:
            d = live[:, k] - peer[p][:, k]
            se = d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else math.nan
            out.append(f'  {name} {what}: live - {p} = {d.mean():+.4f} ± {se:.4f}° (1 s.e.), '
                       f'live lower on {int((d < 0).sum())} of {len(d)} seeds')
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenarios', default=','.join(SCENARIOS),
                    help='comma-separated named scenarios ("" for none)')
    ap.add_argument('--seeds', type=int, default=3, help='seeds 0..N-1 per named scenario')
    ap.add_argument('--turning', type=int, default=0, metavar='N',
                    help='also N random turning gantry paths (one seed each)')
    ap.add_argument('--params', default='{}', help='live parameters (JSON)')
    ap.add_argument('--paired', action='store_true',
                    help='also print paired live - peer differences with standard errors')
    ap.add_argument('--compare', action='store_true',
                    help='also show the live estimator with accel_bias_estimation false')
    args = ap.parse_args(argv)
    params = json.loads(args.params)
    print('| scenario | live tilt ° | best peer tilt ° | live heading ° | best peer heading ° |')
    print('|---|---:|---:|---:|---:|')
    for name in filter(None, args.scenarios.split(',')):
        sims = [simulate(name, seed=s) for s in range(args.seeds)]
        per_seed = [] if args.paired else None
        print(row(f'{name} (seeds 0-{args.seeds - 1})',
                  *evaluate(sims, params, args.compare, per_seed)), flush=True)
        if per_seed:
            print('\n'.join(paired_lines(name, *per_seed[0])), flush=True)
    for k in range(args.turning):
        traj = turning_gantry(k)
        sim = simulate(traj, seed=k)
        print(row(f'{traj.name} ({traj.t[-1]:.0f} s)', *evaluate([sim], params, args.compare)),
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
