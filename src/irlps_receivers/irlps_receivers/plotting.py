"""PNG figures of the two CLIs (matplotlib, headless): precision curves like Fig. 8(a) and coverage
maps like Fig. 11-12."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .coverage import CoverageMap


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_precision(path: str | Path, curves: Sequence[dict], title: str) -> None:
    """Range-difference precision (cm, one sigma, eq. 16) vs true DPOA (deg), one curve per SNR.

    Each curve is a dict with ``snr_db``, ``phase_deg`` and ``range_std_m``.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in curves:
        ax.plot(c['phase_deg'], np.asarray(c['range_std_m']) * 100.0,
                label=f'SNR_eff = {c["snr_db"]:g} dB')
    ax.axhline(1.0, color='k', lw=0.8, ls='--', label='1 cm (0.048 deg)')
    ax.set_xlabel('true DPOA (deg)')
    ax.set_ylabel('range-difference precision, 1 sigma (cm)')
    ax.set_yscale('log')
    from matplotlib.ticker import FuncFormatter
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f'{v:g}'))
    ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: f'{v:g}' if v in (2, 3, 5, 0.5)
                                               else ''))
    ax.grid(True, which='both', alpha=0.3)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_coverage(path: str | Path, cmap_: CoverageMap, title: str,
                  receiver_ids: Sequence[int] | None = None) -> None:
    """The CI map with the receivers (the main candidate of each subcell is not drawn)."""
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap

    n = cmap_.receivers.shape[0]
    ny, nx = cmap_.shape
    x0, y0 = cmap_.origin_xy
    g = cmap_.resolution_m
    extent = (x0, x0 + nx * g, y0, y0 + ny * g)
    colours = ['#e8e8e8'] + [plt.get_cmap('viridis')(k / max(n, 1)) for k in range(1, n + 1)]
    cmap = ListedColormap(['#ffffff'] + colours)           # -1 excluded, 0..N
    norm = BoundaryNorm(np.arange(-1.5, n + 1.5), cmap.N)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    im = ax.imshow(cmap_.ci, origin='lower', extent=extent, cmap=cmap, norm=norm,
                   interpolation='nearest')
    bar = fig.colorbar(im, ax=ax, ticks=np.arange(-1, n + 1))
    bar.ax.set_yticklabels(['excl.'] + [str(k) for k in range(n + 1)])
    bar.set_label('coverage index CI')
    ids = list(receiver_ids) if receiver_ids is not None else list(range(1, n + 1))
    ax.plot(cmap_.receivers[:, 0], cmap_.receivers[:, 1], 'r^', ms=9, mec='k')
    for (x, y, _), rid in zip(cmap_.receivers, ids):
        ax.annotate(f'RP{rid}', (x, y), textcoords='offset points', xytext=(5, 5), fontsize=8)
    areas = cmap_.area_by_ci_m2()
    ax.set_title(title + '\n' + ', '.join(f'CI{k}: {a:.2f} m²' for k, a in areas.items() if a),
                 fontsize=8)
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_aspect('equal')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
