"""Eq. (1)-(2): the radiometric link and the lens arrangement, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlps_receivers.hardware import HardwareParams
from irlps_receivers.radiometry import lens_arrangement, link_geometry, photocurrent_rms


def test_lens_arrangement_table_one():
    # f' = 25, s' = 15 mm: s = 25*15/10 = 37.5 mm, beta = 15/37.5 = 0.4, A_s* = 5.1/0.16 =
    # 31.875 mm^2; FOV*/2 = atan((2.2583*25 + 30*(25-15)) / (625 - 10*25)) = atan(0.95057) =
    # 43.548 deg (L = sqrt(5.1) mm, R_l = 30 mm).
    o = lens_arrangement(HardwareParams())
    assert math.isclose(o.object_distance_m, 37.5e-3)
    assert math.isclose(o.beta, 0.4)
    assert math.isclose(o.area_m2, 31.875e-6)
    assert math.isclose(math.degrees(o.fov_half_angle_rad), 43.54789, rel_tol=1e-6)


def test_lens_arrangement_nominal_30_20():
    # s = 30*20/10 = 60 mm, beta = 1/3, A_s* = 9 A_s = 45.9 mm^2;
    # FOV*/2 = atan((2.2583*30 + 30*10) / (900 - 300)) = atan(0.61293) = 31.505 deg.
    o = lens_arrangement(HardwareParams(lens_focal_length_mm=30.0, lens_detector_distance_mm=20.0))
    assert math.isclose(o.beta, 1.0 / 3.0)
    assert math.isclose(o.area_m2, 45.9e-6)
    assert math.isclose(math.degrees(o.fov_half_angle_rad), 31.50479, rel_tol=1e-6)


def test_no_lens_and_fov_cap():
    o = lens_arrangement(HardwareParams(lens_enabled=False))
    assert o.area_m2 == pytest.approx(5.1e-6) and math.degrees(o.fov_half_angle_rad) == \
        pytest.approx(60.0)
    # A huge lens radius would give atan(...) > 60 deg: capped at the detector's own +-60 deg.
    o = lens_arrangement(HardwareParams(lens_radius_mm=500.0))
    assert math.degrees(o.fov_half_angle_rad) == pytest.approx(60.0)


def test_photocurrent_overhead_and_off_axis():
    hw = HardwareParams()
    receivers = np.array([[0.0, 0.0, 3.0], [1.0, 0.0, 3.0]])
    # Directly below: D = 2.5 m, cos = 1: I = 0.55 * 0.080 * 31.875e-6 / 6.25 = 224.40 nA.
    # 1 m aside: D^2 = 7.25, cos(theta_e) = cos(theta_r) = 2.5/sqrt(7.25) = 0.928477:
    # I = 0.55 * 0.080 * 31.875e-6 * 0.862069 / 7.25 = 166.766 nA.
    i = photocurrent_rms(hw, [[0.0, 0.0, 0.5]], receivers)
    assert i.shape == (1, 2)
    assert i[0, 0] == pytest.approx(224.40e-9, rel=1e-9)
    assert i[0, 1] == pytest.approx(166.7658e-9, rel=1e-6)


def test_lambertian_order_and_fov_window():
    receivers = np.array([[1.0, 0.0, 3.0]])
    emitter = [[0.0, 0.0, 0.5]]
    i1 = photocurrent_rms(HardwareParams(), emitter, receivers)[0, 0]
    i3 = photocurrent_rms(HardwareParams(emitter_lambertian_order=3.0), emitter, receivers)[0, 0]
    assert i3 / i1 == pytest.approx(0.928477 ** 2, rel=1e-5)       # cos^n: two more cosines
    # At 2.5 m height the FOV* of 43.55 deg reaches 2.5 tan(43.55 deg) = 2.377 m aside.
    inside = photocurrent_rms(HardwareParams(), [[2.37, 0.0, 0.5]], [[0.0, 0.0, 3.0]])
    outside = photocurrent_rms(HardwareParams(), [[2.39, 0.0, 0.5]], [[0.0, 0.0, 3.0]])
    assert inside[0, 0] > 0 and outside[0, 0] == 0.0
    # An emitter above the receiver plane (behind the Lambertian source's hemisphere) gets nothing.
    assert photocurrent_rms(HardwareParams(), [[0.0, 0.0, 3.5]], [[0.0, 0.0, 3.0]])[0, 0] == 0.0


def test_vectorised_shapes_and_geometry():
    emitters = np.column_stack([np.linspace(0, 1, 7), np.zeros(7), np.full(7, 0.5)])
    receivers = np.array([[0.0, 0.0, 3.0], [3.0, 0.0, 3.0], [0.0, 3.0, 3.0]])
    d, ce, cr = link_geometry(emitters, receivers)
    assert d.shape == ce.shape == cr.shape == (7, 3)
    np.testing.assert_allclose(d[0], [2.5, math.hypot(3.0, 2.5), math.hypot(3.0, 2.5)])
    np.testing.assert_allclose(ce, cr)            # level emitter, level receivers: same angle
    i = photocurrent_rms(HardwareParams(), emitters, receivers)
    assert i.shape == (7, 3)
    for m in range(7):                             # vectorised == one position at a time
        np.testing.assert_allclose(i[m], photocurrent_rms(HardwareParams(), emitters[m],
                                                           receivers)[0])
