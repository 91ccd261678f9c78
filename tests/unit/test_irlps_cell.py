"""The cell model used by the node and the localization: per-receiver signal, main receiver,
pairs and their covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlps_receivers import dpoa
from irlps_receivers.cell import ReceiverCell, square_cell
from irlps_receivers.coverage import coverage_map
from irlps_receivers.hardware import HardwareParams

HW = HardwareParams()
RECEIVERS = square_cell((1.5, 1.0), 3.0, 3.0)


def test_square_cell_layout():
    np.testing.assert_allclose(RECEIVERS, [[0, -0.5, 3], [3, -0.5, 3], [3, 2.5, 3], [0, 2.5, 3],
                                           [1.5, 1.0, 3]])
    with pytest.raises(ValueError, match='side_m'):
        square_cell((0, 0), -1.0)
    with pytest.raises(ValueError, match='receivers'):
        ReceiverCell(HW, np.zeros((2, 2)))


def test_state_at_the_cell_centre():
    cell = ReceiverCell(HW, RECEIVERS)
    s = cell.evaluate([1.5, 1.0, 0.5])
    # Overhead: 224.40 nA; corners: D^2 = 2.25 + 2.25 + 6.25 = 10.75, cos = 2.5/sqrt(10.75) =
    # 0.762493: I = 0.55 * 0.08 * 31.875e-6 * 0.581396 / 10.75 = 75.852 nA (above 64.85 nA).
    np.testing.assert_allclose(s.photocurrent_a[0], [75.852e-9] * 4 + [224.40e-9], rtol=1e-4)
    assert s.coverage_index[0] == 5 and s.main_index[0] == 4
    np.testing.assert_array_equal(s.pair_mask[0], [True] * 4 + [False])
    # Range differences: sqrt(10.75) - 2.5 = 0.778719 m for every corner.
    np.testing.assert_allclose(s.range_difference_m[0, :4], math.sqrt(10.75) - 2.5)
    np.testing.assert_allclose(s.true_phase_rad[0, :4],
                               dpoa.range_to_phase(math.sqrt(10.75) - 2.5, 4e6))
    # Variances: (1/SNR_i + 1/SNR_PLL) k^2 with k = 11.928363 m/rad; the reference part alone.
    k = HW.metres_per_radian
    snr = 10 ** (s.snr_eff_db[0, :4] / 10)
    ref = 10 ** (-s.snr_pll_db[0] / 10)
    np.testing.assert_allclose(s.range_difference_var_m2[0, :4], (1 / snr + ref) * k * k)
    assert s.reference_var_m2[0] == pytest.approx(ref * k * k)
    assert np.isnan(s.range_difference_var_m2[0, 4])


def test_only_receivers_above_threshold_pair_with_the_best_signal():
    cell = ReceiverCell(HW, RECEIVERS)
    s = cell.evaluate([[0.3, 0.0, 0.5], [2.9, 2.4, 0.5], [10.0, 10.0, 0.5]])
    for m in range(3):
        above = np.flatnonzero(s.above_threshold[m])
        assert s.coverage_index[m] == above.size
        if above.size:
            best = above[np.argmax(s.photocurrent_a[m, above])]
            assert s.main_index[m] == best
            np.testing.assert_array_equal(np.flatnonzero(s.pair_mask[m]),
                                          [i for i in above if i != best])
    assert s.main_index[0] == 0 and s.main_index[1] == 2      # the nearest corner wins
    assert s.main_index[2] == -1 and s.coverage_index[2] == 0  # far outside: nothing
    assert not s.pair_mask[2].any() and np.isnan(s.reference_var_m2[2])


def test_pair_covariance_structure():
    s = ReceiverCell(HW, RECEIVERS).evaluate([1.4, 0.9, 0.5])
    idx, cov = s.pair_covariance(0)
    assert idx.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(np.diag(cov), s.range_difference_var_m2[0, idx])
    off = cov[~np.eye(4, dtype=bool)]
    np.testing.assert_allclose(off, s.reference_var_m2[0])   # R_ij = sigma_ref^2 k^2


def test_drawn_dpoas_follow_the_published_covariance():
    cell = ReceiverCell(HW, RECEIVERS)
    m = 20000
    s = cell.evaluate(np.tile([1.4, 0.9, 0.5], (m, 1)))
    est = cell.draw_dpoa(s, np.random.default_rng(3)) * HW.metres_per_radian
    err = est[:, :4] - s.range_difference_m[:, :4]
    bias = dpoa.systematic_error(s.true_phase_rad[0, :4], cell.errors) * HW.metres_per_radian
    np.testing.assert_allclose(err.mean(axis=0), bias,
                               atol=4 * math.sqrt(s.range_difference_var_m2[0, :4].max() / m))
    _, cov = s.pair_covariance(0)
    sample = np.cov(err.T)
    # Variances: the sample variance of 20000 draws has a relative standard error sqrt(2/m) = 1 %.
    np.testing.assert_allclose(np.diag(sample), np.diag(cov), rtol=0.05)
    # Covariances (the shared PLL part, ~5 % of a variance here): the mean of the 6 off-diagonal
    # terms within 4 standard errors, sqrt(var_i var_j / m) / sqrt(6) each.
    off = ~np.eye(4, dtype=bool)
    se = math.sqrt(np.mean(np.outer(np.diag(cov), np.diag(cov))[off]) / m / 6)
    assert abs(sample[off].mean() - cov[0, 1]) < 4 * se
    assert cov[0, 1] > 4 * se                     # the test can tell a shared part from none
    assert np.all(np.isnan(est[:, 4]))


def test_lagged_truth_replaces_geometry():
    cell = ReceiverCell(HW, RECEIVERS)
    s = cell.evaluate([1.5, 1.0, 0.5])
    shifted = np.where(s.pair_mask, s.range_difference_m + 0.05, np.nan)
    est = cell.draw_dpoa(s, np.random.default_rng(0), shifted) * HW.metres_per_radian
    assert np.all(np.abs(est[0, :4] - shifted[0, :4]) < 0.05)   # 5 sigma around the new truth


def test_fixed_main_receiver_is_the_centre_wherever_it_is_above_threshold():
    """Section VII: "the main RP is the one placed in the center of the BLC". With
    main_receiver = 4 (RP5) the pairs are i vs RP5 wherever RP5 is above threshold, even where a
    corner receives more; where RP5 is below threshold its PLL cannot track: best signal."""
    best = ReceiverCell(HW, RECEIVERS)
    centre = ReceiverCell(HW, RECEIVERS, main_receiver=4)
    pts = [[0.3, 0.0, 0.5], [1.5, 1.0, 0.5], [-0.4, -0.9, 0.5]]
    b, c = best.evaluate(pts), centre.evaluate(pts)
    assert b.main_index.tolist()[:2] == [0, 4] and c.main_index.tolist()[:2] == [4, 4]
    assert b.photocurrent_a[0, 0] > b.photocurrent_a[0, 4] and c.above_threshold[0, 4]
    np.testing.assert_array_equal(c.pair_mask[0], c.above_threshold[0] & (np.arange(5) != 4))
    np.testing.assert_allclose(c.range_difference_m[0, 0], c.ranges_m[0, 0] - c.ranges_m[0, 4])
    assert c.snr_pll_db[0] < b.snr_pll_db[0]                  # RP5 is the weaker signal there
    # Outside RP5's coverage (beyond the corner): the best signal, as without the option.
    assert not c.above_threshold[2, 4] and c.main_index[2] == b.main_index[2] >= 0
    # The CI does not depend on the main receiver; the coverage map follows the same rule.
    np.testing.assert_array_equal(b.coverage_index, c.coverage_index)
    cmap = coverage_map(HW, RECEIVERS, emitter_height_m=0.5, grid_m=0.05)
    cmap5 = coverage_map(HW, RECEIVERS, emitter_height_m=0.5, grid_m=0.05, main_receiver=4)
    rp5 = ReceiverCell(HW, RECEIVERS).evaluate(
        np.column_stack([*(a.ravel() for a in np.meshgrid(*cmap.centres())),
                         np.full(cmap.ci.size, 0.5)])).above_threshold[:, 4]
    assert cmap5.main_area_m2()[4] == pytest.approx(rp5.sum() * 0.05 ** 2)
    assert cmap5.main_area_m2()[4] > cmap.main_area_m2()[4]
    for bad in (5, -1, 1.0, True):
        with pytest.raises(ValueError, match='main_receiver'):
            ReceiverCell(HW, RECEIVERS, main_receiver=bad)


@pytest.mark.parametrize('main_receiver', [None, 4, 0])
def test_one_emitter_path_equals_the_vectorised_one(main_receiver):
    """evaluate at one emitter (Python floats receiver by receiver) gives the vectorised path's
    state: the same equations; log10 and powers of Python and numpy may differ in the last bit,
    hence 1e-12 relative on the floats (the decisions: masks, main receiver, CI exactly).
    Positions inside, at the edge of and beyond the cell, and tilted receivers."""
    rng = np.random.default_rng(3)
    tilted = np.array([[0.1, 0.0, -1.0], [0.0, -0.2, -1.0], [0.0, 0.0, -1.0], [0.3, 0.1, -1.0],
                       [0.0, 0.0, -1.0]])
    tilted /= np.linalg.norm(tilted, axis=1)[:, None]
    for normals in (None, tilted):
        cell = ReceiverCell(HW, RECEIVERS, receiver_normals=normals, main_receiver=main_receiver)
        points = np.column_stack([rng.uniform(-2.0, 5.0, 300), rng.uniform(-2.5, 4.5, 300),
                                  rng.uniform(0.0, 1.0, 300)])
        points[:3] = [[1.5, 1.0, 0.5], RECEIVERS[4], [40.0, 0.0, 0.3]]   # centre, at RP5, far
        for p in points:
            one = cell.evaluate(p)
            ref = cell.evaluate(np.vstack([p, p]))          # M = 2: the vectorised path
            for name in ('above_threshold', 'coverage_index', 'main_index', 'pair_mask'):
                np.testing.assert_array_equal(getattr(one, name)[0], getattr(ref, name)[0])
            for name in ('emitters', 'ranges_m', 'photocurrent_a', 'snr_eff_db', 'snr_pll_db',
                         'phase_std_rad', 'reference_phase_var_rad2', 'true_phase_rad',
                         'range_difference_m', 'range_difference_var_m2', 'reference_var_m2'):
                a, b = np.atleast_1d(getattr(one, name)[0]), np.atleast_1d(getattr(ref, name)[0])
                assert a.shape == b.shape and a.dtype == b.dtype, name
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=0, err_msg=name)


def test_one_epoch_draw_equals_simulate_batch():
    """draw_dpoa of one epoch (Python floats) gives dpoa.simulate_batch's DPOAs from the same
    generator state, with and without a lagged truth and hardware errors: the same draws;
    Python's and numpy's sin/cos/atan2 may differ in the last bit (1e-12 relative)."""
    from dataclasses import replace

    rng = np.random.default_rng(11)
    hw = replace(HW, gain_mismatch_delta_k=0.002, phase_offset_i_deg=0.3,
                 phase_offset_q_deg=-0.2)
    for cell in (ReceiverCell(HW, RECEIVERS), ReceiverCell(hw, RECEIVERS, main_receiver=4)):
        for _ in range(200):
            s = cell.evaluate([rng.uniform(-1, 4), rng.uniform(-1.5, 3.5), rng.uniform(0, 1)])
            truth = None if rng.uniform() < 0.5 else \
                s.range_difference_m + rng.normal(0.0, 0.01, s.range_difference_m.shape)
            seed = int(rng.integers(1 << 30))
            got = cell.draw_dpoa(s, np.random.default_rng(seed), truth)
            k = cell.hw.metres_per_radian
            tr = s.range_difference_m if truth is None else np.where(s.pair_mask, truth, np.nan)
            want = dpoa.simulate_batch(np.where(s.pair_mask, tr / k, 0.0),
                                       np.where(s.pair_mask, s.snr_eff_db, np.inf),
                                       np.where(np.isfinite(s.snr_pll_db), s.snr_pll_db, np.inf),
                                       cell.errors, np.random.default_rng(seed))
            want = np.where(s.pair_mask, want, np.nan)
            assert got.shape == want.shape
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
