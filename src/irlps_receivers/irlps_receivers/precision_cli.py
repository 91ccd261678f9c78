"""``irlps-precision``: one-sigma DPOA precision for a given SNR_eff (eq. 14 Monte Carlo, eq. 16).

    irlps-precision --snr-db 65 --delta-k 0.001 --snr-pll-db 40 [--json]
    irlps-precision --sweep --plot fig8.png        # curves vs phase for 45, 55, 65 dB (Fig. 8a)

The precision reported is eq. (16) (RMS error about the true DPOA, the gain-mismatch bias
included), taken at its worst over the true DPOAs of the paper's analysis (0..80 deg) unless
``--phase-deg`` fixes one; in degrees (``phase_std_deg``) and metres of range difference
(``range_std_m``, via c / (2 pi f0)), next to the small-noise analytic value
sqrt(1/SNR_eff + 1/SNR_PLL,loop + bias^2) at the same phase. Gain mismatch and offsets default to
the hardware file's values; without ``--snr-pll-db`` the reference is noiseless. ``--snr-pll-db``
is the loop SNR (literal model) unless the hardware key ``pll_input_bandwidth_hz`` (or
``--pll-input-bandwidth-hz``) is set: then it is the SNR at the PLL input over that bandwidth and
the loop sees SNR_PLL + 10 log10(B_in / min(B_L, BW_N)).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Callable

import numpy as np

from interfaces_py.errors import ConfigError
from interfaces_py.progress import add_progress_arguments, progress

from . import dpoa
from .coverage import PAPER_PHASE_RANGE_DEG
from .hardware import default_hardware, load_hardware

SWEEP_SNR_DB = (45.0, 55.0, 65.0)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='irlps-precision', description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--snr-db', type=float, help='effective SNR SNR_eff [dB] (eq. 9)')
    p.add_argument('--delta-k', type=float, help='I/Q gain mismatch Delta K (0.001 = 0.1 %%); '
                   'default: the hardware file')
    p.add_argument('--snr-pll-db', type=float, help='PLL SNR [dB]; phase noise variance '
                   '1/SNR_PLL,loop (default: noiseless reference)')
    p.add_argument('--pll-input-bandwidth-hz', type=float, help='read --snr-pll-db as the SNR '
                   'at the PLL input over this bandwidth [Hz] (default: the hardware file\'s '
                   'pll_input_bandwidth_hz; null there = --snr-pll-db is the loop SNR)')
    p.add_argument('--offset-i-deg', type=float, help='phase offset phi_4^I [deg] (default: file)')
    p.add_argument('--offset-q-deg', type=float, help='phase offset phi_4^Q [deg] (default: file)')
    p.add_argument('--uncalibrated', action='store_true',
                   help='do not remove the common phase offset (calibration)')
    p.add_argument('--phase-deg', type=float, help='one true DPOA [deg] instead of the worst '
                   'case over 0..80 deg')
    p.add_argument('--samples', type=int, default=20000, help='Monte Carlo draws per phase '
                   '(NSIM of eq. 16, default 20000)')
    p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    p.add_argument('--hardware', help='hardware YAML (default: config/irlps_hardware.yaml)')
    p.add_argument('--sweep', action='store_true', help='precision vs phase for 45, 55, 65 dB '
                   '(or the --snr-db value)')
    p.add_argument('--plot', metavar='FILE.png', help='with --sweep: draw the curves (Fig. 8a)')
    p.add_argument('--json', action='store_true', help='print JSON')
    add_progress_arguments(p)
    return p


def _errors(args, hw) -> dpoa.EstimatorErrors:
    base = dpoa.EstimatorErrors.from_hardware(hw)
    return dpoa.EstimatorErrors(
        delta_k=base.delta_k if args.delta_k is None else args.delta_k,
        offset_i_rad=base.offset_i_rad if args.offset_i_deg is None
        else math.radians(args.offset_i_deg),
        offset_q_rad=base.offset_q_rad if args.offset_q_deg is None
        else math.radians(args.offset_q_deg),
        calibrated=base.calibrated and not args.uncalibrated)


def _check(args) -> None:
    if args.snr_db is None and not args.sweep:
        raise ConfigError('--snr-db is required (or use --sweep)')
    if args.samples < 2:
        raise ConfigError(f'--samples: must be >= 2, got {args.samples}')
    if args.delta_k is not None and not -0.5 < args.delta_k < 0.5:
        raise ConfigError(f'--delta-k: must be in (-0.5, 0.5), got {args.delta_k}')
    if args.plot and not args.sweep:
        raise ConfigError('--plot needs --sweep')
    for name in ('snr_db', 'snr_pll_db', 'phase_deg', 'offset_i_deg', 'offset_q_deg', 'delta_k',
                 'pll_input_bandwidth_hz'):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise ConfigError(f'--{name.replace("_", "-")}: must be finite, got {v}')


def point(snr_db: float, errors: dpoa.EstimatorErrors, f0_hz: float, *,
          snr_pll_db: float | None, phase_deg: float | None, samples: int, seed: int,
          snr_pll_input_db: float | None = None) -> dict:
    """The precision at one SNR_eff (worst over 0..80 deg unless ``phase_deg``);
    ``snr_pll_db`` is the loop SNR, ``snr_pll_input_db`` the value it came from (reported)."""
    phases_deg = np.array([phase_deg]) if phase_deg is not None \
        else np.arange(PAPER_PHASE_RANGE_DEG[0], PAPER_PHASE_RANGE_DEG[1] + 1e-9, 5.0)
    prec = dpoa.precision(np.radians(phases_deg), snr_db, errors, snr_pll_db=snr_pll_db,
                          n_samples=samples, rng=np.random.default_rng(seed))
    worst = int(np.argmax(prec.rms_rad))
    rms = float(prec.rms_rad[worst])
    analytic = dpoa.analytic_rms_rad(prec.phase_rad[worst], snr_db, errors, snr_pll_db)
    return {
        'snr_db': snr_db,
        'delta_k': errors.delta_k,
        'snr_pll_db': snr_pll_db,
        'snr_pll_input_db': snr_pll_input_db,
        'phase_offsets_deg': [math.degrees(errors.offset_i_rad),
                              math.degrees(errors.offset_q_rad)],
        'calibrated': errors.calibrated,
        'phase_std_deg': math.degrees(rms),
        'range_std_m': float(dpoa.phase_to_range(rms, f0_hz)),
        'at_phase_deg': float(phases_deg[worst]),
        'noise_std_deg': math.degrees(float(prec.std_rad[worst])),
        'bias_deg': math.degrees(float(prec.bias_rad[worst])),
        'analytic_phase_std_deg': math.degrees(float(analytic)),
        'analytic_range_std_m': float(dpoa.phase_to_range(float(analytic), f0_hz)),
        'phases_deg': phases_deg.tolist(),
        'phase_std_deg_by_phase': np.degrees(prec.rms_rad).tolist(),
        'samples': samples,
        'seed': seed,
    }


def sweep(snrs, errors, f0_hz: float, *, snr_pll_db, samples: int, seed: int,
          step: Callable[[int], None] | None = None) -> list[dict]:
    """Precision curves vs true DPOA (0..80 deg, 2 deg steps) for each SNR_eff (Fig. 8a);
    ``step(1)`` after each curve (progress bars)."""
    phases_deg = np.arange(PAPER_PHASE_RANGE_DEG[0], PAPER_PHASE_RANGE_DEG[1] + 1e-9, 2.0)
    out = []
    rng = np.random.default_rng(seed)
    for snr in snrs:
        prec = dpoa.precision(np.radians(phases_deg), snr, errors, snr_pll_db=snr_pll_db,
                              n_samples=samples, rng=rng)
        out.append({'snr_db': float(snr), 'phase_deg': phases_deg.tolist(),
                    'phase_std_deg': np.degrees(prec.rms_rad).tolist(),
                    'range_std_m': dpoa.phase_to_range(prec.rms_rad, f0_hz).tolist()})
        if step is not None:
            step(1)
    return out


def _pll_text(given_db: float | None, loop_db: float | None) -> str:
    if given_db is None:
        return 'none'
    if loop_db == given_db:
        return f'{given_db:g} dB'
    return f'{given_db:g} dB at the input = {loop_db:.2f} dB in the loop'


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        _check(args)
        hw = load_hardware(args.hardware) if args.hardware else default_hardware()
        if args.pll_input_bandwidth_hz is not None:
            try:
                hw = hw.replace(pll_input_bandwidth_hz=args.pll_input_bandwidth_hz)
            except ConfigError as exc:
                raise ConfigError(str(exc).replace('HardwareParams: pll_input_bandwidth_hz',
                                                   '--pll-input-bandwidth-hz')) from None
        errors = _errors(args, hw)
        f0 = hw.modulation_frequency_hz
        loop_db = hw.pll_loop_snr_db(args.snr_pll_db)
        if args.sweep:
            snrs = (args.snr_db,) if args.snr_db is not None else SWEEP_SNR_DB
            with progress(len(snrs), 'irlps-precision --sweep', args.progress,
                          'curve') as step:
                curves = sweep(snrs, errors, f0, snr_pll_db=loop_db,
                               samples=args.samples, seed=args.seed, step=step)
            if args.plot:
                from .plotting import plot_precision
                pll = _pll_text(args.snr_pll_db, loop_db)
                plot_precision(args.plot, curves,
                               f'eq. (14) Monte Carlo, {args.samples} draws/point: '
                               f'dK = {errors.delta_k:g}, SNR_PLL = {pll}')
            if args.json:
                print(json.dumps({'delta_k': errors.delta_k, 'snr_pll_db': loop_db,
                                  'snr_pll_input_db': args.snr_pll_db if loop_db !=
                                  args.snr_pll_db else None,
                                  'curves': curves, 'plot': args.plot}))
            else:
                for c in curves:
                    worst = int(np.argmax(c['phase_std_deg']))
                    print(f'SNR_eff {c["snr_db"]:5.1f} dB: worst {c["phase_std_deg"][worst]:.4f}'
                          f' deg = {c["range_std_m"][worst] * 100:.2f} cm at '
                          f'{c["phase_deg"][worst]:g} deg')
                if args.plot:
                    print(f'plot written to {args.plot}')
            return 0
        res = point(args.snr_db, errors, f0, snr_pll_db=loop_db,
                    phase_deg=args.phase_deg, samples=args.samples, seed=args.seed,
                    snr_pll_input_db=args.snr_pll_db if loop_db != args.snr_pll_db else None)
    except (ConfigError, ValueError, OSError) as exc:
        print(f'irlps-precision: error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    else:
        where = f'at {res["at_phase_deg"]:g} deg' if args.phase_deg is not None \
            else f'worst over 0..80 deg, at {res["at_phase_deg"]:g} deg'
        print(f'SNR_eff {res["snr_db"]:g} dB, dK {errors.delta_k:g}, SNR_PLL '
              f'{_pll_text(args.snr_pll_db, loop_db)}: '
              f'phase precision {res["phase_std_deg"]:.4f} deg = {res["range_std_m"] * 100:.3f} cm '
              f'({where}; noise {res["noise_std_deg"]:.4f} deg, bias {res["bias_deg"]:+.4f} deg); '
              f'analytic {res["analytic_phase_std_deg"]:.4f} deg = '
              f'{res["analytic_range_std_m"] * 100:.3f} cm')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
