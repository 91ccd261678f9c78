"""interfaces_py.beacon_map: the one rule for the beacon map, whatever order messages arrive in."""

import numpy as np

from interfaces_py import layouts
from interfaces_py.beacon_map import BeaconMap


def _record(bid, x, y, code_bits=0b111110, phase=0.0):
    r = layouts.BEACONS.empty(1)
    r['beacon_id'], r['x'], r['y'], r['z'] = bid, x, y, 0.35
    r['code_bits'], r['code_length'], r['bit_period'] = code_bits, 6, 3.08e-5
    r['power'], r['phase'], r['drift_ppm'] = 0.08, phase, 0.0
    return r


def test_a_contested_id_keeps_the_beacon_announced_first_in_any_arrival_order():
    first, later = (_record(7, 1.0, 2.0), 10.0), (_record(7, 2.0, 2.0), 12.0)
    for order in ((first, later), (later, first)):
        m = BeaconMap()
        ups = [m.update(rec, stamp) for rec, stamp in order]
        assert m.beacons[7].xy == (1.0, 2.0)
        assert sum(len(u.refused) for u in ups) == 1
        assert all(r[0] == 'conflict' and 'keeping the one announced first' in r[2]
                   for u in ups for r in u.refused)


def test_a_restarted_beacon_replaces_itself_and_a_repeat_changes_nothing():
    m = BeaconMap()
    assert m.update(_record(3, 1.0, 1.0), 5.0).changed == [3]
    u = m.update(_record(3, 1.0, 1.0), 5.0)
    assert u.repeated == [3] and not u.changed and u.usable
    u = m.update(_record(3, 1.0, 1.0, phase=1e-5), 9.0)     # restarted: new phase, newer stamp
    assert u.changed == [3] and m.beacons[3].stamp == 9.0 and m.beacons[3].phase == 1e-5


def test_impossible_records_and_a_consumers_own_refusal_leave_no_trace():
    m = BeaconMap()
    bad = np.concatenate([_record(1, np.nan, 0.0), _record(2, 0.0, 0.0, code_bits=0),
                          _record(2 ** 31, 0.0, 0.0), _record(4, 0.0, 0.0)])
    u = m.update(bad, 1.0, accept=lambda b: 'refused by the model' if b.beacon_id == 4 else None)
    assert [r[:2] for r in u.refused] == [('invalid', 1), ('invalid', 2), ('invalid', 2 ** 31),
                                          ('invalid', 4)]
    assert len(m) == 0 and not u.usable
