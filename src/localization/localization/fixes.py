"""Stand-alone fixes of one sensor batch: the revolution's pose fix and the IR-LPS TDOA fix.

Why it exists: besides being fused, each batch gives a pose of its own — published
(/beams/triangulated_pose, /irlps/position), used to (re)initialise the filter and to recover from
a kidnap (initialisation). These are least-squares problems over one batch, independent of the
filter state, so they live apart from the EKF.

- revolution_fix: the bearings of one turret revolution → base_link pose. ToTal (Pierlot & Van
  Droogenbroeck, "A New Three Object Triangulation Algorithm for Mobile Robot Positioning", IEEE
  T-RO 30(3), 2014) starts the bearing least squares (bearing_ls), motion-compensated with the
  odometry: the turret sweeps for ~100 ms while the robot moves (BeAMS, Pierlot & Van
  Droogenbroeck, Sec. IV), so each bearing gets the sensor pose at its own instant. The residual
  is tested against the χ² quantile; outliers are removed leave-one-out while a subset of ≥ 4
  bearings can still be verified.
- tdoa_fix: one DPOA batch of range differences → emitter position (tdoa.solve_full:
  Chan start, Gauss–Newton with the correlated covariance of a common reference receiver).
- tdoa_fix_at_base: that emitter fix moved to base_link with a heading (the filter's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from interfaces_py.planar import mount_point

from . import bearing_ls, tdoa
from .ekf import chi2_threshold
from .odometry_buffer import OdometryBuffer
from .triangulation import UndeterminedPoseError

__all__ = ['Fix', 'revolution_fix', 'tdoa_fix', 'tdoa_fix_at_base']


@dataclass(frozen=True)
class Fix:
    """A stand-alone fix from one sensor batch.

    kind: 'bearings' (revolution: ToTal / bearing LS) or 'tdoa'; t [s]: instant the fix refers to;
    pose: (x, y, θ) of base_link in map — for 'tdoa' θ is the filter's heading at t (NaN when
    uninitialised) and the position is the emitter position moved to base_link with that heading;
    cov: (3, 3) [m², rad²] (θ variance inf when θ is NaN); n: measurements used; chi2, dof:
    residual test (verified = dof > 0 and chi2 within fix_probability; good = verified or
    dof == 0: publish / use only good fixes); used_ids: beacon ids (bearings) or used receiver
    indices (tdoa); emitter_xy: the TDOA emitter position (None for bearings)."""

    kind: str
    t: float
    pose: np.ndarray
    cov: np.ndarray
    n: int
    chi2: float
    dof: int
    verified: bool
    used_ids: tuple
    emitter_xy: np.ndarray | None = None
    motion_covered: bool = True

    @property
    def good(self) -> bool:
        """True when the motion compensation had odometry over every bearing instant and dof == 0
        or the residual test passed (set by FusionCore)."""
        return self.motion_covered and (self.dof == 0 or self.verified)


def revolution_fix(t_abs, ids, z, v, beacons: Mapping[int, tuple[float, float]],
                   odometry: OdometryBuffer, turret_offset, fix_probability: float) -> Fix | None:
    """Motion-compensated revolution fix at the last bearing's instant.

    t_abs (N,) [s] bearing instants, ids (N,) beacon ids (all in ``beacons``), z (N,) [rad]
    bearings, v (N,) [rad²] variances; turret_offset (x, y, yaw) on base_link; fix_probability:
    χ² probability of the residual test. None when no pose can be computed."""
    t_abs = np.asarray(t_abs, dtype=float)
    tl = t_abs.tolist()
    t_ref = max(tl)
    b = np.array([beacons[int(i)] for i in ids], dtype=float)
    # Motion compensation needs odometry over the whole revolution: a bearing measured before
    # the first odometry sample (a node just (re)started) would be compensated as if the
    # robot had stood still, and a 3-bearing ToTal fix has no residual to reveal it.
    covered = t_ref - min(tl) == 0.0 or odometry.covers(min(tl), t_ref)
    if odometry:
        od_ref, _ = odometry.at_floats(t_ref)
        od = [odometry.at_floats(t)[0] for t in tl]
        offsets = bearing_ls.sensor_offsets(od, od_ref, turret_offset)
    else:
        offsets = np.broadcast_to(np.asarray(turret_offset, dtype=float), (len(z), 3))
    n_all = len(tl)

    def fit(sel):
        try:
            if len(sel) == n_all:            # all of them (the first fit): no copies
                return bearing_ls.solve(b, z, v, offsets)
            return bearing_ls.solve(b[sel], z[sel], v[sel], offsets[sel])
        except (UndeterminedPoseError, ValueError, np.linalg.LinAlgError):
            return None

    def passes(sol):
        return sol.dof > 0 and sol.chi2 <= chi2_threshold(fix_probability, sol.dof)

    idx = np.arange(len(z))
    sol = fit(idx)
    if sol is None:
        return None
    # Outliers (reflections, wrong identities): while the residual test fails and a subset
    # could still be verified (≥ 4 bearings left), drop the bearing whose removal gives the
    # smallest χ² (leave-one-out). With 4 bearings a failing fix is only detected.
    while sol.dof > 0 and not passes(sol) and len(idx) - 1 >= 4:
        best = None
        for k in range(len(idx)):
            sub = np.delete(idx, k)
            cand = fit(sub)
            if cand is not None and (best is None or cand.chi2 < best[1].chi2):
                best = (sub, cand)
        if best is None:
            break
        idx, sol = best
    return Fix(kind='bearings', t=t_ref, pose=sol.pose, cov=sol.cov, n=len(idx),
               chi2=sol.chi2, dof=sol.dof, verified=passes(sol),
               used_ids=tuple(int(ids[i]) for i in idx), motion_covered=covered)


def tdoa_fix(t: float, ri, r0, d, Q, emitter_height: float,
             fix_probability: float) -> Fix | None:
    """Emitter TDOA fix of one batch: xy in pose[:2] and emitter_xy, heading NaN (variance inf).

    ri (N, 3) receivers, r0 (3,) the reference receiver [m, map]; d (N,) [m] range differences
    with covariance Q (N, N); emitter_height [m] above the floor. None with < 3 differences or
    when the geometry gives no solution."""
    if d.shape[0] < 3:
        return None
    rec = np.vstack([r0[None, :], ri])
    rdf = np.concatenate([[np.nan], d])
    m = d.shape[0]
    cov = np.zeros((m + 1, m + 1))
    cov[1:, 1:] = Q
    try:
        sol = tdoa.solve_full(rec, 0, rdf, emitter_height, cov=cov)
    except ValueError:
        return None
    verified = sol.dof > 0 and sol.chi2 <= chi2_threshold(fix_probability, sol.dof)
    C = np.full((3, 3), 0.0)
    C[:2, :2] = sol.cov
    C[2, 2] = math.inf
    return Fix(kind='tdoa', t=t, pose=np.array([sol.xy[0], sol.xy[1], math.nan]), cov=C,
               n=m, chi2=sol.chi2, dof=sol.dof, verified=bool(verified),
               used_ids=tuple(int(i) - 1 for i in sol.used), emitter_xy=sol.xy.copy())


def tdoa_fix_at_base(fix: Fix, heading: float, heading_variance: float,
                     emitter_offset) -> Fix:
    """The emitter fix moved to base_link with heading θ [rad] (variance [rad²]):
    base = emitter − R(θ)·(o_x, o_y), emitter_offset (o_x, o_y, o_z) on base_link."""
    ox, oy, _ = emitter_offset
    xy = fix.emitter_xy - np.array(mount_point(0.0, 0.0, heading, ox, oy)[:2])
    C = fix.cov.copy()
    C[2, 2] = heading_variance
    return Fix(kind='tdoa', t=fix.t, pose=np.array([xy[0], xy[1], heading]), cov=C, n=fix.n,
               chi2=fix.chi2, dof=fix.dof, verified=fix.verified, used_ids=fix.used_ids,
               emitter_xy=fix.emitter_xy)
