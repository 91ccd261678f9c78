"""What the receivers node no longer computes itself (irlps_receivers.measurement): the F4 input
over a slot, the lagged truth, and SlottedCell's slot walk (waits, misses, readouts). Pure
logic, no ROS."""

from __future__ import annotations

import numpy as np
import pytest

from interfaces_py.pose_history import PoseHistory
from irlps_receivers.cell import ReceiverCell, square_cell
from irlps_receivers.hardware import HardwareParams
from irlps_receivers.measurement import (BLACKED_OUT, MEASURED, NO_POSE, NO_POSE_BEFORE_READOUT,
                                         POSE_LATE, SlottedCell, dpoa_records, lagged_truth,
                                         slot_samples)
from irlps_receivers.slots import SharedF4, SlotPlan

HW = HardwareParams()
RECEIVERS = square_cell((1.5, 1.0), 3.0, 3.0)
IDS = np.array([1, 2, 3, 4, 5], dtype=np.uint32)


def test_slot_samples_over_a_slot_and_for_a_fresh_robot():
    tr = PoseHistory(10.0, angle=None)
    for t in (0.95, 1.02, 1.06, 1.12):
        tr.add(t, [t, 0.0, 0.5])
    times, pos, p_m, fresh = slot_samples(tr, 1.0, 1.099)
    np.testing.assert_allclose(times, [1.0, 1.02, 1.06, 1.099])
    np.testing.assert_allclose(pos[:, 0], times)          # x = t: interpolated at both ends
    np.testing.assert_allclose(p_m, [1.099, 0.0, 0.5])
    assert not fresh
    # poses start inside the slot: the input runs from the first of them
    tr2 = PoseHistory(10.0, angle=None)
    for t in (1.03, 1.08, 1.12):
        tr2.add(t, [t, 0.0, 0.5])
    times, pos, _, fresh = slot_samples(tr2, 1.0, 1.099)
    assert fresh
    np.testing.assert_allclose(times, [1.03, 1.08, 1.099])
    # the readout on the first sample itself: one sample
    tr3 = PoseHistory(10.0, angle=None)
    tr3.add(1.099, [1.0, 0.0, 0.5])
    tr3.add(1.2, [1.0, 0.0, 0.5])
    times, _, _, fresh = slot_samples(tr3, 1.0, 1.099)
    assert fresh and times.tolist() == [1.099]
    assert slot_samples(tr3, 0.8, 0.899) is None           # no pose at the readout


def test_lagged_truth_is_relative_to_the_main_receiver():
    cell = ReceiverCell(HW, RECEIVERS)
    state = cell.evaluate([1.4, 0.9, 0.5])
    main = state.main_index[0]
    ranges = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(lagged_truth(ranges, state)[0], ranges - ranges[main])
    dark = cell.evaluate([50.0, 50.0, 0.5])                # no receiver sees it: no main
    assert dark.main_index[0] < 0 and lagged_truth(ranges, dark) is None


def _cell(plan, seed=3, **kw):
    return SlottedCell(ReceiverCell(HW, RECEIVERS), IDS, np.random.default_rng(seed), plan,
                       pose_timeout_s=1.0, pose_wait_s=0.25, **kw)


def test_slots_are_read_in_order_with_the_slot_time_and_stamp():
    plan = SlotPlan(0.1, ('/r1', '/r2'))
    sc = _cell(plan)
    assert sc.process(1.05) == []               # starts at the next whole slot (11)
    for t in np.arange(1.0, 1.5, 0.01):
        sc.tracks['/r1'].add(t, [1.0 + 0.1 * t, 0.9, 0.5])
        sc.tracks['/r2'].add(t, [2.0, 1.2 - 0.1 * t, 0.5])
    out = sc.process(1.45)
    assert [(r.k, r.robot, r.outcome) for r in out] == [
        (11, '/r2', MEASURED), (12, '/r1', MEASURED), (13, '/r2', MEASURED)]
    assert [r.stamp_ns for r in out] == [1_100_000_000, 1_200_000_000, 1_300_000_000]
    assert sc.slots_measured == 3
    for r in out:
        assert r.records['time'].tolist() == pytest.approx([plan.settle_s] * len(r.records))
        assert set(r.records['reference_id']) == {IDS[r.state.main_index[0]]}
    assert sc.process(1.45) == []               # done slots are not read twice


def test_a_slot_is_the_node_arithmetic_f4_then_draw():
    """One slot by hand: the F4 on the receivers' ranges over the slot, truth relative to the
    main receiver, eq. (14) drawn from the same generator."""
    plan = SlotPlan(0.1, ('/r1',))
    sc = _cell(plan, seed=7)
    sc.process(0.95)
    for t in np.arange(0.9, 1.2, 0.02):
        sc.tracks['/r1'].add(t, [1.0 + 0.3 * t, 0.9, 0.5])
    [r] = sc.process(1.1)
    assert r.k == 10 and r.outcome == MEASURED
    cell = ReceiverCell(HW, RECEIVERS)
    times, pos, p_m, _ = slot_samples(sc.tracks['/r1'], 1.0, plan.measure_time(10))
    state = cell.evaluate(p_m)
    ranges = np.linalg.norm(pos[:, None, :] - RECEIVERS[None, :, :], axis=2)
    truth = lagged_truth(SharedF4(HW.f4_cutoff_hz).measure(1.0, times, ranges), state)
    est = cell.draw_dpoa(state, np.random.default_rng(7), truth)[0]
    expected = dpoa_records(cell, state, est, IDS, plan.settle_s)
    np.testing.assert_array_equal(r.records, expected)


def test_missing_late_and_stale_poses():
    plan = SlotPlan(0.1, ('/r1',))
    sc = _cell(plan)
    sc.process(0.95)                            # slot 10 next, read at 1.099
    sc.tracks['/r1'].add(1.0, [1.0, 1.0, 0.5])
    assert sc.process(1.2) == []                # its pose may still come: wait (0.25 s)
    [r] = sc.process(1.36)
    assert (r.k, r.outcome) == (10, POSE_LATE)
    [r] = sc.process(2.5)[-1:]                  # far behind: stale (> pose_timeout_s)
    assert r.outcome == NO_POSE
    # a pose only after the readout instant: no pose before the readout
    sc2 = _cell(plan)
    sc2.process(0.95)
    sc2.tracks['/r1'].add(1.15, [1.0, 1.0, 0.5])
    [r] = sc2.process(1.15)
    assert r.outcome == NO_POSE_BEFORE_READOUT and sc2.slots_measured == 0


def test_blackout_runs_the_f4_and_draws_nothing():
    plan = SlotPlan(0.1, ('/r1',))
    sc = _cell(plan)
    sc.process(0.95)
    for t in np.arange(0.9, 1.2, 0.02):
        sc.tracks['/r1'].add(t, [1.2, 0.9, 0.5])
    state_before = sc.rng.bit_generator.state
    [r] = sc.process(1.1, blackout=True)
    assert r.outcome == BLACKED_OUT and r.records is None and r.state is not None
    assert sc.slots_measured == 1 and sc.rng.bit_generator.state == state_before
