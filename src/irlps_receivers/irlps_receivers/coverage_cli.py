"""``irlps-coverage``: the coverage map of one basic locating cell (Section VI, eq. 17-22).

    irlps-coverage --json                                   # Table I cell: 3 m, 65 dB, 1 cm grid
    irlps-coverage --cell-side-m 2.5 --area-mm2 9 --plot fig12b.png
    irlps-coverage --cell-side-m 2.5 --lens-focal-mm 30 --lens-detector-mm 20 --json

Five receivers (four corners and the centre) on the ceiling of a square cell; the emitter on the
robot at ``--emitter-height-m``. The map covers the cell (the basic positioning region); JSON gives
``area_by_ci_m2`` (CI value -> m^2) and ``grid_m`` among others.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from interfaces_py.errors import ConfigError

from .cell import square_cell
from .coverage import coverage_map, snr_threshold_for_precision
from .hardware import default_hardware, load_hardware
from .radiometry import lens_arrangement


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='irlps-coverage', description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    th = p.add_mutually_exclusive_group()
    th.add_argument('--threshold-db', type=float, help='SNR_eff threshold [dB] (default: '
                    'hardware file, 65)')
    th.add_argument('--precision-m', type=float, help='wanted one-sigma range-difference '
                    'precision [m]; the threshold follows from eq. (14)/(16)')
    p.add_argument('--cell-side-m', type=float, default=3.0, help='separation of the corner '
                   'receivers [m] (default 3, Table I)')
    p.add_argument('--ceiling-m', type=float, default=3.0, help='receiver height [m] (default 3)')
    p.add_argument('--emitter-height-m', type=float, default=0.5,
                   help='emitter height on the robot [m] (default 0.5)')
    p.add_argument('--center-m', type=float, nargs=2, default=(0.0, 0.0), metavar=('X', 'Y'),
                   help='cell centre [m] (default 0 0)')
    p.add_argument('--area-mm2', type=float, help='detector sensitive area A_s [mm^2]')
    p.add_argument('--capacitance-pf', type=float, help='detector junction capacitance C_D [pF]')
    p.add_argument('--lens-focal-mm', type=float, help="lens focal distance f' [mm]")
    p.add_argument('--lens-detector-mm', type=float, help="lens-to-detector distance s' [mm]")
    p.add_argument('--lens-radius-mm', type=float, help='lens radius R_l [mm]')
    p.add_argument('--no-lens', action='store_true', help='bare detector (A_s, its own FOV)')
    p.add_argument('--noise-folding-factor', type=float, help='K_N3 / (K01 K02 K03) of eq. (10), '
                   'in [1, 2] (default: hardware file, sqrt 2)')
    p.add_argument('--noise-bandwidth-hz', type=float, help='BW_N of eq. (10) [Hz] (default: '
                   'hardware file, (pi/2) x F4 cutoff = 50.3 Hz)')
    p.add_argument('--grid-m', type=float, default=0.01, help='subcell size [m] (default 0.01)')
    p.add_argument('--margin-m', type=float, default=0.0,
                   help='extend the mapped region beyond the cell by this much [m]')
    p.add_argument('--wall-margin-m', type=float, default=0.0,
                   help='exclude a band this wide along the region border (walls; paper: 0.7)')
    p.add_argument('--hardware', help='hardware YAML (default: config/irlps_hardware.yaml)')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--plot', metavar='FILE.png', help='draw the map with the receivers')
    return p


def run(args) -> dict:
    hw = load_hardware(args.hardware) if args.hardware else default_hardware()
    changes = {}
    for arg, key in (('area_mm2', 'detector_area_mm2'),
                     ('capacitance_pf', 'detector_capacitance_pf'),
                     ('lens_focal_mm', 'lens_focal_length_mm'),
                     ('lens_detector_mm', 'lens_detector_distance_mm'),
                     ('lens_radius_mm', 'lens_radius_mm'),
                     ('noise_folding_factor', 'noise_folding_factor'),
                     ('noise_bandwidth_hz', 'noise_bandwidth_hz')):
        v = getattr(args, arg)
        if v is not None:
            changes[key] = v
    if args.no_lens:
        changes['lens_enabled'] = False
    if changes:
        try:
            hw = hw.replace(**changes)
        except ConfigError as exc:
            raise ConfigError(str(exc).replace('HardwareParams: ', '')) from None
    for name in ('cell_side_m', 'grid_m', 'ceiling_m'):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f'--{name.replace("_", "-")}: must be > 0, got {v}')
    if not args.emitter_height_m < args.ceiling_m:
        raise ConfigError(f'--emitter-height-m: {args.emitter_height_m} must be below '
                          f'--ceiling-m {args.ceiling_m}')
    if not args.margin_m >= 0 or not args.wall_margin_m >= 0:
        raise ConfigError('--margin-m and --wall-margin-m must be >= 0')
    threshold_db = args.threshold_db
    if args.precision_m is not None:
        threshold_db = snr_threshold_for_precision(hw, args.precision_m)
    receivers = square_cell(args.center_m, args.cell_side_m, args.ceiling_m)
    cx, cy = args.center_m
    h = 0.5 * args.cell_side_m + args.margin_m
    t0 = time.perf_counter()
    cmap_ = coverage_map(hw, receivers, emitter_height_m=args.emitter_height_m,
                         grid_m=args.grid_m, region=(cx - h, cx + h, cy - h, cy + h),
                         threshold_db=threshold_db, wall_margin_m=args.wall_margin_m)
    elapsed = time.perf_counter() - t0
    optics = lens_arrangement(hw)
    areas = cmap_.area_by_ci_m2()
    result = {
        'area_by_ci_m2': {str(k): round(a, 6) for k, a in areas.items()},
        'grid_m': args.grid_m,
        'cell_side_m': args.cell_side_m,
        'ceiling_m': args.ceiling_m,
        'emitter_height_m': args.emitter_height_m,
        'region_m': [cx - h, cx + h, cy - h, cy + h],
        'threshold_db': cmap_.threshold.snr_db,
        'threshold_photocurrent_a': cmap_.threshold.photocurrent_a,
        'effective_area_mm2': optics.area_m2 * 1e6,
        'fov_half_angle_deg': math.degrees(optics.fov_half_angle_rad),
        'detector_area_mm2': hw.detector_area_mm2,
        'detector_capacitance_pf': hw.detector_capacitance_pf,
        'lens': ({'focal_mm': hw.lens_focal_length_mm, 'detector_mm': hw.lens_detector_distance_mm,
                  'radius_mm': hw.lens_radius_mm} if hw.lens_enabled else None),
        'noise_folding_factor': hw.noise_folding_factor,
        'noise_bandwidth_hz': hw.effective_noise_bandwidth_hz,
        'area_ci_at_least_m2': {str(k): cmap_.area_at_least_m2(k)
                                for k in range(1, receivers.shape[0] + 1)},
        'main_area_m2': {f'RP{k + 1}': a for k, a in cmap_.main_area_m2().items()},
        'excluded_area_m2': cmap_.excluded_area_m2(),
        'receivers_m': receivers.tolist(),
        'grid_shape': list(cmap_.shape),
        'elapsed_s': elapsed,
        'plot': args.plot,
    }
    if args.plot:
        from .plotting import plot_coverage
        lens = (f"f'={hw.lens_focal_length_mm:g} s'={hw.lens_detector_distance_mm:g} mm"
                if hw.lens_enabled else 'no lens')
        plot_coverage(args.plot, cmap_,
                      f'{args.cell_side_m:g} m cell, SNR_TH {cmap_.threshold.snr_db:.1f} dB, '
                      f'A_s {hw.detector_area_mm2:g} mm², {lens}, grid {args.grid_m:g} m')
    return result


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        result = run(args)
    except (ConfigError, ValueError, OSError) as exc:
        print(f'irlps-coverage: error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        print(f'{result["cell_side_m"]:g} m cell, threshold {result["threshold_db"]:.2f} dB '
              f'(I_0_TH = {result["threshold_photocurrent_a"] * 1e9:.1f} nA rms), '
              f'A_s* {result["effective_area_mm2"]:.1f} mm², '
              f'FOV* +-{result["fov_half_angle_deg"]:.1f} deg, grid {result["grid_m"]:g} m '
              f'({result["elapsed_s"] * 1e3:.0f} ms)')
        for k, a in result['area_by_ci_m2'].items():
            print(f'  CI {k}: {a:7.3f} m²')
        if args.plot:
            print(f'plot written to {args.plot}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
