"""IR-LPS benchmarks (not a test): coverage-map time of a 3 m cell at 1 cm, DPOA Monte Carlo
throughput, and the per-position cell evaluation used by the node and the localization.

    .venv/bin/python bench/bench_irlps.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from irlps_receivers import dpoa
from irlps_receivers.cell import ReceiverCell, square_cell
from irlps_receivers.coverage import coverage_map
from irlps_receivers.hardware import default_hardware


def _timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--repeat', type=int, default=5)
    args = p.parse_args()
    hw = default_hardware()
    receivers = square_cell((0.0, 0.0), 3.0, 3.0)

    cov = _timed(lambda: coverage_map(hw, receivers, emitter_height_m=0.5, grid_m=0.01),
                 args.repeat)
    n_mc = 1_000_000
    errors = dpoa.EstimatorErrors.from_hardware(hw)
    rng = np.random.default_rng(0)
    mc = _timed(lambda: dpoa.simulate(np.array([0.5]), 65.0, n_mc, errors, snr_pll_db=70.0,
                                      rng=rng), args.repeat)
    cell = ReceiverCell(hw, receivers)
    pts = np.column_stack([rng.uniform(-1.5, 1.5, (10_000, 2)), np.full(10_000, 0.5)])
    ev = _timed(lambda: cell.evaluate(pts), args.repeat)
    one = _timed(lambda: cell.draw_dpoa(cell.evaluate(pts[0]), rng), 200)
    print(json.dumps({
        'coverage_3m_1cm_s': {'min': min(cov), 'median': statistics.median(cov),
                              'subcells': 300 * 300, 'receivers': 5},
        'dpoa_monte_carlo_samples_per_s': n_mc / min(mc),
        'cell_evaluate_positions_per_s': 10_000 / min(ev),
        'node_epoch_evaluate_and_draw_ms': 1e3 * statistics.median(one),
    }, indent=2))


if __name__ == '__main__':
    main()
