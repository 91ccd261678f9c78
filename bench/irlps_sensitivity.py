"""Sensitivity of the Table I 3 m cell's coverage to the three numbers the IR-LPS paper leaves open.

Martín-Gorostiza et al. (IEEE TIM 2010) give neither the lens radius R_l (eq. 2), nor the noise
folding factor K_N3 / (K01 K02 K03) nor the noise bandwidth BW_N of eq. (10) as numbers. This script
maps the Table I cell (3 m side, 3 m ceiling, emitter at 0.5 m, SNR_eff_TH 65 dB, 1 cm grid) with
``irlps-coverage``'s own function for every combination of

- R_l: 25, 30 (our default), 35, 40, 60 mm (60: the FOV* reaches the detector's own +-60 deg);
- folding factor: sqrt(2) (both sides of each mixing product, our default), 1 (one side);
- BW_N: 100 Hz (the conclusion's "100 Hz", two-sided), 50.3 Hz ((pi/2) x 32 Hz, our default),
  32 Hz (the F4 3 dB cutoff taken as the noise bandwidth);

and prints the area of each CI and the share of the cell under CI >= 4 as a markdown table (the
paper shows "CI 5 at several points, CI 4 elsewhere", Figs. 14a/15a). No timing.

Run: ``.venv/bin/python bench/irlps_sensitivity.py [--grid-m G]`` (~2 s).
"""

from __future__ import annotations

import argparse
import math
import sys
from types import SimpleNamespace

from irlps_receivers import coverage_cli

LENS_RADII_MM = (25.0, 30.0, 35.0, 40.0, 60.0)
FOLDING = ((math.sqrt(2.0), '√2'), (1.0, '1'))
BANDWIDTHS_HZ = ((100.0, '100'), (0.5 * math.pi * 32.0, '50.3'), (32.0, '32'))


def cell(grid_m: float, lens_radius_mm: float, folding: float, bw_hz: float) -> dict:
    """``irlps-coverage`` of the Table I cell with these three keys changed."""
    parser = coverage_cli._parser()
    args = parser.parse_args(['--grid-m', str(grid_m), '--lens-radius-mm', str(lens_radius_mm),
                              '--noise-folding-factor', repr(folding),
                              '--noise-bandwidth-hz', repr(bw_hz)])
    return coverage_cli.run(args)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--grid-m', type=float, default=0.01, help='subcell size [m] (default 0.01)')
    args = ap.parse_args(argv)
    print('| R_l (mm) | FOV* (±°) | K_N3 folding | BW_N (Hz) | CI ≤ 2 (m²) | CI 3 | CI 4 | CI 5 '
          '| CI ≥ 4 share of the 9 m² cell |')
    print('|---|---|---|---|---|---|---|---|---|')
    for r in LENS_RADII_MM:
        for fold, fold_name in FOLDING:
            for bw, bw_name in BANDWIDTHS_HZ:
                out = cell(args.grid_m, r, fold, bw)
                a = {int(k): v for k, v in out['area_by_ci_m2'].items()}
                total = sum(a.values())
                low = sum(v for k, v in a.items() if k <= 2)
                share = (a.get(4, 0.0) + a.get(5, 0.0)) / total
                mark = ' **most**' if share > 0.5 else ''
                print(f'| {r:g} | {out["fov_half_angle_deg"]:.1f} | {fold_name} | {bw_name} | '
                      f'{low:.2f} | {a.get(3, 0.0):.2f} | {a.get(4, 0.0):.2f} | '
                      f'{a.get(5, 0.0):.2f} | {100 * share:.0f} %{mark} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
