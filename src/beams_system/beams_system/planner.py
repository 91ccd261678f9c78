"""Accuracy maps and hardware placement from the sensor models (no simulation): ``beams-plan``.

How well can a layout of BeAMS beacons and IR-LPS ceiling receivers locate the robot, point by
point, and where should the hardware go? Both answers come from the Cramér–Rao bound of the
measurements one instant gives (``localization.bounds``), with the models the nodes run:

- one BeAMS revolution: a bearing to every beacon within the turret's range, with the sensor
  model's variance (``sites.beacon_range``: Pierlot & Van Droogenbroeck, "BeAMS: a Beacon based
  Angle Measurement Sensor for mobile robot positioning", eq. 22 bound + natural noise; range from
  ``ReceiverModel.max_range``);
- one IR-LPS DPOA batch: the receivers above the SNR threshold and the main one, each range
  difference's own variance and the main receiver's shared term, from the hardware model at the
  emitter's position (``irlps_receivers.cell.ReceiverCell.evaluate``: Martín-Gorostiza et al.,
  "Coverage-Mapping Method Based on a Hardware Model for Mobile-Robot Positioning in Intelligent
  Spaces", eq. 1, 9-12, 14, 21-22); its position bound is given with the heading known (one
  batch says nothing about the heading; the fused filter knows it);
- fused: both informations added (one revolution and one batch).

With a turret or emitter off the robot's centre the bound depends on the heading: the worst of
four headings is reported (as ``sites.point_geometry`` does).

``beams-plan map --scenario FILE [--grid-m G] [--json] [--plot F.png]``: the three maps of a
scenario's layout over its table (``null`` where the pose is undetermined).

``beams-plan optimize --room WxH [--beacons N] [--receivers M] [--ceiling Z] [--keep-out
x0,y0,x1,y1 ...] [--objective running-mean|running-p95|mean|p95|max] --out DIR [--json]
[--seed K]``: beacons on the walls, the code family, receivers on the ceiling, chosen to minimise
the objective over the usable area (the room less a wall margin and the keep-out zones, where the
robot drives), subject to every usable point seeing at least three beacons in range and
``--min-ci`` receivers above the IR-LPS threshold. The objective (default running-mean) is taken
of the steady-state running bound (``running_bounds``: per point, the fixed point of the posterior
bound's recursion J ← (F J⁻¹ Fᵀ + Q)⁻¹ + I_rev for a robot driving through it, I_rev one
revolution's bearings and the DPOA batches of its period, Q one revolution's odometry noise at
the robot's speed: what the running filter can reach) or, with mean | p95 | max, of the
single-instant fused std (one revolution and one batch). Coordinate search then Powell's method
(scipy) from the baseline and seeded random starts; deterministic for a seed. Writes ``DIR/scenario_planned.yaml`` (and
``scenario_baseline.yaml``, the same room with beacons in the corners and receivers on a regular
grid: what the plan is compared with), ``DIR/accuracy.png`` (both maps) and ``DIR/plan.json``.
Every code of a family has the same length and OFF share (C_i = 1^i 0 1^(2Nc−i) 0), hence the same
variance and range: the family size is the code decision that matters (shorter codes reach
farther, more OFF share costs variance); codes are assigned in order along the walls.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beams_sensor.turret import (BIT_PERIOD_S, SEPARATION_BITS, TICKS_PER_TURN, TIMER_HZ,
                                 ReceiverModel)
from interfaces_py.planar import mount_point
from interfaces_py.scenario import Scenario, load_scenario
from irlps_receivers.cell import ReceiverCell
from irlps_receivers.hardware import HardwareParams, default_hardware
from localization.bounds import (bearing_information_grid, cycle_motion, heading_std_batch,
                                 position_std_batch, range_difference_information_grid,
                                 steady_state_bound, true_odometry_noise)
from localization.motion import OdometryNoise

from .sites import _max_codes, beacon_range, beacon_ranges, write_site

__all__ = ['PointBounds', 'point_bounds', 'beacons_seen', 'beams_information',
           'irlps_information', 'AccuracyMap', 'accuracy_map', 'map_json', 'statistics',
           'scenario_cell', 'RunningMotion', 'running_bounds', 'scenario_running_bounds',
           'Room', 'Layout',
           'PlanConfig', 'Planner', 'Plan', 'plan_layout', 'main']

MIN_BEACONS = 3              # a revolution determines the pose from three beacons in range
CAP_M = 0.1                  # an undetermined point counts as this [m] in the objective
PENALTY_M = 1.0              # objective cost of the share of usable points violating a constraint
MIN_BEACON_GAP_M = 0.3       # beacons closer than this are one post (and collide in the decoder)
REVOLUTION_HZ = TIMER_HZ / TICKS_PER_TURN     # turret revolutions per second (10.016)
DPOA_HZ = 10.0               # IR-LPS batches per second (receivers node rate_hz)
# Driving directions the running bound is scored for (RMS): along x and along y. With the turret
# and the emitter centred, driving the other way (θ + π) gives the same bound to 1e-5.
RUNNING_HEADINGS = (0.0, 0.5 * math.pi)
OBJECTIVES = ('mean', 'p95', 'max', 'running-mean', 'running-p95')


# ---- bounds at points ------------------------------------------------------------------------

@dataclass(frozen=True)
class PointBounds:
    """Single-instant bounds at M points (arrays (M,)); inf where undetermined."""

    n_beacons: np.ndarray       # beacons seen: in the turret's range, windows not colliding
    coverage_index: np.ndarray  # IR-LPS receivers above the SNR threshold (eq. 22), worst heading
    beams: np.ndarray           # position std from one revolution [m]
    irlps: np.ndarray           # position std from one DPOA batch, heading known [m]
    fused: np.ndarray           # position std from both [m]
    beams_heading: np.ndarray   # heading std from one revolution [rad]
    fused_heading: np.ndarray   # heading std from both [rad]


def _headings(turret_offset, emitter_offset) -> tuple[float, ...]:
    off = any(abs(float(v)) > 0 for v in (*turret_offset[:2], *emitter_offset[:2]))
    return (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi) if off else (0.0,)


def beacons_seen(points_xy, heading: float, beacons_xy, beacon_range_m,
                 turret_offset=(0.0, 0.0, 0.0), beacon_power_w_sr=None,
                 receiver: ReceiverModel = ReceiverModel(),
                 bit_period_s: float = BIT_PERIOD_S) -> np.ndarray:
    """(M, N): beacon n is measured by the turret from point m (robot heading ``heading``).

    Seen: within its range [m] and, when ``beacon_power_w_sr`` is given, not colliding: two
    beacons whose angular windows (``ReceiverModel.half_window``, BeAMS eq. 4) come closer than
    the decoder's edge-group separation (SEPARATION_BITS) merge into one group, which the decoder
    flags as a collision and never fuses (BeAMS Section IV-D)."""
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    b = np.asarray(beacons_xy, dtype=float).reshape(-1, 2)
    tx, ty = float(turret_offset[0]), float(turret_offset[1])
    tur = p + np.array(mount_point(0.0, 0.0, heading, tx, ty)[:2])  # where the turret sees from
    dx = b[None, :, 0] - tur[:, None, 0]
    dy = b[None, :, 1] - tur[:, None, 1]
    dist = np.hypot(dx, dy)
    seen = dist <= np.asarray(beacon_range_m, dtype=float).reshape(-1)
    if beacon_power_w_sr is not None and b.shape[0] > 1:
        power = np.broadcast_to(np.asarray(beacon_power_w_sr, dtype=float), (b.shape[0],))
        h = np.nan_to_num(receiver.half_window(power[None, :], np.maximum(dist, 1e-6)), nan=0.0)
        ang = np.arctan2(dy, dx)
        sep = SEPARATION_BITS * bit_period_s * 2.0 * math.pi * TIMER_HZ / TICKS_PER_TURN
        gap = np.abs(np.angle(np.exp(1j * (ang[:, :, None] - ang[:, None, :]))))
        lit = h > 0
        collide = (gap < h[:, :, None] + h[:, None, :] + sep) & lit[:, :, None] & lit[:, None, :]
        collide[:, np.arange(b.shape[0]), np.arange(b.shape[0])] = False
        seen &= ~collide.any(axis=2)
    return seen


def beams_information(points_xy, heading: float, beacons_xy, beacon_range_m, beacon_variance,
                      turret_offset=(0.0, 0.0, 0.0), beacon_power_w_sr=None,
                      receiver: ReceiverModel = ReceiverModel(),
                      bit_period_s: float = BIT_PERIOD_S) -> tuple[np.ndarray, np.ndarray]:
    """Information (M, 3, 3) of one revolution at each point (bearings to the beacons seen,
    :func:`beacons_seen`, with their variances [rad²]) and the number of beacons seen (M,)."""
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    b = np.asarray(beacons_xy, dtype=float).reshape(-1, 2)
    seen = beacons_seen(p, heading, b, beacon_range_m, turret_offset, beacon_power_w_sr,
                        receiver, bit_period_s)
    w = np.where(seen, 1.0 / np.asarray(beacon_variance, dtype=float).reshape(-1), 0.0)
    return bearing_information_grid(p, heading, b, w, turret_offset), seen.sum(axis=1)


def irlps_information(points_xy, heading: float, cell: ReceiverCell | None,
                      emitter_offset=(0.0, 0.0, 0.5)) -> tuple[np.ndarray, np.ndarray]:
    """Information (M, 3, 3) of one DPOA batch at each point (the hardware model at the
    emitter's position: receivers above threshold, their own and the main one's shared
    variance) and the coverage index CI (M,); zeros without a cell."""
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    m = p.shape[0]
    if cell is None:
        return np.zeros((m, 3, 3)), np.zeros(m, dtype=int)
    ox, oy, oz = (float(v) for v in emitter_offset)
    ex, ey, _, _ = mount_point(p[:, 0], p[:, 1], heading, ox, oy)
    em = np.column_stack([ex, ey, np.full(m, oz)])
    st = cell.evaluate(em)
    # The weights of the ranges behind the differences (bounds.range_difference_information_grid):
    # 1/own variance of each pair's receiver, 1/shared variance for the main one.
    with np.errstate(invalid='ignore', divide='ignore'):
        w = np.where(st.pair_mask, 1.0 / (st.range_difference_var_m2
                                          - st.reference_var_m2[:, None]), 0.0)
    batch = st.pair_mask.any(axis=1)
    w[np.flatnonzero(batch), st.main_index[batch]] = 1.0 / st.reference_var_m2[batch]
    return (range_difference_information_grid(em, heading, cell.receivers, w, emitter_offset),
            st.coverage_index)


def point_bounds(points_xy, beacons_xy, beacon_range_m, beacon_variance,
                 cell: ReceiverCell | None, turret_offset=(0.0, 0.0, 0.0),
                 emitter_offset=(0.0, 0.0, 0.5), headings=None,
                 use_beams: bool = True, use_irlps: bool = True, beacon_power_w_sr=None,
                 receiver: ReceiverModel = ReceiverModel(),
                 bit_period_s: float = BIT_PERIOD_S) -> PointBounds:
    """The bounds at points_xy (M, 2) [m] of beacons_xy (N, 2) with their ranges [m] and bearing
    variances [rad²] (N,), and the receivers of ``cell`` (None: no IR-LPS); the turret at
    ``turret_offset`` (x, y, yaw) and the emitter at ``emitter_offset`` (x, y, z) on base_link.
    ``headings`` [rad] default: one when both offsets are centred, else four (worst reported).
    ``use_beams`` / ``use_irlps``: which sensors the fused bound takes; ``beacon_power_w_sr``
    (N,): model collisions of overlapping windows (see beams_information)."""
    if headings is None:
        headings = _headings(turret_offset, emitter_offset)
    parts = []
    for th in headings:
        Jb, n_b = beams_information(points_xy, th, beacons_xy, beacon_range_m, beacon_variance,
                                    turret_offset, beacon_power_w_sr, receiver, bit_period_s)
        Jr, ci = irlps_information(points_xy, th, cell, emitter_offset)
        parts.append((Jb, Jr, n_b, ci))
    return combine(parts, use_beams, use_irlps)


def combine(parts, use_beams: bool = True, use_irlps: bool = True) -> PointBounds:
    """PointBounds from (J_beams, J_irlps, beacons in range, CI) at each heading: the worst."""
    if not parts:
        empty = np.zeros(0)
        return PointBounds(empty.astype(int), empty.astype(int), empty, empty, empty, empty,
                           empty)
    worst = {}
    for Jb, Jr, n_b, ci in parts:
        J = Jb * float(use_beams) + Jr * float(use_irlps)
        # Rank by construction (rounding leaves a rank-deficient sum of outer products "regular"):
        # a revolution needs 3 bearings, a batch 2 differences (CI 3) for a position alone, both
        # together 3 scalar measurements.
        pairs = np.maximum(ci - 1, 0)
        rev_ok, batch_ok = n_b >= MIN_BEACONS, pairs >= 2
        both_ok = n_b * float(use_beams) + pairs * float(use_irlps) >= 3
        for key, val, ok in (('beams', position_std_batch(Jb), rev_ok),
                             ('irlps', position_std_batch(Jr, known_heading=True), batch_ok),
                             ('fused', position_std_batch(J), both_ok),
                             ('bh', heading_std_batch(Jb), rev_ok),
                             ('fh', heading_std_batch(J), both_ok)):
            val = np.where(ok, val, math.inf)
            worst[key] = np.maximum(worst[key], val) if key in worst else val
    return PointBounds(parts[0][2], np.min([p[3] for p in parts], axis=0), worst['beams'],
                       worst['irlps'], worst['fused'], worst['bh'], worst['fh'])


@dataclass(frozen=True)
class RunningMotion:
    """How the robot moves for the running bound: ``speed_mps`` straight ahead, the true
    odometry noise of a scenario's ``noise.odometry`` (``bounds.true_odometry_noise``), one
    BeAMS revolution per 1/``revolution_hz`` and ``dpoa_hz`` IR-LPS batches per second."""

    speed_mps: float = 0.5
    noise: OdometryNoise = field(default_factory=lambda: true_odometry_noise(
        **_default_odometry()))
    revolution_hz: float = REVOLUTION_HZ
    dpoa_hz: float = DPOA_HZ

    @classmethod
    def of_scenario(cls, sc: Scenario) -> 'RunningMotion':
        rb = sc.robot(sc.robots[0].namespace if sc.robots else '/')
        return cls(rb.trajectory.speed_mps, true_odometry_noise(**sc.noise['odometry']))


def _default_odometry() -> dict:
    from interfaces_py.scenario import NOISE_DEFAULTS
    return dict(NOISE_DEFAULTS['odometry'])


def running_bounds(parts, motion: RunningMotion = RunningMotion(), headings=None,
                   use_beams: bool = True, use_irlps: bool = True
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The steady-state running bound at M points: (position std (M,) [m], heading std (M,)
    [rad]), the RMS over the driving directions ``headings`` (default: the headings of
    ``parts``) of the fixed point of the posterior bound's recursion for a robot repeating one
    revolution's cycle there (``localization.bounds.steady_state_bound``): the odometry noise of
    one revolution's travel at ``motion.speed_mps`` (F, Q of ``bounds.cycle_motion``), then the
    information of one revolution's bearings and of the DPOA batches of a revolution's period
    (``dpoa_hz / revolution_hz`` of one batch), averaged over the cycle (``SteadyState.mean``).
    ``parts``: (J_beams, J_irlps, beacons seen, CI) per heading, as :func:`combine` takes them
    (one entry: the same information for every heading, a centred turret and emitter). inf
    where the recursion has no fixed point (the pose stays undetermined)."""
    if headings is None:
        headings = RUNNING_HEADINGS
    if len(parts) not in (1, len(headings)):
        raise ValueError(f'{len(parts)} information stacks for {len(headings)} headings')
    d = motion.speed_mps / motion.revolution_hz
    k_dpoa = motion.dpoa_hz / motion.revolution_hz
    Js, Fs, Qs = [], [], []
    for n, th in enumerate(headings):       # one Riccati solve for all headings: (H·M) points
        Jb, Jr = parts[n if len(parts) > 1 else 0][:2]
        Js.append(Jb * float(use_beams) + Jr * (k_dpoa * float(use_irlps)))
        F, Q = cycle_motion(motion.noise, th, d, dt=1.0 / motion.revolution_hz)
        Fs.append(np.broadcast_to(F, Js[-1].shape))
        Qs.append(np.broadcast_to(Q, Js[-1].shape))
    ss = steady_state_bound(np.concatenate(Fs), np.concatenate(Qs), np.concatenate(Js))
    m = Js[0].shape[0]
    pos2 = np.where(ss.converged, ss.position_std() ** 2, math.inf).reshape(len(headings), m)
    head2 = np.where(ss.converged, ss.heading_std() ** 2, math.inf).reshape(len(headings), m)
    pos2, head2 = pos2.sum(axis=0), head2.sum(axis=0)
    return np.sqrt(pos2 / len(headings)), np.sqrt(head2 / len(headings))


def scenario_running_bounds(sc: Scenario, points_xy, headings=RUNNING_HEADINGS,
                            receiver: ReceiverModel = ReceiverModel(),
                            hw: HardwareParams | None = None,
                            motion: RunningMotion | None = None
                            ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`running_bounds` of a scenario's layout at points_xy (M, 2) for its first robot
    (its mounting, speed and odometry noise), driving along each of ``headings``."""
    ranges, variances = beacon_ranges(sc, receiver)
    rb = sc.robot(sc.robots[0].namespace if sc.robots else '/')
    t, e = rb.turret_offset, rb.emitter_offset
    cell = scenario_cell(sc, hw)
    b_xy = [(b.x, b.y) for b in sc.beacons]
    parts = []
    for th in headings:
        Jb, n_b = beams_information(points_xy, th, b_xy, [ranges[b.id] for b in sc.beacons],
                                    [variances[b.id] for b in sc.beacons], (t.x, t.y, 0.0),
                                    [b.power_w_sr for b in sc.beacons], receiver,
                                    sc.bit_period_s)
        Jr, ci = irlps_information(points_xy, th, cell, (e.x, e.y, e.z))
        parts.append((Jb, Jr, n_b, ci))
    return running_bounds(parts, motion or RunningMotion.of_scenario(sc), tuple(headings),
                          sc.sensors.get('beams', True), sc.sensors.get('irlps', True))


@dataclass(frozen=True)
class AccuracyMap:
    """Bounds on a grid: x (nx,), y (ny,) [m]; every field of ``bounds`` reshaped (ny, nx)."""

    grid_m: float
    x: np.ndarray
    y: np.ndarray
    bounds: PointBounds

    def field(self, name: str) -> np.ndarray:
        return getattr(self.bounds, name).reshape(self.y.size, self.x.size)


def _grid(x0: float, x1: float, y0: float, y1: float, grid_m: float):
    if not grid_m > 0:
        raise ValueError(f'grid_m must be > 0, got {grid_m}')
    x = np.arange(x0, x1 + 0.5 * grid_m, grid_m)
    y = np.arange(y0, y1 + 0.5 * grid_m, grid_m)
    xx, yy = np.meshgrid(x, y)
    return x, y, np.column_stack([xx.ravel(), yy.ravel()])


def scenario_cell(sc: Scenario, hw: HardwareParams | None = None) -> ReceiverCell | None:
    """The IR-LPS cell of a scenario as the receivers node builds it (default hardware file,
    best-signal main receiver); None with fewer than two receivers."""
    if len(sc.receivers) < 2:
        return None
    return ReceiverCell(hw or default_hardware(),
                        np.array([(r.x, r.y, r.z) for r in sc.receivers], dtype=float))


def accuracy_map(sc: Scenario, grid_m: float = 0.05, receiver: ReceiverModel = ReceiverModel(),
                 hw: HardwareParams | None = None, region=None) -> AccuracyMap:
    """The single-instant bounds of a scenario's layout on a grid over its table (or ``region``
    (x0, x1, y0, y1)) for its first robot's mounting."""
    x0, x1, y0, y1 = region or sc.table
    x, y, pts = _grid(x0, x1, y0, y1, grid_m)
    ranges, variances = beacon_ranges(sc, receiver)
    rb = sc.robot(sc.robots[0].namespace if sc.robots else '/')
    t, e = rb.turret_offset, rb.emitter_offset
    bounds = point_bounds(pts, [(b.x, b.y) for b in sc.beacons], [ranges[b.id] for b in sc.beacons],
                          [variances[b.id] for b in sc.beacons], scenario_cell(sc, hw),
                          (t.x, t.y, 0.0), (e.x, e.y, e.z),
                          use_beams=sc.sensors.get('beams', True),
                          use_irlps=sc.sensors.get('irlps', True),
                          beacon_power_w_sr=[b.power_w_sr for b in sc.beacons],
                          receiver=receiver, bit_period_s=sc.bit_period_s)
    return AccuracyMap(grid_m, x, y, bounds)


def _nulls(a: np.ndarray) -> list:
    return [[float(v) if math.isfinite(v) else None for v in row] for row in a]


def map_json(m: AccuracyMap) -> dict:
    """The ``beams-plan map --json`` document."""
    return {'grid_m': m.grid_m, 'x': m.x.tolist(), 'y': m.y.tolist(),
            'position_std_m': {k: _nulls(m.field(k)) for k in ('beams', 'irlps', 'fused')},
            'heading_std_rad': {'beams': _nulls(m.field('beams_heading')),
                                'fused': _nulls(m.field('fused_heading'))},
            'beacons_seen': m.field('n_beacons').tolist(),
            'coverage_index': m.field('coverage_index').tolist(),
            'summary': {k: statistics(getattr(m.bounds, k)) for k in ('beams', 'irlps', 'fused')}}


def statistics(std: np.ndarray) -> dict:
    """{'mean', 'p95', 'max'} [m] of the determined points, 'undetermined' their share."""
    a = np.asarray(std, dtype=float).reshape(-1)
    ok = np.isfinite(a)
    if not ok.any():
        return {'mean': None, 'p95': None, 'max': None, 'undetermined': 1.0}
    return {'mean': float(np.mean(a[ok])), 'p95': float(np.percentile(a[ok], 95)),
            'max': float(np.max(a[ok])), 'undetermined': float(1.0 - ok.mean())}


# ---- placement --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Room:
    """A rectangular room [0, width] x [0, height] [m], its ceiling height, the wall margin and
    keep-out rectangles (x0, y0, x1, y1) the robot does not enter: the rest is the usable area."""

    width: float
    height: float
    ceiling: float = 3.0
    margin: float = 0.3
    keep_outs: tuple[tuple[float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        if not (self.width > 0 and self.height > 0):
            raise ValueError(f'room {self.width} x {self.height}: both sides must be > 0')
        if not (0 <= 2 * self.margin < min(self.width, self.height)):
            raise ValueError(f'margin {self.margin} m leaves no usable area in the room')
        for k in self.keep_outs:
            if len(k) != 4 or not (k[0] < k[2] and k[1] < k[3]):
                raise ValueError(f'keep-out {k}: expected x0,y0,x1,y1 with x0 < x1, y0 < y1')

    @property
    def perimeter(self) -> float:
        return 2.0 * (self.width + self.height)

    def wall_point(self, u) -> np.ndarray:
        """Points on the walls at perimeter fractions u ∈ [0, 1] (counter-clockwise from the
        origin): (..., 2) [m]."""
        w, h = self.width, self.height
        s = np.mod(np.asarray(u, dtype=float), 1.0) * self.perimeter
        x = np.select([s < w, s < w + h, s < 2 * w + h], [s, w, 2 * w + h - s], 0.0)
        y = np.select([s < w, s < w + h, s < 2 * w + h], [0.0, s - w, h], self.perimeter - s)
        return np.stack([x, y], axis=-1)

    def usable_points(self, grid_m: float) -> np.ndarray:
        """Grid points of the usable area (M, 2) [m]."""
        m = self.margin
        _, _, pts = _grid(m, self.width - m, m, self.height - m, grid_m)
        keep = np.ones(len(pts), dtype=bool)
        for x0, y0, x1, y1 in self.keep_outs:
            keep &= ~((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0)
                      & (pts[:, 1] <= y1))
        if not keep.any():
            raise ValueError('the keep-out zones cover the whole usable area')
        return pts[keep]


@dataclass(frozen=True)
class Layout:
    """Beacons (N, 2) on the walls with their code family size, receivers (M, 2) on the
    ceiling [m]."""

    beacons_xy: np.ndarray
    n_codes: int
    receivers_xy: np.ndarray


@dataclass(frozen=True)
class PlanConfig:
    """What the planner places and how it scores a layout (units in the names)."""

    n_beacons: int = 4
    n_receivers: int = 5
    objective: str = 'running-mean'  # OBJECTIVES: mean | p95 | max of the single-instant fused
    #                                  std, running-mean | running-p95 of the running bound
    min_ci: int = 2                  # receivers above threshold at every usable point (M >= 2)
    grid_m: float = 0.1              # evaluation grid of the usable area
    seed: int = 0
    starts: int = 3                  # Powell starts: the baseline + (starts - 1) random layouts
    max_evals: int = 1500            # objective evaluations per start
    beacon_height_m: float = 0.35
    power_w_sr: float = 0.08
    bit_period_s: float = BIT_PERIOD_S
    emitter_height_m: float = 0.5
    speed_mps: float = 0.5           # the robot of the written scenarios (and of the running bound)
    running_headings: tuple[float, ...] = RUNNING_HEADINGS
    running_grid_m: float | None = 0.3    # grid of the running bound (None: grid_m); it is
    #                                        smooth: 0.3 m gives the 0.2 m mean within 0.5 %

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f'objective must be one of {", ".join(OBJECTIVES)}, got '
                             f'{self.objective!r}')
        if not self.speed_mps > 0 or not self.running_headings:
            raise ValueError('speed_mps > 0 and at least one running heading are required')
        if self.n_beacons < MIN_BEACONS:
            raise ValueError(f'n_beacons: a revolution needs >= {MIN_BEACONS}, got '
                             f'{self.n_beacons}')
        if self.n_beacons > _max_codes(self.bit_period_s):
            raise ValueError(f'n_beacons: at most {_max_codes(self.bit_period_s)} codes fit the '
                             f'receiver\'s burst limit at T_b = {self.bit_period_s} s')
        if self.n_receivers < 0 or self.starts < 1 or self.max_evals < 1:
            raise ValueError('n_receivers >= 0, starts >= 1 and max_evals >= 1 are required')


@dataclass(frozen=True)
class Evaluation:
    """A layout scored on the usable area."""

    value: float                 # the objective (with penalties)
    beacons_ok: float            # share of usable points with >= 3 beacons in range
    irlps_ok: float              # share with >= min_ci receivers above threshold (1 without)
    bounds: PointBounds
    running: np.ndarray | None = None   # steady-state running bound [m] (running_bounds)

    @property
    def stats(self) -> dict:
        """statistics() of the fused std."""
        return statistics(self.bounds.fused)

    @property
    def running_stats(self) -> dict | None:
        """statistics() of the running bound (None when not computed)."""
        return None if self.running is None else statistics(self.running)

    @property
    def constraints_met(self) -> bool:
        return self.beacons_ok == 1.0 and self.irlps_ok == 1.0


class Planner:
    """Scores and optimises layouts of a room (see the module doc)."""

    def __init__(self, room: Room, config: PlanConfig = PlanConfig(),
                 receiver: ReceiverModel = ReceiverModel(),
                 hw: HardwareParams | None = None) -> None:
        self.room, self.config, self.receiver = room, config, receiver
        self.hw = hw or default_hardware()
        self.points = room.usable_points(config.grid_m)
        # Range and variance of a beacon per family size (the same for every code of a family).
        self.families = {nc: beacon_range(1, nc, config.power_w_sr, config.bit_period_s,
                                          receiver)
                         for nc in range(config.n_beacons, _max_codes(config.bit_period_s) + 1)}
        self._cache_b: dict = {}
        self._cache_r: dict = {}
        self.motion = RunningMotion(config.speed_mps)
        g = config.running_grid_m
        self.running_points = self.points if g is None or g <= config.grid_m \
            else room.usable_points(g)          # never finer than the grid

    # ---- layouts --------------------------------------------------------------------------
    def baseline(self) -> Layout:
        """Beacons in the corners (more than four: the rest spread along the walls), receivers
        at the cell centres of a regular grid, the smallest code family."""
        n = self.config.n_beacons
        corner = self.room.width / self.room.perimeter      # (w, 0) as a perimeter fraction
        u = [0.0, corner, 0.5, 0.5 + corner][:min(n, 4)]
        while len(u) < n:     # more than four: one more halfway along the longest wall gap
            s = sorted(u)
            gaps = [(b - a, a) for a, b in zip(s, s[1:] + [s[0] + 1.0])]
            g, a = max(gaps)
            u.append((a + g / 2) % 1.0)
        return Layout(self.room.wall_point(np.array(u)), self.config.n_beacons,
                      self._grid_receivers(self.config.n_receivers))

    def _grid_receivers(self, m: int) -> np.ndarray:
        if m == 0:
            return np.zeros((0, 2))
        w, h = self.room.width, self.room.height
        cols = max(1, round(math.sqrt(m * w / h)))
        rows = math.ceil(m / cols)
        cells = [((i + 0.5) * w / cols, (j + 0.5) * h / rows)
                 for j in range(rows) for i in range(cols)]
        return np.array(cells[:m])

    def _decode(self, x: np.ndarray, n_codes: int) -> Layout:
        n = self.config.n_beacons
        rx = np.clip(x[n:].reshape(-1, 2), 0.0, 1.0) * (self.room.width, self.room.height)
        return Layout(self.room.wall_point(x[:n]), n_codes, rx)

    def _encode(self, layout: Layout) -> np.ndarray:
        w, h = self.room.width, self.room.height
        bx, by = layout.beacons_xy[:, 0], layout.beacons_xy[:, 1]
        # perimeter fraction of each wall point (the inverse of Room.wall_point)
        s = np.select([np.isclose(by, 0), np.isclose(bx, w), np.isclose(by, h)],
                      [bx, w + by, 2 * w + h - bx], 2 * w + 2 * h - by)
        u = np.mod(s / self.room.perimeter, 1.0)
        return np.concatenate([u, (layout.receivers_xy / (w, h)).ravel()])

    # ---- scoring --------------------------------------------------------------------------
    def cell(self, layout: Layout) -> ReceiverCell | None:
        if layout.receivers_xy.shape[0] < 2:
            return None
        z = np.full((layout.receivers_xy.shape[0], 1), self.room.ceiling)
        return ReceiverCell(self.hw, np.hstack([layout.receivers_xy, z]))

    def evaluate(self, layout: Layout, points: np.ndarray | None = None,
                 running: bool | None = None) -> Evaluation:
        """Score a layout on the usable grid (or on ``points``); with ``running`` (default: a
        running objective) also the steady-state running bound there."""
        c = self.config
        pts = self.points if points is None else points
        if running is None:
            running = c.objective.startswith('running')
        # The two informations are cached on the usable grid: a search that moves one beacon
        # reuses the receivers' and vice versa.
        Jb, Jr = self._informations(layout, pts, (points is None,))
        pb = combine([(Jb[0], Jr[0], Jb[1], Jr[1])])
        beacons_ok = float(np.mean(pb.n_beacons >= MIN_BEACONS))
        irlps_ok = float(np.mean(pb.coverage_index >= c.min_ci)) \
            if layout.receivers_xy.shape[0] >= 2 else 1.0
        run = None
        if running:
            if points is None and self.running_points is not self.points:
                Jb_r, Jr_r = self._informations(layout, self.running_points, ('run',))
            else:
                Jb_r, Jr_r = Jb, Jr
            # The turret and the emitter are centred: the same information at every heading.
            run = running_bounds([(Jb_r[0], Jr_r[0], Jb_r[1], Jr_r[1])], self.motion,
                                 c.running_headings)[0]
        kind = c.objective.split('-')[-1]
        scored = np.minimum(run if c.objective.startswith('running') else pb.fused, CAP_M)
        value = float({'mean': np.mean, 'p95': lambda a: np.percentile(a, 95),
                       'max': np.max}[kind](scored))
        d = np.hypot(*(layout.beacons_xy[:, None, :] - layout.beacons_xy[None, :, :]).T)
        close = float(np.sum(np.triu(d < MIN_BEACON_GAP_M, 1)))
        value += PENALTY_M * ((1.0 - beacons_ok) + (1.0 - irlps_ok) + close)
        return Evaluation(value, beacons_ok, irlps_ok, pb, run)

    def _informations(self, layout: Layout, pts: np.ndarray, tag: tuple = ()):
        """(beams_information, irlps_information) of a layout at pts, cached under ``tag``."""
        c = self.config
        rng_m, var = self.families[layout.n_codes]
        n = layout.beacons_xy.shape[0]
        key_b = (*tag, layout.n_codes, layout.beacons_xy.tobytes())
        key_r = (*tag, layout.receivers_xy.tobytes())
        Jb = self._cache_b.get(key_b)
        if Jb is None:
            Jb = beams_information(pts, 0.0, layout.beacons_xy, np.full(n, rng_m),
                                   np.full(n, var), (0.0, 0.0, 0.0), c.power_w_sr,
                                   self.receiver, c.bit_period_s)
            self._remember(self._cache_b, key_b, Jb)
        Jr = self._cache_r.get(key_r)
        if Jr is None:
            Jr = irlps_information(pts, 0.0, self.cell(layout), (0.0, 0.0, c.emitter_height_m))
            self._remember(self._cache_r, key_r, Jr)
        return Jb, Jr

    @staticmethod
    def _remember(cache: dict, key, value, size: int = 256) -> None:
        if len(cache) >= size:
            cache.pop(next(iter(cache)))
        cache[key] = value

    # ---- optimisation ---------------------------------------------------------------------
    def optimize(self) -> tuple[Layout, Evaluation]:
        """The best layout found and its evaluation: from the baseline and (starts − 1) seeded
        random layouts, coordinate search (each beacon along the walls, each receiver over the
        ceiling, on candidate grids, until a sweep improves nothing), then Powell's method on all
        coordinates together; finally the code family that scores best."""
        from scipy.optimize import minimize

        c = self.config
        n_codes = min(self.families)
        rng = np.random.default_rng(c.seed)
        dim = c.n_beacons + 2 * c.n_receivers
        starts = [self._encode(self.baseline())]
        starts += [rng.uniform(0.0, 1.0, dim) for _ in range(c.starts - 1)]

        def f(x):
            return self.evaluate(self._decode(x, n_codes)).value
        best = None
        for x0 in starts:
            x = self._coordinate_search(np.array(x0, dtype=float), f, rng)
            res = minimize(f, x, method='Powell', bounds=[(0.0, 1.0)] * dim,
                           options={'maxfev': c.max_evals, 'xtol': 1e-3, 'ftol': 1e-4})
            x, fx = (res.x, float(res.fun)) if res.fun < f(x) else (x, f(x))
            if best is None or fx < best[0]:
                best = (fx, x)
        layout = self._decode(best[1], n_codes)
        scored = [(self.evaluate(Layout(layout.beacons_xy, nc, layout.receivers_xy)), nc)
                  for nc in sorted(self.families)]
        ev, nc = min(scored, key=lambda e: (e[0].value, e[1]))
        return Layout(layout.beacons_xy, nc, layout.receivers_xy), ev

    def _coordinate_search(self, x: np.ndarray, f, rng: np.random.Generator,
                           sweeps: int = 4) -> np.ndarray:
        """Move one device at a time to its best candidate position, the others fixed."""
        n = self.config.n_beacons
        k_wall = max(24, int(self.room.perimeter / 0.25))           # every ~25 cm of wall
        nx = max(4, int(self.room.width / 0.5))                      # every ~50 cm of ceiling
        ny = max(4, int(self.room.height / 0.5))
        fx = f(x)
        for _ in range(sweeps):
            improved = False
            for i in range(n):
                cand = (np.arange(k_wall) + rng.uniform()) / k_wall
                x, fx, moved = self._best_of(x, fx, f, [(i,)], cand[:, None])
                improved |= moved
            for j in range(self.config.n_receivers):
                gx, gy = np.meshgrid((np.arange(nx) + rng.uniform()) / nx,
                                     (np.arange(ny) + rng.uniform()) / ny)
                cand = np.column_stack([gx.ravel(), gy.ravel()])
                x, fx, moved = self._best_of(x, fx, f, [(n + 2 * j, n + 2 * j + 1)], cand)
                improved |= moved
            if not improved:
                break
        return x

    @staticmethod
    def _best_of(x, fx, f, index, candidates):
        idx = list(index[0])
        best_x, best_f, moved = x, fx, False
        for cand in candidates:
            y = best_x.copy()
            y[idx] = cand
            fy = f(y)
            if fy < best_f - 1e-12:
                best_x, best_f, moved = y, fy, True
        return best_x, best_f, moved

    # ---- scenario -------------------------------------------------------------------------
    def scenario(self, layout: Layout, name: str) -> dict:
        """A scenario document (``interfaces_py.scenario.load_scenario`` accepts it) for the
        layout: the room as the table, the default robot, a loop inside the usable area."""
        c, r = self.config, self.room
        u = self._encode(layout)[:c.n_beacons]
        order = np.argsort(u, kind='stable')          # codes in order along the walls
        beacons = [{'id': int(k + 1), 'x': round(float(layout.beacons_xy[i, 0]), 3),
                    'y': round(float(layout.beacons_xy[i, 1]), 3), 'code_index': int(k + 1)}
                   for k, i in enumerate(order)]
        receivers = [{'id': int(j + 1), 'x': round(float(p[0]), 3), 'y': round(float(p[1]), 3),
                      'z': r.ceiling} for j, p in enumerate(layout.receivers_xy)] \
            if layout.receivers_xy.shape[0] >= 2 else []
        d = r.margin + 0.1
        w, h = r.width, r.height
        waypoints = [[d, d], [w / 2, d], [w - d, d], [w - d, h / 2], [w - d, h - d],
                     [w / 2, h - d], [d, h - d], [d, h / 2]]
        waypoints = [[round(x, 3), round(y, 3)] for x, y in waypoints]
        return {
            'name': name,
            'table': {'x_min': 0.0, 'x_max': float(w), 'y_min': 0.0, 'y_max': float(h)},
            'beams': {'n_codes': int(layout.n_codes), 'bit_period_s': c.bit_period_s,
                      'beacon_height_m': c.beacon_height_m, 'power_w_sr': c.power_w_sr},
            'beacons': beacons,
            'receivers': receivers,
            'robot': {'initial_pose': {'x': waypoints[0][0], 'y': waypoints[0][1], 'yaw': 0.0},
                      'turret_offset': {'x': 0.0, 'y': 0.0, 'z': c.beacon_height_m},
                      'emitter_offset': {'x': 0.0, 'y': 0.0, 'z': c.emitter_height_m}},
            'trajectory': {'speed_mps': float(c.speed_mps), 'loop': True,
                           'waypoints': waypoints},
        }


@dataclass
class Plan:
    """What ``beams-plan optimize`` produces (see plan_layout)."""

    room: Room
    config: PlanConfig
    baseline: Layout
    baseline_eval: Evaluation
    layout: Layout
    evaluation: Evaluation
    files: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        def layout_doc(lay: Layout) -> dict:
            return {'beacons': np.round(lay.beacons_xy, 3).tolist(), 'n_codes': lay.n_codes,
                    'receivers': np.round(lay.receivers_xy, 3).tolist()}

        def constraints(ev: Evaluation) -> dict:
            return {'met': ev.constraints_met, 'share_with_3_beacons': ev.beacons_ok,
                    'share_above_irlps_threshold': ev.irlps_ok}
        keys = ('mean', 'p95', 'max')

        def running(ev: Evaluation):
            st = ev.running_stats
            return None if st is None else {k: st[k] for k in keys}
        return {
            'predicted_position_std_m': {k: self.evaluation.stats[k] for k in keys},
            'predicted_running_std_m': running(self.evaluation),
            'baseline': {'predicted_position_std_m': {k: self.baseline_eval.stats[k]
                                                      for k in keys},
                         'predicted_running_std_m': running(self.baseline_eval),
                         'constraints': constraints(self.baseline_eval),
                         'layout': layout_doc(self.baseline)},
            'constraints': constraints(self.evaluation),
            'layout': layout_doc(self.layout),
            'objective': self.config.objective, 'seed': self.config.seed,
            'room': {'width_m': self.room.width, 'height_m': self.room.height,
                     'ceiling_m': self.room.ceiling, 'margin_m': self.room.margin,
                     'keep_outs': [list(k) for k in self.room.keep_outs]},
            'min_ci': self.config.min_ci, 'grid_m': self.config.grid_m,
            'files': {k: str(v) for k, v in self.files.items()},
        }


def plan_layout(room: Room, config: PlanConfig = PlanConfig(), out_dir: str | Path | None = None,
                plot: bool = True) -> Plan:
    """Optimise a room's layout; with ``out_dir``, write scenario_planned.yaml,
    scenario_baseline.yaml, accuracy.png and plan.json there."""
    planner = Planner(room, config)
    base = planner.baseline()
    layout, ev = planner.optimize()
    if ev.running is None:                  # both bounds are reported whatever the objective
        ev = planner.evaluate(layout, running=True)
    plan = Plan(room, config, base, planner.evaluate(base, running=True), layout, ev)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        plan.files['scenario_planned'] = write_site(planner.scenario(layout, 'planned'),
                                                    out / 'scenario_planned.yaml')
        plan.files['scenario_baseline'] = write_site(planner.scenario(base, 'baseline'),
                                                     out / 'scenario_baseline.yaml')
        for key in ('scenario_planned', 'scenario_baseline'):
            load_scenario(plan.files[key])          # what we write must load
        if plot:
            plan.files['accuracy_png'] = out / 'accuracy.png'
            plot_plan(plan, planner, plan.files['accuracy_png'])
        plan.files['plan_json'] = out / 'plan.json'
        plan.files['plan_json'].write_text(json.dumps(plan.to_json(), indent=2) + '\n')
    return plan


# ---- figures ----------------------------------------------------------------------------------

def _draw_layout(ax, beacons_xy, receivers_xy, table) -> None:
    x0, x1, y0, y1 = table
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], 'k-', lw=1)
    b = np.asarray(beacons_xy).reshape(-1, 2)
    ax.plot(b[:, 0], b[:, 1], 'r^', ms=9, label='BeAMS beacons', clip_on=False)
    r = np.asarray(receivers_xy).reshape(-1, 2)
    if r.size:
        ax.plot(r[:, 0], r[:, 1], 'bs', ms=7, mfc='none', label='IR-LPS receivers (ceiling)',
                clip_on=False)
    ax.set_aspect('equal')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')


def _std_image(ax, fig, x, y, std_mm, vmin, vmax, label):
    import matplotlib.pyplot as plt
    cmap = plt.get_cmap('viridis').with_extremes(bad='0.85')    # grey: undetermined
    img = np.where(np.isfinite(std_mm), std_mm, np.nan)
    g = x[1] - x[0] if x.size > 1 else 1.0
    im = ax.imshow(img, origin='lower', cmap=cmap, vmin=vmin, vmax=vmax,
                   extent=(x[0] - g / 2, x[-1] + g / 2, y[0] - g / 2, y[-1] + g / 2))
    fig.colorbar(im, ax=ax, fraction=0.035, label=label)


def _range_mm(*maps) -> tuple[float, float]:
    finite = np.concatenate([m[np.isfinite(m)].ravel() for m in maps])
    if not finite.size:
        return 0.0, 1.0
    return float(np.min(finite)), float(np.percentile(finite, 98))


def plot_map(m: AccuracyMap, sc: Scenario, path: str | Path) -> None:
    """The three maps (one revolution, one DPOA batch, both) of a scenario."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(17, 5))
    fields = (('beams', 'one BeAMS revolution'), ('irlps', 'one IR-LPS batch (heading known)'),
              ('fused', 'both'))
    for ax, (key, title) in zip(axes, fields):
        std = m.field(key) * 1e3
        _std_image(ax, fig, m.x, m.y, std, *_range_mm(std), 'position CRLB std (mm)')
        _draw_layout(ax, [(b.x, b.y) for b in sc.beacons], [(r.x, r.y) for r in sc.receivers],
                     sc.table)
        st = statistics(getattr(m.bounds, key))
        ax.set_title(f'{title}: mean {_mm(st["mean"])}, p95 {_mm(st["p95"])} mm'
                     + (f', {st["undetermined"]:.0%} undetermined' if st['undetermined'] else ''),
                     fontsize=9)
    axes[0].legend(loc='upper right', fontsize=7)
    fig.suptitle(f'{sc.name}: position Cramér–Rao bound of a single instant (grey: '
                 f'undetermined)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _mm(v) -> str:
    return 'n/a' if v is None else f'{v * 1e3:.2f}'


def plot_plan(plan: Plan, planner: Planner, path: str | Path, grid_m: float | None = None) -> None:
    """Maps of the baseline and the planned layout over the room: the steady-state running bound
    with a running objective, else the single-instant fused std."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    r = plan.room
    g = grid_m or min(0.05, planner.config.grid_m)
    x, y, pts = _grid(0.0, r.width, 0.0, r.height, g)
    running = plan.config.objective.startswith('running')
    maps = []
    for lay in (plan.baseline, plan.layout):
        ev = planner.evaluate(lay, pts, running=running)
        std = ev.running if running else ev.bounds.fused
        maps.append(std.reshape(y.size, x.size) * 1e3)
    label = ('running bound (steady state) std (mm)' if running
             else 'fused position CRLB std (mm)')
    vmin, vmax = _range_mm(*maps)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    for ax, std, lay, ev, title in zip(axes, maps, (plan.baseline, plan.layout),
                                       (plan.baseline_eval, plan.evaluation),
                                       ('baseline: corners + regular grid', 'planned')):
        _std_image(ax, fig, x, y, std, vmin, vmax, label)
        _draw_layout(ax, lay.beacons_xy, lay.receivers_xy, (0, r.width, 0, r.height))
        m = r.margin
        ax.add_patch(mpatches.Rectangle((m, m), r.width - 2 * m, r.height - 2 * m, fill=False,
                                        ls='--', ec='w', lw=1, label='usable area'))
        for x0, y0, x1, y1 in r.keep_outs:
            ax.add_patch(mpatches.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, hatch='//',
                                            ec='w', lw=1))
        s, o = ev.stats, ev.running_stats
        ax.set_title(f'{title} ({lay.n_codes} codes)'
                     + ('' if ev.constraints_met else ' — constraints not met')
                     + f'\nusable area, one revolution + batch: mean {_mm(s["mean"])}, p95 '
                     f'{_mm(s["p95"])}, max {_mm(s["max"])} mm'
                     + ('' if o is None else f'\nrunning bound: mean {_mm(o["mean"])}, p95 '
                        f'{_mm(o["p95"])}, max {_mm(o["max"])} mm'), fontsize=9)
    axes[0].legend(loc='upper right', fontsize=7)
    fig.suptitle(f'{r.width:g} x {r.height:g} m room, {plan.config.n_beacons} beacons, '
                 f'{plan.config.n_receivers} receivers at {r.ceiling:g} m: '
                 + ('steady-state running bound at ' f'{plan.config.speed_mps:g} m/s'
                    if running else 'one revolution + one DPOA batch')
                 + f' (objective {plan.config.objective}, seed {plan.config.seed})')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---- command line -----------------------------------------------------------------------------

def _room_size(text: str) -> tuple[float, float]:
    try:
        w, h = (float(v) for v in text.lower().split('x'))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected WxH in metres (e.g. 5x4), got {text!r}')
    return w, h


def _rect(text: str) -> tuple[float, float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(','))
    except ValueError:
        vals = ()
    if len(vals) != 4:
        raise argparse.ArgumentTypeError(f'expected x0,y0,x1,y1 in metres, got {text!r}')
    return vals


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='beams-plan', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    mp = sub.add_parser('map', help='single-instant CRLB maps of a scenario\'s layout')
    mp.add_argument('--scenario', type=Path, required=True)
    mp.add_argument('--grid-m', type=float, default=0.05)
    mp.add_argument('--json', action='store_true')
    mp.add_argument('--plot', type=Path, default=None)
    op = sub.add_parser('optimize', help='place beacons and receivers in a room')
    op.add_argument('--room', type=_room_size, required=True, help='WxH [m], e.g. 5x4')
    op.add_argument('--beacons', type=int, default=4)
    op.add_argument('--receivers', type=int, default=5)
    op.add_argument('--ceiling', type=float, default=3.0, help='receiver height [m]')
    op.add_argument('--keep-out', type=_rect, nargs='*', default=[], metavar='x0,y0,x1,y1')
    op.add_argument('--margin', type=float, default=0.3, help='wall band the robot does not '
                    'drive in [m]')
    op.add_argument('--objective', choices=OBJECTIVES, default=PlanConfig.objective,
                    help='what is minimised over the usable area: mean | p95 | max of the '
                    'single-instant fused std, or running-mean | running-p95 of the steady-state '
                    'running bound (the posterior CRLB of a robot driving there)')
    op.add_argument('--speed', type=float, default=PlanConfig.speed_mps,
                    help='robot speed [m/s] of the running bound and the written scenarios')
    op.add_argument('--min-ci', type=int, default=2, help='receivers above the IR-LPS '
                    'threshold required at every usable point (with >= 2 receivers; 2: a range '
                    'difference everywhere, 3: an IR-LPS-only 2-D fix)')
    op.add_argument('--grid-m', type=float, default=0.1, help='evaluation grid [m]')
    op.add_argument('--starts', type=int, default=3)
    op.add_argument('--max-evals', type=int, default=1500)
    op.add_argument('--out', type=Path, required=True)
    op.add_argument('--seed', type=int, default=0)
    op.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    from interfaces_py.errors import ConfigError

    if args.command == 'map':
        try:
            sc = load_scenario(args.scenario)
            m = accuracy_map(sc, args.grid_m)
        except (ConfigError, ValueError) as exc:
            print(f'beams-plan: {exc}', file=sys.stderr)
            return 2
        if args.plot:
            plot_map(m, sc, args.plot)
        if args.json:
            print(json.dumps(map_json(m)))
        else:
            for key in ('beams', 'irlps', 'fused'):
                st = statistics(getattr(m.bounds, key))
                print(f'{sc.name}: {key:5s} position std mean {_mm(st["mean"])} mm, p95 '
                      f'{_mm(st["p95"])} mm, max {_mm(st["max"])} mm, undetermined on '
                      f'{st["undetermined"]:.0%} of the table')
        return 0
    try:
        room = Room(args.room[0], args.room[1], args.ceiling, args.margin, tuple(args.keep_out))
        config = PlanConfig(n_beacons=args.beacons, n_receivers=args.receivers,
                            objective=args.objective, min_ci=args.min_ci, grid_m=args.grid_m,
                            seed=args.seed, starts=args.starts, max_evals=args.max_evals,
                            speed_mps=args.speed)
        plan = plan_layout(room, config, args.out)
    except ValueError as exc:
        print(f'beams-plan: {exc}', file=sys.stderr)
        return 2
    doc = plan.to_json()
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        p, b = doc['predicted_position_std_m'], doc['baseline']['predicted_position_std_m']
        print(f'planned : mean {_mm(p["mean"])} mm, p95 {_mm(p["p95"])} mm, max {_mm(p["max"])} '
              f'mm, constraints {"met" if doc["constraints"]["met"] else "NOT met"}')
        print(f'baseline: mean {_mm(b["mean"])} mm, p95 {_mm(b["p95"])} mm, max {_mm(b["max"])} '
              f'mm, constraints {"met" if doc["baseline"]["constraints"]["met"] else "NOT met"}')
        p, b = doc['predicted_running_std_m'], doc['baseline']['predicted_running_std_m']
        print(f'running bound (steady state): planned mean {_mm(p["mean"])} mm, p95 '
              f'{_mm(p["p95"])} mm; baseline mean {_mm(b["mean"])} mm, p95 {_mm(b["p95"])} mm '
              f'(objective {doc["objective"]})')
        print('written: ' + ', '.join(doc['files'].values()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
