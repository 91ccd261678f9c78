"""Value domains of the inputs, beyond what the codecs check (layout, datatypes, integral ticks).

A field can be well typed and finite and still be no physical value: a position of 1e300 m
overflows the first square taken of it, a bit period of 1e-320 s makes every phase infinite. These
checks are the ones every node applies to the same data, defined once (DESIGN: input checks exist
once). Pure numpy, no ROS.
"""

from __future__ import annotations

import numpy as np

# |x|, |y|, |z| of any position [m] (map, odom, receivers, beacons). An indoor robot's frames span
# metres; 1000 km is far beyond any of them and far below where squares overflow (1e154).
MAX_COORDINATE_M = 1e6
# Largest variance accepted in an input covariance [m², rad²]: above it an entry says "unknown"
# (robot_localization's 1e6 convention), and sums of products of such entries in the filter stay
# far from overflowing.
MAX_VARIANCE = 1e6
# Smallest: no instrument here is better than 1 µm / 1 µrad (BeAMS bearings ~1e-7 rad², IR-LPS
# ranges ~1e-5 m²), and weights 1/σ² of a subnormal variance overflow the normal equations.
MIN_VARIANCE = 1e-12
# BEACONS record domain (see layouts.BEACONS): the PIC's code bit lasts µs, its intensity is mW/sr
# to W/sr; the bounds only exclude what is no beacon at all (and would overflow the phase model).
MAX_CODE_BITS = 32
BIT_PERIOD_RANGE_S = (1e-9, 1.0)
POWER_RANGE_W_SR = (1e-12, 1e6)
MAX_DRIFT_PPM = 1e5
MAX_BEACON_ID = 2 ** 31 - 1     # bearings carry the id as INT32: a larger one could never match


def coordinates_ok(*columns) -> np.ndarray:
    """Element-wise: every given coordinate is finite and within ±MAX_COORDINATE_M."""
    ok = None
    for c in columns:
        a = np.asarray(c, dtype=float)
        with np.errstate(invalid='ignore'):
            good = np.isfinite(a) & (np.abs(a) <= MAX_COORDINATE_M)
        ok = good if ok is None else ok & good
    return ok


def beacon_record_problems(recs: np.ndarray) -> list[str | None]:
    """Per BEACONS record: None when it describes a possible beacon, else what is wrong with it
    (finite values, id, code that fits its length and emits, bit period, power, phase within the
    code period, position, clock drift)."""
    out: list[str | None] = []
    for r in recs:
        vals = {k: float(r[k]) for k in ('x', 'y', 'z', 'bit_period', 'power', 'phase',
                                          'drift_ppm')}
        n_bits, bits = int(r['code_length']), int(r['code_bits'])
        lo_tb, hi_tb = BIT_PERIOD_RANGE_S
        lo_p, hi_p = POWER_RANGE_W_SR
        if not all(np.isfinite(v) for v in vals.values()):
            problem = 'NaN/Inf value'
        elif int(r['beacon_id']) > MAX_BEACON_ID:
            problem = f'beacon id {int(r["beacon_id"])} > 2^31-1'
        elif not coordinates_ok(vals['x'], vals['y'], vals['z']):
            problem = f'position beyond ±{MAX_COORDINATE_M:g} m'
        elif not 1 <= n_bits <= MAX_CODE_BITS or bits >= 1 << n_bits:
            problem = f'code of {n_bits} bits (1..{MAX_CODE_BITS}) holding {bits}'
        elif bits == 0:
            problem = 'code without a 1: the beacon never emits'
        elif not lo_tb <= vals['bit_period'] <= hi_tb:
            problem = f'bit period {vals["bit_period"]:g} s outside [{lo_tb:g}, {hi_tb:g}]'
        elif not lo_p <= vals['power'] <= hi_p:
            problem = f'power {vals["power"]:g} W/sr outside [{lo_p:g}, {hi_p:g}]'
        elif not 0.0 <= vals['phase'] < n_bits * vals['bit_period']:
            problem = f'phase {vals["phase"]:g} s outside the code period'
        elif abs(vals['drift_ppm']) > MAX_DRIFT_PPM:
            problem = f'clock drift {vals["drift_ppm"]:g} ppm beyond ±{MAX_DRIFT_PPM:g}'
        else:
            problem = None
        out.append(problem)
    return out


def covariance_problem(cov: np.ndarray) -> str | None:
    """None for a usable covariance (finite, symmetric, eigenvalues from MIN_VARIANCE, entries
    within MAX_VARIANCE), else the reason it is refused under: 'covariance_nonfinite',
    'covariance_out_of_range', 'covariance_not_symmetric', 'covariance_not_positive_definite'."""
    c = np.asarray(cov, dtype=float)
    if not np.all(np.isfinite(c)):
        return 'covariance_nonfinite'
    if np.max(np.abs(c)) > MAX_VARIANCE:
        return 'covariance_out_of_range'
    # symmetric to rounding: a covariance written as float32 and back stays acceptable
    if np.max(np.abs(c - c.T)) > 1e-9 * max(float(np.max(np.abs(c))), 1e-300):
        return 'covariance_not_symmetric'
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return 'covariance_not_positive_definite'
    # Cholesky succeeds down to eigenvalues of rounding size; the filter needs a well-posed inverse
    if not np.linalg.eigvalsh(c)[0] >= MIN_VARIANCE:
        return 'covariance_not_positive_definite'
    return None
