"""Random sites: every draw is a valid scenario inside the issue's ranges, deterministic for a
seed; the analysis finds the beacons' circle and the turret's range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beams_beacons.codes import beams_code, validate_codes
from beams_system.sites import (SiteLimits, analyse_site, beacon_ranges, point_geometry,
                                random_site, write_site)
from interfaces_py.scenario import load_scenario
from localization.bounds import bearing_information, heading_std, position_std

N_SITES = 200


@pytest.fixture(scope='module')
def sites(tmp_path_factory):
    folder = tmp_path_factory.mktemp('sites')
    return [load_scenario(write_site(random_site(seed), folder / f's{seed}.yaml'))
            for seed in range(N_SITES)]


def test_every_generated_site_is_valid_and_inside_the_limits(sites):
    L = SiteLimits()
    n_rx = set()
    for sc in sites:
        x0, x1, y0, y1 = sc.table
        assert L.room_x_m[0] <= x1 - x0 <= L.room_x_m[1]
        assert L.room_y_m[0] <= y1 - y0 <= L.room_y_m[1]
        assert L.beacons[0] <= len(sc.beacons) <= L.beacons[1]
        n_rx.add(len(sc.receivers))
        for b in sc.beacons:     # on a wall or just outside it
            inside = x0 <= b.x <= x1 and y0 <= b.y <= y1
            wall = min(abs(b.x - x0), abs(b.x - x1), abs(b.y - y0), abs(b.y - y1))
            assert wall <= L.beacon_wall_distance_m + 1e-9
            assert inside or (x0 - 0.1 - 1e-9 <= b.x <= x1 + 0.1 + 1e-9)
        family = [beams_code(i, sc.n_codes) for i in range(1, sc.n_codes + 1)]
        assert validate_codes(family, sc.bit_period_s) == []
        for r in sc.receivers:
            assert L.ceiling_m[0] <= r.z <= L.ceiling_m[1] and x0 <= r.x <= x1
        for off in (sc.turret_offset, sc.emitter_offset):
            assert math.hypot(off.x, off.y) <= L.max_offset_m + 1e-9
        assert L.speed_mps[0] <= sc.trajectory.speed_mps <= L.speed_mps[1]
        odo = sc.noise['odometry']
        assert L.odometry_std_per_m[0] <= odo['linear_std_per_m'] <= L.odometry_std_per_m[1]
        assert abs(odo['wheel_radius_error']) <= L.max_wheel_radius_error
        for wx, wy in sc.trajectory.waypoints:
            assert x0 < wx < x1 and y0 < wy < y1
    # The draws cover the range, BeAMS-only sites and one-receiver sites included.
    assert {0, 1, 8} <= n_rx
    assert len({len(sc.beacons) for sc in sites}) == 6
    assert len({sc.beacons[0].id for sc in sites}) > 150     # arbitrary ids


def test_a_seed_gives_the_same_site():
    assert random_site(7) == random_site(7)
    assert random_site(7) != random_site(8)


def test_analysis_finds_the_circle_through_three_beacons(sites):
    worst = [analyse_site(sc) for sc in sites[:40]]
    three = [a for a, sc in zip(worst, sites) if len(sc.beacons) == 3]
    assert three and any(not a.well_posed for a in three)
    assert any(a.well_posed for a in worst)
    sc = sites[0]
    ranges, variances = beacon_ranges(sc)
    assert all(3.0 < r < 20.0 for r in ranges.values())
    assert all(0 < v < math.radians(0.2) ** 2 for v in variances.values())


def test_point_geometry_counts_beacons_in_range(sites):
    sc = sites[4]
    ranges, _ = beacon_ranges(sc)
    far = max(sc.beacons, key=lambda b: b.x)
    near = min(sc.beacons, key=lambda b: b.x)
    # A point farther than every range sees nothing.
    n, std = point_geometry(sc, [(far.x + 100.0, far.y)])
    assert n[0] == 0 and math.isinf(std[0])
    n, std = point_geometry(sc, [((near.x + far.x) / 2, sc.table[3] / 2)])
    assert n[0] >= 3 and np.isfinite(std[0])


def test_bearing_bound_is_singular_on_the_circle_and_matches_monte_carlo():
    r3 = math.sqrt(3) / 2
    beacons = np.array([(0.0, 1.0), (-r3, -0.5), (r3, -0.5)])      # on the unit circle
    var = math.radians(0.1) ** 2
    assert math.isinf(position_std(bearing_information((0.6, 0.8, 0.2), beacons, [var] * 3)))
    assert position_std(bearing_information((0.6, 0.75, 0.2), beacons, [var] * 3)) > 0.05
    # Off the circle, the bound is what a linearised least squares gives: simulate it.
    from localization.bearing_ls import bearing_model
    pose = np.array([0.2, -0.1, 0.4])
    h, H = bearing_model(pose, beacons, np.zeros(3))
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(4000):
        dz = rng.normal(0.0, math.sqrt(var), 3)
        errs.append(np.linalg.solve(H, dz))
    errs = np.array(errs)
    info = bearing_information(pose, beacons, [var] * 3)
    mc = math.sqrt(np.mean(errs[:, 0] ** 2 + errs[:, 1] ** 2))
    assert position_std(info) == pytest.approx(mc, rel=0.05)
    assert heading_std(info) == pytest.approx(math.sqrt(np.mean(errs[:, 2] ** 2)), rel=0.05)
