"""Random sites: valid scenarios of rooms we did not build the system on, and what each allows.

Users never run our default scenario. ``random_site(seed)`` draws a room the way a user's room
differs from ours: its size, the number, ids, code assignment and positions of its beacons, the
IR-LPS receivers (none to eight, on any ceiling), the sensors' mounting offsets, the start heading,
the speed and the odometry quality. Each draw is a plain scenario document that
``interfaces_py.scenario.load_scenario`` accepts, deterministic for a seed.

``analyse_site`` says what the site allows along its trajectory, from the sensor models (no
simulation): how many beacons are within the turret's range at each point, and the Cramér–Rao
bound of the position from one revolution of bearings there (``localization.bounds``), which
goes to infinity on the circle through the beacons. A site whose every trajectory point sees at
least three beacons in range with a bounded single-revolution error is *well posed*: there the
localization must reach the centimetre; elsewhere it must say what it lacks and keep its
covariance honest.

``beams-site generate --seed K [--out FILE]`` writes one; ``beams-site analyse FILE`` prints the
analysis (``--json`` for scripts).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from beams_beacons.codes import MAX_BURST_S, beams_code
from beams_sensor.turret import BIT_PERIOD_S, ReceiverModel
from beams_sensor.variance import bearing_variance
from interfaces_py.scenario import Scenario, load_scenario
from localization.bounds import WEAK_REVOLUTION_STD_M, bearing_information, position_std


@dataclass(frozen=True)
class SiteLimits:
    """The ranges a random site is drawn from (metres, seconds, radians unless named)."""

    room_x_m: tuple[float, float] = (2.0, 8.0)
    room_y_m: tuple[float, float] = (2.0, 6.0)
    beacons: tuple[int, int] = (3, 8)
    beacon_wall_distance_m: float = 0.1      # beacons on the walls or up to this far outside
    receivers: tuple[int, int] = (0, 8)
    ceiling_m: tuple[float, float] = (2.4, 4.0)
    max_offset_m: float = 0.15               # turret and emitter offsets on base_link
    emitter_height_m: tuple[float, float] = (0.3, 0.6)
    speed_mps: tuple[float, float] = (0.2, 1.0)
    odometry_std_per_m: tuple[float, float] = (0.005, 0.03)
    max_wheel_radius_error: float = 0.01
    waypoints: tuple[int, int] = (4, 7)
    wall_clearance_m: float = 0.4            # the robot's path keeps this far from the walls


def _max_codes(bit_period_s: float) -> int:
    """Largest Nc whose longest burst (2·Nc − 1 bits) fits the receiver's 500 us limit."""
    return int((MAX_BURST_S / bit_period_s + 1) // 2)


def _spread(rng: np.random.Generator, n: int, draw, min_gap: float, tries: int = 200) -> list:
    """n points from ``draw()`` at least ``min_gap`` apart (fewer if the space is too small)."""
    out: list = []
    for _ in range(tries * n):
        if len(out) == n:
            break
        p = draw()
        if all(math.dist(p, q) >= min_gap for q in out):
            out.append(p)
    return out


def random_site(seed: int, limits: SiteLimits = SiteLimits()) -> dict:
    """A valid scenario document (a dict, as YAML would give it) drawn from ``limits``."""
    rng = np.random.default_rng(seed)
    L = limits
    w = round(float(rng.uniform(*L.room_x_m)), 2)
    h = round(float(rng.uniform(*L.room_y_m)), 2)
    perimeter = 2 * (w + h)

    def wall_point() -> tuple[float, float]:
        u = rng.uniform(0, perimeter)
        out = rng.uniform(0, L.beacon_wall_distance_m)
        if u < w:
            return (u, -out)
        if u < w + h:
            return (w + out, u - w)
        if u < 2 * w + h:
            return (2 * w + h - u, h + out)
        return (-out, perimeter - u)

    n_beacons = int(rng.integers(L.beacons[0], L.beacons[1] + 1))
    n_codes = int(rng.integers(n_beacons, max(n_beacons, _max_codes(BIT_PERIOD_S)) + 1))
    ids = rng.choice(1000, size=n_beacons, replace=False)
    code_index = rng.choice(np.arange(1, n_codes + 1), size=n_beacons, replace=False)
    beacon_xy = _spread(rng, n_beacons, wall_point, min_gap=0.5)
    beacons = [{'id': int(i), 'x': round(p[0], 3), 'y': round(p[1], 3), 'code_index': int(c)}
               for i, p, c in zip(ids, beacon_xy, code_index)]

    n_rx = int(rng.integers(L.receivers[0], L.receivers[1] + 1))
    ceiling = round(float(rng.uniform(*L.ceiling_m)), 2)
    rx_ids = rng.choice(1000, size=n_rx, replace=False)
    rx_xy = _spread(rng, n_rx, lambda: (rng.uniform(0, w), rng.uniform(0, h)), min_gap=0.5)
    receivers = [{'id': int(i), 'x': round(p[0], 3), 'y': round(p[1], 3), 'z': ceiling}
                 for i, p in zip(rx_ids, rx_xy)]

    def offset() -> tuple[float, float]:
        r = L.max_offset_m * math.sqrt(rng.uniform())
        a = rng.uniform(-math.pi, math.pi)
        return (round(r * math.cos(a), 4), round(r * math.sin(a), 4))

    tx, ty = offset()
    ex, ey = offset()
    ez = round(float(rng.uniform(*L.emitter_height_m)), 3)
    c = L.wall_clearance_m
    n_wp = int(rng.integers(L.waypoints[0], L.waypoints[1] + 1))
    wps = _spread(rng, n_wp, lambda: (rng.uniform(c, w - c), rng.uniform(c, h - c)),
                  min_gap=min(0.6, 0.3 * min(w, h)))
    waypoints = [[round(p[0], 3), round(p[1], 3)] for p in wps]
    lo, hi = L.odometry_std_per_m
    return {
        'name': f'random_site_{seed}',
        'table': {'x_min': 0.0, 'x_max': w, 'y_min': 0.0, 'y_max': h},
        'beams': {'n_codes': n_codes},
        'beacons': beacons,
        'receivers': receivers,
        'robot': {'initial_pose': {'x': waypoints[0][0], 'y': waypoints[0][1],
                                   'yaw': round(float(rng.uniform(-math.pi, math.pi)), 4)},
                  'turret_offset': {'x': tx, 'y': ty},
                  'emitter_offset': {'x': ex, 'y': ey, 'z': ez}},
        'trajectory': {'speed_mps': round(float(rng.uniform(*L.speed_mps)), 3), 'loop': True,
                       'waypoints': waypoints},
        'noise': {'odometry': {
            'linear_std_per_m': round(float(rng.uniform(lo, hi)), 4),
            'angular_std_per_rad': round(float(rng.uniform(lo, hi)), 4),
            'angular_std_per_m': round(float(rng.uniform(lo, hi)) / 2, 4),
            'wheel_radius_error': round(float(rng.uniform(-1, 1)) * L.max_wheel_radius_error, 4),
        }},
    }


def seed_list(text: str) -> list[int]:
    """Site seeds written as ranges and single values: '0-11', '3,7,20', '0-4,9'."""
    out: list[int] = []
    for part in text.split(','):
        lo, _, hi = part.partition('-')
        out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return out


def write_site(doc: dict, path: str | Path) -> Path:
    """Write a scenario document as YAML (with a header saying where it came from)."""
    path = Path(path)
    path.write_text(f'# {doc.get("name", "site")}: generated by beams_system.sites\n'
                    + yaml.safe_dump(doc, sort_keys=False))
    return path


# ---- analysis --------------------------------------------------------------------------------

# A beacon is "in range" while its angular window holds one whole code period plus this margin
# [bits] (the decoder needs a gap-burst-gap inside the window, at any phase of the code).
RANGE_MARGIN_BITS = 6.0


@dataclass(frozen=True)
class SiteAnalysis:
    """What a site allows along its trajectory (see the module doc)."""

    name: str
    points: int                      # trajectory samples analysed
    min_beacons_in_range: int        # over the samples
    worst_revolution_std_m: float    # largest single-revolution CRLB over the samples (inf: none)
    beacon_range_m: dict[int, float]   # per beacon id: the distance up to which it is in range
    irlps: bool                      # at least two receivers
    well_posed: bool                 # >= 3 beacons in range and a bounded revolution everywhere
    lacks: str                       # what a not well-posed site lacks ('' when well posed)


def trajectory_samples(sc: Scenario, step_m: float = 0.05) -> np.ndarray:
    """(N, 2) points every ``step_m`` along the trajectory polyline (closed when it loops)."""
    wps = np.array(sc.trajectory.waypoints, dtype=float)
    if sc.trajectory.loop:
        wps = np.vstack([wps, wps[:1]])
    out = [wps[:1]]
    for a, b in zip(wps[:-1], wps[1:]):
        n = max(1, int(math.ceil(math.dist(a, b) / step_m)))
        u = np.arange(1, n + 1)[:, None] / n
        out.append(a + u * (b - a))
    return np.vstack(out)


def beacon_range(code_index: int, n_codes: int, power_w_sr: float, bit_period_s: float,
                 receiver: ReceiverModel = ReceiverModel()) -> tuple[float, float]:
    """One beacon emitting C_code_index of an n_codes family: the distance [m] up to which the
    turret sees it (its window holds a whole code plus RANGE_MARGIN_BITS) and its bearing
    variance [rad²] (the sensor's model)."""
    phi_bit = 2 * math.pi * bit_period_s * 625_000.0 / 62_400   # angle of one bit [rad]
    code = beams_code(code_index, n_codes)
    return (receiver.max_range(power_w_sr, (len(code) + RANGE_MARGIN_BITS) * phi_bit),
            bearing_variance(code, receiver, bit_period_s=bit_period_s))


def beacon_ranges(sc: Scenario, receiver: ReceiverModel = ReceiverModel()
                  ) -> tuple[dict[int, float], dict[int, float]]:
    """Per beacon id: :func:`beacon_range` (its range [m] and bearing variance [rad²])."""
    ranges, variances = {}, {}
    for b in sc.beacons:
        ranges[b.id], variances[b.id] = beacon_range(b.code_index, sc.n_codes, b.power_w_sr,
                                                     sc.bit_period_s, receiver)
    return ranges, variances


def point_geometry(sc: Scenario, points, receiver: ReceiverModel = ReceiverModel()
                   ) -> tuple[np.ndarray, np.ndarray]:
    """For each (x, y) of ``points``: the number of beacons in range and the single-revolution
    position bound [m] (inf with fewer than 3), the worst over four headings (the heading moves
    the turret by its offset)."""
    ranges, variances = beacon_ranges(sc, receiver)
    t = sc.turret_offset
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    n_seen = np.zeros(len(pts), dtype=int)
    worst = np.full(len(pts), math.inf)
    for k, (x, y) in enumerate(pts):
        seen = [b for b in sc.beacons if math.dist((x, y), (b.x, b.y)) <= ranges[b.id]]
        n_seen[k] = len(seen)
        if len(seen) < 3:
            continue
        xy = [(b.x, b.y) for b in seen]
        v = [variances[b.id] for b in seen]
        worst[k] = max(position_std(bearing_information((x, y, yaw), xy, v, (t.x, t.y, 0.0)))
                       for yaw in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi))
    return n_seen, worst


def analyse_site(sc: Scenario, receiver: ReceiverModel = ReceiverModel(),
                 step_m: float = 0.05) -> SiteAnalysis:
    """The trajectory's beacon visibility and single-revolution CRLB (see the module doc)."""
    pts = trajectory_samples(sc, step_m)
    n_seen, worst_std = point_geometry(sc, pts, receiver)
    min_seen, worst = int(n_seen.min()), float(worst_std.max())
    lacks = []
    if min_seen < 3:
        lacks.append(f'{min_seen} beacon(s) in range at worst')
    elif worst > WEAK_REVOLUTION_STD_M:
        lacks.append(f'a revolution bound of {worst * 1e3:.1f} mm at worst (near the beacons\' '
                     f'circle)')
    return SiteAnalysis(sc.name, len(pts), min_seen, worst, beacon_ranges(sc, receiver)[0],
                        len(sc.receivers) >= 2, not lacks, '; '.join(lacks))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='beams-site', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    gen = sub.add_parser('generate', help='write a random valid scenario')
    gen.add_argument('--seed', type=int, required=True)
    gen.add_argument('--out', type=Path, default=None, help='YAML file (default: stdout)')
    ana = sub.add_parser('analyse', help='what a scenario allows along its trajectory')
    ana.add_argument('scenario', type=Path)
    ana.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    from interfaces_py.errors import ConfigError

    if args.command == 'generate':
        doc = random_site(args.seed)
        if args.out is None:
            sys.stdout.write(yaml.safe_dump(doc, sort_keys=False))
        else:
            write_site(doc, args.out)
            load_scenario(args.out)          # what we write must load
            print(f'{args.out}: {doc["name"]}')
        return 0
    try:
        a = analyse_site(load_scenario(args.scenario))
    except ConfigError as exc:
        print(f'beams-site: {exc}', file=sys.stderr)
        return 2
    if args.json:
        d = asdict(a)
        d['worst_revolution_std_m'] = None if math.isinf(a.worst_revolution_std_m) \
            else a.worst_revolution_std_m
        print(json.dumps(d, indent=2))
    else:
        print(f'{a.name}: {"well posed" if a.well_posed else "NOT well posed: " + a.lacks}; '
              f'beacons in range >= {a.min_beacons_in_range}, worst single-revolution bound '
              f'{a.worst_revolution_std_m * 1e3:.2f} mm, IR-LPS {"yes" if a.irlps else "no"}; '
              f'ranges: ' + ', '.join(f'{i}: {r:.1f} m' for i, r in a.beacon_range_m.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
