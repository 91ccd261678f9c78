"""The BeAMS beacon map as ``/beams/beacons`` announces it: one rule for every node (no ROS).

Each beacon node publishes its own latched BEACONS record, stamped at the instant its emission
phase refers to (its start). Every consumer — the turret decoder and simulator, the localization,
the orchestrator's monitor — builds the same map from those records with :class:`BeaconMap`, so
they cannot disagree about a beacon:

- a record that describes no possible beacon (``checks.beacon_record_problems``: NaN/Inf, an id
  beyond int32, a code that does not fit, a power or bit period out of range...) is refused as
  ``invalid``;
- the same beacon announced again (same code, position within ``tolerance_m``) replaces its
  entry when the announcement is newer (a restarted beacon node re-phases its emission) and is
  otherwise a repeat;
- two different beacons claiming one id are a ``conflict``: the claim with the smallest
  :func:`claim_key` stays (the announcement stamped earliest; on equal stamps the smaller phase,
  then x, y, z), whichever arrives first. beacon_node applies the same key to give way (the node
  started later refuses the id), so a late-joining consumer, every other node and the beacon
  nodes themselves keep the same beacon, equal stamps included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .checks import beacon_record_problems

__all__ = ['MappedBeacon', 'MapUpdate', 'BeaconMap', 'claim_key']


def claim_key(stamp: float, phase: float, x: float, y: float, z: float
              ) -> tuple[float, float, float, float, float]:
    """The order of two claims to one beacon id: the smaller key keeps the id. The stamp [s]
    first (the beacon that started first); the rest only breaks equal stamps, with values every
    node reads from the same record, so that no arrival order decides."""
    return (float(stamp), float(phase), float(x), float(y), float(z))


@dataclass(frozen=True)
class MappedBeacon:
    """One beacon of the map, from its BEACONS record; ``stamp`` [s]: its announcement's."""

    beacon_id: int
    x: float
    y: float
    z: float
    code_bits: int
    code_length: int
    bit_period: float
    power: float
    phase: float
    drift_ppm: float
    stamp: float

    @property
    def xy(self) -> tuple[float, float]:
        return self.x, self.y

    @property
    def claim_key(self) -> tuple[float, float, float, float, float]:
        """This beacon's claim to its id (:func:`claim_key`)."""
        return claim_key(self.stamp, self.phase, self.x, self.y, self.z)

    def same_beacon(self, other: 'MappedBeacon', tolerance_m: float) -> bool:
        return (self.code_bits, self.code_length) == (other.code_bits, other.code_length) \
            and math.dist((self.x, self.y, self.z), (other.x, other.y, other.z)) <= tolerance_m


@dataclass
class MapUpdate:
    """What one message did: ids added or replaced (``changed``), ids it confirmed
    (``repeated``), and the refused records as (reason, beacon id, detail) with reason
    'invalid' or 'conflict'."""

    changed: list[int] = field(default_factory=list)
    repeated: list[int] = field(default_factory=list)
    refused: list[tuple[str, int, str]] = field(default_factory=list)

    @property
    def usable(self) -> bool:
        """The message carried at least one beacon of the map."""
        return bool(self.changed or self.repeated)


class BeaconMap:
    """{beacon id: MappedBeacon} built from BEACONS records (see the module doc)."""

    def __init__(self, tolerance_m: float = 1e-3) -> None:
        self.tolerance_m = float(tolerance_m)
        self.beacons: dict[int, MappedBeacon] = {}

    def __len__(self) -> int:
        return len(self.beacons)

    def __contains__(self, beacon_id: int) -> bool:
        return beacon_id in self.beacons

    def xy(self) -> dict[int, tuple[float, float]]:
        """{id: (x, y)} [m, map]."""
        return {bid: b.xy for bid, b in self.beacons.items()}

    def update(self, records: np.ndarray, stamp: float,
               accept=None) -> MapUpdate:
        """Apply one message's BEACONS ``records`` (finite values) stamped ``stamp`` [s].
        ``accept(beacon) -> str | None``: a consumer's own check of a beacon before it is
        stored (e.g. the decoder's model refusing its code): a text refuses it as 'invalid'."""
        out = MapUpdate()
        for rec, problem in zip(records, beacon_record_problems(records)):
            bid = int(rec['beacon_id'])
            if problem is not None:
                out.refused.append(('invalid', bid, problem))
                continue
            new = MappedBeacon(bid, float(rec['x']), float(rec['y']), float(rec['z']),
                               int(rec['code_bits']), int(rec['code_length']),
                               float(rec['bit_period']), float(rec['power']),
                               float(rec['phase']), float(rec['drift_ppm']), float(stamp))
            if accept is not None:
                why = accept(new)
                if why is not None:
                    out.refused.append(('invalid', bid, why))
                    continue
            old = self.beacons.get(bid)
            if old is None:
                self.beacons[bid] = new
                out.changed.append(bid)
            elif old.same_beacon(new, self.tolerance_m):
                if new.stamp > old.stamp:        # re-announced after a restart: new phase
                    self.beacons[bid] = new
                    out.changed.append(bid)
                else:
                    out.repeated.append(bid)
            else:
                keep, other = (old, new) if old.claim_key <= new.claim_key else (new, old)
                out.refused.append(('conflict', bid, (
                    f'two beacons claim id {bid}: ({other.x:.3f}, {other.y:.3f}, {other.z:.3f}) '
                    f'and ({keep.x:.3f}, {keep.y:.3f}, {keep.z:.3f}); keeping the one announced '
                    f'first, at ({keep.x:.3f}, {keep.y:.3f}, {keep.z:.3f})')))
                if keep is new:
                    self.beacons[bid] = new
                    out.changed.append(bid)
        return out
