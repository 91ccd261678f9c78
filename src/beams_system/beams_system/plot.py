"""The run plot: trajectory vs truth over the coverage map with beacons and receivers, and the
error over time."""

from __future__ import annotations

import math

import numpy as np


def plot_run(report: dict, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(14, 6),
                                     gridspec_kw={'width_ratios': [1.3, 1]})
    cov = report.get('coverage')
    if cov:
        x0, x1, y0, y1 = cov['extent']
        grid = np.array(cov['data'], dtype=float).reshape(cov['height'], cov['width'])
        grid[grid < 0] = np.nan
        im = ax.imshow(grid, origin='lower', extent=(x0, x1, y0, y1), cmap='Greens', alpha=0.55,
                       vmin=0, vmax=max(1.0, np.nanmax(grid) if np.isfinite(grid).any() else 1))
        fig.colorbar(im, ax=ax, fraction=0.035, label='IR-LPS coverage index CI')
    sc = report.get('scenario') or {}
    if sc.get('table'):
        tx0, tx1, ty0, ty1 = sc['table']
        ax.plot([tx0, tx1, tx1, tx0, tx0], [ty0, ty0, ty1, ty1, ty0], 'k-', lw=1, label='table')
    beacons = report.get('beacons') or {}
    if beacons:
        b = np.array(list(beacons.values()))
        ax.plot(b[:, 0], b[:, 1], 'r^', ms=10, label='BeAMS beacons')
        for k, (x, y) in beacons.items():
            ax.annotate(f'B{k}', (x, y), textcoords='offset points', xytext=(5, 5))
    receivers = report.get('receivers') or {}
    if receivers:
        r = np.array(list(receivers.values()))
        ax.plot(r[:, 0], r[:, 1], 'bs', ms=8, mfc='none', label='IR-LPS receivers (ceiling)')
    colors = ['k', 'tab:orange', 'tab:purple', 'tab:brown']
    for i, (robot, tr) in enumerate((report.get('tracks') or {}).items()):
        c = colors[i % len(colors)]
        truth = np.array(tr['truth_path']) if tr['truth_path'] else np.zeros((0, 3))
        est = np.array(tr['estimate_path']) if tr['estimate_path'] else np.zeros((0, 3))
        if truth.size:
            ax.plot(truth[:, 1], truth[:, 2], '-', color=c, lw=2.5, alpha=0.35,
                    label=f'{robot} truth')
        if est.size:
            ax.plot(est[:, 1], est[:, 2], '.', color=c, ms=1.5, label=f'{robot} estimate')
        err = np.array(tr['error_series'], dtype=float) if tr['error_series'] \
            else np.zeros((0, 3))
        if err.size:
            t = err[:, 0] - err[0, 0]
            ax_err.plot(t, err[:, 1] * 100, '-', color=c, lw=0.8, label=f'{robot} position (cm)')
            ax_err.plot(t, np.abs(err[:, 2]) * 180 / math.pi * 10, ':', color=c, lw=0.8,
                        label=f'{robot} |heading| (0.1 deg)')
            if err.shape[1] >= 5 and np.isfinite(err[:, 3]).any():   # the posterior CRLB's std
                ax_err.plot(t, err[:, 3] * 100, '--', color='tab:red', lw=1.0,
                            label=f'{robot} position CRLB std (cm)')
    ax.set_aspect('equal')
    ax.set_xlabel('x (m, map)')
    ax.set_ylabel('y (m, map)')
    ax.set_title(f'{report.get("system", "")}: trajectory vs truth')
    ax.legend(loc='upper right', fontsize=7)
    ax_err.set_xlabel('time (s)')
    ax_err.set_ylabel('error')
    rmse = report.get('position_rmse_m')
    hr = report.get('heading_rmse_rad')
    ax_err.set_title('error over time' + (f' (RMSE {rmse * 100:.2f} cm, {hr * 180 / math.pi:.3f}°)'
                                          if rmse is not None and hr is not None else ''))
    ax_err.grid(True, alpha=0.3)
    ax_err.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_runs(report: dict, path: str) -> None:
    """``beams-sim``'s figure: each run's position RMSE with the mean and its 95 % interval."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    p = report['position_rmse_m']
    vals = np.array([np.nan if v is None else 100 * v for v in p['per_run']], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(np.arange(vals.size), vals, color='tab:blue', alpha=0.7, label='run')
    if p['mean'] is not None:
        ax.axhline(100 * p['mean'], color='k', label=f'mean {100 * p["mean"]:.3f} cm')
        lo, hi = (100 * v for v in p['ci95'])
        if math.isfinite(lo) and math.isfinite(hi):
            ax.axhspan(lo, hi, color='k', alpha=0.15, label='95 % interval of the mean')
    ax.set_xlabel('run')
    ax.set_ylabel('position RMSE [cm]')
    ax.set_title(f'beams-sim: {report["runs"]} runs of {report["duration_s"]:g} s '
                 f'({report["speedup"]:.0f}x real time)')
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
