"""TDOA precision with the main receiver chosen as the best signal or fixed at the centre (RP5).

Martín-Gorostiza et al. select the main RP dynamically ("best-signal selection", Section II-A) but
use the centre RP5 as main in all of Section VII. This script evaluates both rules
(``ReceiverCell(main_receiver=None | 4)``) over a square cell of five ceiling receivers (four
corners + centre, 3 m ceiling, emitter at 0.5 m; default: the system's 3 m cell, hardware file
values) on a grid of the cell:

- where a TDOA fix exists (the localization's solver needs 3 pairs: CI >= 4): Monte Carlo of
  ``--draws`` noisy DPOA batches (eq. 14, the node's ``draw_dpoa``, the PLL noise shared by the
  batch) solved by the localization's TDOA Gauss-Newton with the batch covariance; RMS of the
  2-D position error;
- where the batch determines the position (2 pairs suffice with the height known: what the EKF
  fuses): the CRLB of that geometry and covariance (sqrt of the trace).

Prints the area with a fix, the RMS over all draws and points, the median and 90th percentile of
the per-point RMS and of the CRLB, and where the centre is not the best signal, the same figures
there only. No timing.

Run: ``.venv/bin/python bench/irlps_main_receiver.py [--cell-side-m L] [--lens-radius-mm R]
[--noise-folding-factor F] [--noise-bandwidth-hz B] [--grid-m G] [--draws N] [--seed S]``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from irlps_receivers.cell import ReceiverCell, square_cell
from irlps_receivers.hardware import default_hardware
from localization import tdoa

EMITTER_Z = 0.5
CENTRE = (1.5, 1.0)


def evaluate(cell: ReceiverCell, points: np.ndarray, draws: int,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: (Monte Carlo RMS error [m] (NaN below 3 pairs), CRLB sqrt-trace [m] (NaN below
    2 pairs), main index)."""
    state = cell.evaluate(points)
    rms = np.full(len(points), np.nan)
    bound = np.full(len(points), np.nan)
    for m in range(len(points)):
        idx, cov = state.pair_covariance(m)
        if idx.size < 2:
            continue
        ref = int(state.main_index[m])
        sub = np.append(idx, ref)
        rec = cell.receivers[sub]
        q = np.zeros((sub.size, sub.size))
        q[:idx.size, :idx.size] = cov
        bound[m] = float(np.sqrt(np.trace(tdoa.crlb(rec, idx.size, points[m, :2], EMITTER_Z,
                                                    q))))
        if idx.size < 3:
            continue
        one = type(state)(**{k: (v[m:m + 1] if isinstance(v, np.ndarray) else v)
                             for k, v in state.__dict__.items()})
        err2 = []
        for _ in range(draws):
            est = cell.draw_dpoa(one, rng)[0] * cell.hw.metres_per_radian
            d = np.append(est[idx], 0.0)
            xy, _ = tdoa.solve(rec, idx.size, d, EMITTER_Z, x0=points[m, :2], cov=q)
            err2.append(float(np.sum((xy - points[m, :2]) ** 2)))
        rms[m] = float(np.sqrt(np.mean(err2)))
    return rms, bound, state.main_index


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--cell-side-m', type=float, default=3.0)
    ap.add_argument('--lens-radius-mm', type=float)
    ap.add_argument('--noise-folding-factor', type=float)
    ap.add_argument('--noise-bandwidth-hz', type=float)
    ap.add_argument('--grid-m', type=float, default=0.1)
    ap.add_argument('--draws', type=int, default=200)
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args(argv)
    hw = default_hardware()
    changes = {k: getattr(args, k) for k in ('lens_radius_mm', 'noise_folding_factor',
                                             'noise_bandwidth_hz') if getattr(args, k) is not None}
    hw = hw.replace(**changes)
    side = args.cell_side_m
    receivers = square_cell(CENTRE, side, 3.0)
    g = args.grid_m
    xs = np.arange(CENTRE[0] - side / 2 + g / 2, CENTRE[0] + side / 2, g)
    ys = np.arange(CENTRE[1] - side / 2 + g / 2, CENTRE[1] + side / 2, g)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, EMITTER_Z)])
    res = {}
    for name, main in (('best signal', None), ('centre RP5', 4)):
        rng = np.random.default_rng(args.seed)
        res[name] = evaluate(ReceiverCell(hw, receivers, main_receiver=main), points,
                             args.draws, rng)
    differs = res['best signal'][2] != res['centre RP5'][2]
    label = f' {changes}' if changes else ''
    print(f'{side:g} m cell{label}, grid {g:g} m ({len(points)} points), {args.draws} '
          f'draws per point, seed {args.seed}; the main receivers differ at '
          f'{np.mean(differs):.0%} of the cell')
    print('| main receiver | where | TDOA fix (CI >= 4) | RMS error, all draws (cm) | per-point '
          'RMS median / p90 (cm) | determined (>= 2 pairs) | CRLB median / p90 (cm) |')
    print('|---|---|---|---|---|---|---|')
    for where, sel in (('cell', np.ones(len(points), bool)), ('where they differ', differs)):
        for name, (rms, bound, _) in res.items():
            fix, det = sel & np.isfinite(rms), sel & np.isfinite(bound)
            if not det.any():
                continue
            r, b = rms[fix] * 100, bound[det] * 100
            mc = (f'{np.sqrt(np.mean(r ** 2)):.3f} | {np.median(r):.3f} / '
                  f'{np.percentile(r, 90):.3f}') if fix.any() else '- | -'
            print(f'| {name} | {where} | {fix.sum() * g * g:.2f} m² | {mc} | '
                  f'{det.sum() * g * g:.2f} m² | {np.median(b):.3f} / '
                  f'{np.percentile(b, 90):.3f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
