"""BeAMS benchmarks: decoder throughput, turret simulation rate, Table II runtime.

Run: ``.venv/bin/python bench/bench_beams.py [--table2-turns N]`` (prints figures; a few seconds).
The sensor node needs ~10 revolutions/s and ~600 edges/s for 4 beacons: the figures below say how
much headroom the pure-Python paths leave.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from beams_beacons.codes import beams_code
from beams_sensor import table2
from beams_sensor.decoder import decode_batch, decode_edges
from beams_sensor.turret import (BeaconEmitter, ReceiverModel, Trajectory, TurretTiming,
                                 simulate_revolution, simulate_static_turns)

CODES = {i: beams_code(i, 5) for i in range(1, 5)}
POS = {1: (-0.062, -0.062), 2: (-0.062, 2.062), 3: (3.062, 2.062), 4: (3.062, -0.062)}


def _best(fn, repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--revolutions', type=int, default=300)
    ap.add_argument('--table2-turns', type=int, default=20000)
    args = ap.parse_args()
    timing, rx = TurretTiming(), ReceiverModel()
    rng = np.random.default_rng(0)
    beacons = [BeaconEmitter(i, *POS[i], 0.35, CODES[i], power_w_sr=0.08,
                             phase_s=rng.uniform(0, 369.6e-6), drift_ppm=rng.uniform(-30, 30))
               for i in POS]
    t = np.linspace(-1.0, 60.0, 3000)
    traj = Trajectory(t, 1.5 + 0.5 * np.cos(0.2 * t), 1.0 + 0.5 * np.sin(0.2 * t), 0.8 * t)
    n = args.revolutions
    edges: list[tuple[int, int]] = []

    def sim() -> None:
        edges.clear()
        for k in range(n):
            edges.extend(simulate_revolution(beacons, traj, k, timing=timing, receiver=rx,
                                             rng=rng, mount=(0.05, 0.0, 0.35)).edges())

    dt = _best(sim, 1)
    print(f'turret simulation (4 beacons, moving robot): {n / dt:8.0f} revolutions/s '
          f'({1e3 * dt / n:.2f} ms per revolution; real time needs 10.0/s)')
    dt = _best(lambda: decode_edges(edges, CODES))
    dets = decode_edges(edges, CODES)
    ok = sum(d.status == 'ok' for d in dets)
    print(f'decode_edges (stream decoder):               {len(edges) / dt:8.0f} edges/s '
          f'({len(edges)} edges, {len(dets)} groups, {ok} ok)')
    beacon = BeaconEmitter(3, 1.0, 0.0, 0.0, CODES[3])
    turns = np.arange(20000)
    w = math.radians(4.0)
    dt = _best(lambda: simulate_static_turns(beacon, w, 1.0, turns, timing=timing, receiver=rx,
                                             rng=rng))
    print(f'batch turret path (Table II):                {turns.size / dt:8.0f} turns/s')
    out = simulate_static_turns(beacon, w, 1.0, turns, timing=timing, receiver=rx, rng=rng)
    r, f = out.ticks()
    dt = _best(lambda: decode_batch(r, f, out.n_bursts, CODES))
    print(f'batch decoder (Table II):                    {turns.size / dt:8.0f} groups/s '
          f'({int(np.sum(out.n_bursts)) * 2 / dt:.0f} edges/s)')
    t0 = time.perf_counter()
    table2.run(args.table2_turns, 100)
    print(f'beams-table2 --turns {args.table2_turns} (4 codes x 100 windows): '
          f'{time.perf_counter() - t0:.1f} s')


if __name__ == '__main__':
    main()
