"""A contested beacon id: the beacon map of every node and the beacon nodes themselves keep the
same beacon (``interfaces_py.beacon_map.claim_key``), equal stamps included."""

from __future__ import annotations

import pytest

from beams_beacons.codes import beams_code, code_to_bits
from interfaces_py import frames, layouts
from interfaces_py.beacon_map import BeaconMap, claim_key
from interfaces_py.conversions import seconds_to_stamp
from interfaces_py.errors import ConfigError
from interfaces_py.pointcloud import pack

STAMP_S = 1.0
BITS, LENGTH = code_to_bits(beams_code(1, 5))


def _record(x: float, y: float, z: float, phase: float):
    r = layouts.BEACONS.empty(1)
    r['beacon_id'], r['x'], r['y'], r['z'] = 1, x, y, z
    r['code_bits'], r['code_length'], r['bit_period'] = BITS, LENGTH, 3.08e-5
    r['power'], r['phase'], r['drift_ppm'] = 0.04, phase, 0.0
    return r


def _beacon_node_keeps_itself(make_node, own: tuple, other: tuple) -> bool:
    """Whether a running beacon node at ``own`` (x, y, z, phase) keeps id 1 when a beacon at
    ``other`` claims it with the same stamp (False: it gives way, ConfigError)."""
    from beams_beacons.beacon_node import BeaconNode

    x, y, z, phase = own
    node = make_node(BeaconNode, id=1, code_index=1, position=[x, y, z], initial_phase=phase,
                     startup_check_s=0.0)
    node.stamp = seconds_to_stamp(STAMP_S)          # both claims stamped alike
    try:
        node._on_beacons(pack(layouts.BEACONS, _record(*other), stamp=seconds_to_stamp(STAMP_S),
                              frame_id=frames.MAP))
    except ConfigError as exc:
        assert 'started first' in str(exc)
        return False
    return True


# (own, other): x, y, z [m], phase [s]; every pair has equal stamps, so only the tie-break decides
CASES = {
    'smaller phase': ((1.0, 1.0, 0.35, 2e-5), (2.0, 1.0, 0.35, 1e-5)),
    'equal phase, smaller x': ((2.0, 1.0, 0.35, 1e-5), (1.0, 1.0, 0.35, 1e-5)),
    'equal phase and x, smaller y': ((1.0, 2.0, 0.35, 1e-5), (1.0, 1.0, 0.35, 1e-5)),
    'equal phase, x and y, smaller z': ((1.0, 1.0, 0.5, 1e-5), (1.0, 1.0, 0.35, 1e-5)),
}


@pytest.mark.parametrize('case', sorted(CASES))
@pytest.mark.parametrize('swap', (False, True), ids=('other_wins', 'own_wins'))
def test_a_beacon_map_keeps_the_beacon_the_beacon_node_keeps(make_node, case, swap):
    own, other = CASES[case] if not swap else CASES[case][::-1]
    node_keeps_own = _beacon_node_keeps_itself(make_node, own, other)
    assert node_keeps_own == swap        # the case's "other" is the smaller key
    winner = own if node_keeps_own else other
    for order in ((own, other), (other, own)):
        m = BeaconMap()
        for claim in order:
            m.update(_record(*claim), STAMP_S)
        b = m.beacons[1]
        assert (b.x, b.y, b.z, b.phase) == winner, (case, order)


def test_the_claim_key_orders_the_stamp_first():
    assert claim_key(1.0, 9.0, 9.0, 9.0, 9.0) < claim_key(2.0, 0.0, 0.0, 0.0, 0.0)
    m = BeaconMap()
    m.update(_record(1.0, 1.0, 0.35, 9e-6), 2.0)
    m.update(_record(5.0, 1.0, 0.35, 2e-5), 1.0)      # announced earlier: wins despite its phase
    assert m.beacons[1].x == 5.0
