"""The IR-LPS measurement on floats, written once for the filter, the TDOA fix and the bound.

IR-LPS (Martín-Gorostiza et al., "Coverage-Mapping Method Based on a Hardware Model for
Mobile-Robot Positioning in Intelligent Spaces") measures, per receiver i and the main
(reference) receiver, a differential phase of arrival, i.e. the range difference

    h_i(e) = |e − r_i| − |e − r_ref|

of the emitter at e = (x, y, z). Its gradient in the emitter's plane coordinates is
∂h_i/∂(x, y) = (e − r_i)_xy / |e − r_i| − (e − r_ref)_xy / |e − r_ref| (the height z is known).
A batch is a handful of receivers: Python floats on lists, no numpy.
"""

from __future__ import annotations

import math

__all__ = ['EmitterAtReceiverError', 'range_differences', 'mounted_range_differences']


class EmitterAtReceiverError(ValueError):
    """The emitter is at a receiver's position: its range difference has no gradient there."""


def range_differences(x: float, y: float, z: float, receivers: list, ref_xyz
                      ) -> tuple[list, list]:
    """(h, grad): h_i(e) [m] for e = (x, y, z) and each receiver [x, y, z] of ``receivers``,
    and the rows (∂h_i/∂x, ∂h_i/∂y). EmitterAtReceiverError where e is at a receiver."""
    r0x, r0y, r0z = (float(v) for v in ref_xyz)
    ax, ay, az = x - r0x, y - r0y, z - r0z
    rho_0 = math.sqrt(ax * ax + ay * ay + az * az)
    if rho_0 == 0.0:
        raise EmitterAtReceiverError('the emitter is at a receiver position')
    g0x, g0y = ax / rho_0, ay / rho_0
    h, grad = [], []
    for rx, ry, rz in receivers:
        bx, by, bz = x - rx, y - ry, z - rz
        rho = math.sqrt(bx * bx + by * by + bz * bz)
        if rho == 0.0:
            raise EmitterAtReceiverError('the emitter is at a receiver position')
        h.append(rho - rho_0)
        grad.append((bx / rho - g0x, by / rho - g0y))
    return h, grad


def mounted_range_differences(ex: float, ey: float, dex: float, dey: float, oz: float,
                              receivers: list, ref_xyz) -> tuple[list, list]:
    """(h, J) for an emitter mounted on the robot: at (ex, ey, oz) in map, moving by
    (dex, dey) per radian of the robot's heading (``planar.mount_point``); the rows of J are
    ∂h_i/∂(x, y, θ) of the robot's pose (chain rule through the mount)."""
    h, grad = range_differences(ex, ey, oz, receivers, ref_xyz)
    return h, [(j0, j1, j0 * dex + j1 * dey) for j0, j1 in grad]
