"""IR-LPS time slots (irlps_receivers.slots): the plan, the scheduler and the F4
shared by the robots taking turns on the cell. Pure logic, hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlps_receivers.slots import (SharedF4, SlotPlan, SlotScheduler,
                                   first_order_piecewise_linear, settle_residual)

TAU_32HZ = 1.0 / (2.0 * math.pi * 32.0)        # 4.97359 ms


def test_plan_geometry_and_rates():
    plan = SlotPlan(0.1, ('/r1', '/r2'))
    assert plan.n_slots == 2 and plan.cycle_s == pytest.approx(0.2)
    assert plan.rate_hz('/r1') == pytest.approx(5.0)        # 1 / (2 x 0.1 s)
    assert plan.rate_hz('/r3') == 0.0
    assert plan.index_at(1.05) == 10
    assert plan.bounds(10) == pytest.approx((1.0, 1.1))
    assert plan.robot_of(10) == '/r1' and plan.robot_of(11) == '/r2'
    assert plan.measure_time(10) == pytest.approx(1.099)    # slot end - 1 ms guard
    assert plan.settle_s == pytest.approx(0.099)
    # Stamps in integer nanoseconds: slot 17 970 000 000 of 0.1 s starts at 1 797 000 000 s.
    assert plan.start_ns(17_970_000_000) == 1_797_000_000 * 10 ** 9
    assert plan.start_ns(11) == 1_100_000_000
    # A robot listed twice per cycle gets twice the rate: 2 / (3 x 0.1 s) and 1 / 0.3 s.
    weighted = SlotPlan(0.1, ('/r1', '/r2', '/r1'))
    assert weighted.rate_hz('/r1') == pytest.approx(6.6667, rel=1e-4)
    assert weighted.rate_hz('/r2') == pytest.approx(3.3333, rel=1e-4)
    assert weighted.robots == ('/r1', '/r2')
    # An epoch shifts every slot: slot 0 starts at 0.03 s.
    assert SlotPlan(0.1, ('/a',), epoch_s=0.03).bounds(0) == pytest.approx((0.03, 0.13))


@pytest.mark.parametrize('kwargs, key', [
    ({'slot_s': 0.0, 'order': ('/r1',)}, 'slot_s'),
    ({'slot_s': -0.1, 'order': ('/r1',)}, 'slot_s'),
    ({'slot_s': math.nan, 'order': ('/r1',)}, 'slot_s'),
    ({'slot_s': 0.1, 'order': ()}, 'order'),
    ({'slot_s': 0.1, 'order': ('/r1', '')}, 'order'),
    ({'slot_s': 0.1, 'order': ('/r1',), 'guard_s': 0.1}, 'guard_s'),
    ({'slot_s': 0.1, 'order': ('/r1',), 'guard_s': -0.001}, 'guard_s'),
])
def test_plan_refuses_impossible_values(kwargs, key):
    with pytest.raises(ValueError, match=key):
        SlotPlan(**kwargs)


def test_scheduler_walks_the_slots_in_order():
    plan = SlotPlan(0.1, ('/r1', '/r2'))
    s = SlotScheduler(plan)
    # Started inside slot 10 ([1.0, 1.1)): that partial slot is not measured, slot 11 is next.
    assert s.pending(1.05) == []
    assert s.next_k == 11
    assert s.pending(1.1985) == []                  # slot 11 is read at 1.199 s
    assert s.pending(1.1995) == [11]
    assert s.pending(1.25) == [11]                  # still pending until done
    s.done(11)
    assert s.pending(1.25) == []
    assert s.pending(1.3995) == [12, 13]            # read at 1.299 and 1.399 s
    s.done(12)
    assert s.pending(1.3995) == [13]
    s.done(13)
    assert s.skipped == 0


def test_scheduler_drops_a_backlog_beyond_one_cycle():
    plan = SlotPlan(0.1, ('/r1', '/r2'))
    s = SlotScheduler(plan)
    s.start(1.2)                                    # slot 12 is the first
    # At 2.0 s the readouts of slots 12..19 have passed (t_m(19) = 1.999 s): 8 slots, only the
    # last cycle (2 slots) is kept, 6 are skipped.
    assert s.pending(2.0) == [18, 19]
    assert s.skipped == 6
    s.done(19)
    assert s.pending(2.0) == [] and s.next_k == 20


def test_scheduler_start_on_a_slot_boundary_takes_that_slot():
    s = SlotScheduler(SlotPlan(0.25, ('/a', '/b')))
    s.start(0.5)                                    # slot 2 starts exactly at 0.5 s
    assert s.next_k == 2


def test_first_order_filter_step_and_ramp():
    # Step of 1 from rest, read one tau later: 1 - e^-1 = 0.632121.
    y = first_order_piecewise_linear(np.array([0.0]), [0.0, TAU_32HZ], [[1.0], [1.0]], TAU_32HZ)
    assert y[0] == pytest.approx(0.632121, rel=1e-6)
    # A ramp of slope 1 from a settled start (y = x = 0), tau 5 ms, read at 20 ms, in uneven
    # pieces: T - tau (1 - e^(-T/tau)) = 0.02 - 0.005 (1 - e^-4) = 0.0150916 m.
    t = [0.0, 0.003, 0.011, 0.02]
    y = first_order_piecewise_linear(np.array([0.0]), t, np.array(t)[:, None], 0.005)
    assert y[0] == pytest.approx(0.0150916, rel=1e-5)
    # Already trailing by r tau: it stays exactly there (Section V-B, the F4 ramp lag).
    y = first_order_piecewise_linear(np.array([-0.005]), t, np.array(t)[:, None], 0.005)
    assert y[0] == pytest.approx(0.015, rel=1e-9)
    with pytest.raises(ValueError, match='t:'):
        first_order_piecewise_linear(np.array([0.0]), [0.0, 0.0], [[1.0], [1.0]], 0.005)


def test_settle_residual_of_the_32_hz_f4():
    assert settle_residual(0.099, 32.0) == pytest.approx(2.2663e-9, rel=1e-4)   # 100 ms slot
    assert settle_residual(0.049, 32.0) == pytest.approx(5.264e-5, rel=1e-3)    # 50 ms slot


def test_shared_f4_carries_the_previous_robot_into_the_slot():
    f4 = SharedF4(32.0)
    assert f4.tau_s == pytest.approx(TAU_32HZ)
    a = np.array([[1.0, 2.0]])                      # robot A static: ranges to 2 receivers
    b = np.array([[2.0, 1.0]])                      # robot B static
    # First readout ever: settled on A.
    np.testing.assert_allclose(f4.measure(0.0, [0.0, 0.099], np.vstack([a, a])), a[0])
    # B's slot of 100 ms: A's DPOAs are gone to e^-19.9 = 2.3e-9.
    y = f4.measure(0.1, [0.1, 0.199], np.vstack([b, b]))
    np.testing.assert_allclose(y, b[0], atol=1e-8)
    # A again after only 10 ms: y = a + (b - a) e^(-0.01/tau), e^-2.0106 = 0.133906:
    # [1 + 0.133906, 2 - 0.133906].
    y = f4.measure(0.2, [0.2, 0.21], np.vstack([a, a]))
    np.testing.assert_allclose(y, [1.133906, 1.866094], rtol=1e-6)
    # After a reset the next readout starts settled again.
    f4.reset()
    np.testing.assert_allclose(f4.measure(0.3, [0.3, 0.301], np.vstack([b, b])), b[0])
    with pytest.raises(ValueError, match='x:'):
        f4.measure(0.4, [0.4, 0.5], b)
