"""One IR-LPS readout of an emitter, as the receivers node publishes it (no ROS).

``emitter_position`` places the robot's IRED in map from its base pose and mounting;
``SingleEmitterCell`` measures one emitter (one robot alone on the cell): the link state at the
emitter (eq. 1-12: SNR_eff, the receivers above threshold, the main receiver), the F4 lag of a
moving robot (Section V-B) and the noisy DPOA of eq. (14); ``dpoa_records`` writes the pairs as
DPOA records (``interfaces_py.layouts.DPOA``). The receivers node, the offline pipeline and the
tests share these.
"""

from __future__ import annotations

import math

import numpy as np

from interfaces_py import layouts

from .cell import LinkState, ReceiverCell
from .frontend import F4Lag


def emitter_position(x: float, y: float, yaw: float, z: float, offset) -> np.ndarray:
    """The emitter (offset (x, y, z) on base_link) in map for base_link at (x, y, yaw), height
    z of base_link (0 on the floor)."""
    c, s = math.cos(yaw), math.sin(yaw)
    ox, oy, oz = (float(v) for v in offset)
    return np.array([x + c * ox - s * oy, y + s * ox + c * oy, z + oz])


def dpoa_records(cell: ReceiverCell, state: LinkState, estimate: np.ndarray,
                 receiver_ids: np.ndarray, time_s: float) -> np.ndarray:
    """The DPOA records of one readout: one per receiver above threshold paired with the main
    one; ``estimate`` (N,) the DPOAs [rad] of every receiver vs the main (eq. 14)."""
    pairs = np.flatnonzero(state.pair_mask[0])
    main = state.main_index[0]
    rec = layouts.DPOA.empty(pairs.size)
    pos = cell.receivers
    rec['x'], rec['y'], rec['z'] = pos[pairs, 0], pos[pairs, 1], pos[pairs, 2]
    rec['receiver_id'] = receiver_ids[pairs]
    rec['reference_id'] = receiver_ids[main]
    rec['ref_x'], rec['ref_y'], rec['ref_z'] = pos[main]
    rec['dpoa'] = estimate[pairs]
    rec['range_difference'] = estimate[pairs] * cell.hw.metres_per_radian
    rec['snr_eff_db'] = state.snr_eff_db[0, pairs]
    rec['variance'] = state.range_difference_var_m2[0, pairs]
    rec['reference_variance'] = state.reference_var_m2[0]
    rec['time'] = time_s
    return rec


class SingleEmitterCell:
    """The cell serving one robot: ``measure(t, emitter)`` gives that instant's DPOA records
    (None when fewer than two receivers see the emitter: CI < 2)."""

    def __init__(self, cell: ReceiverCell, receiver_ids, rng: np.random.Generator, *,
                 f4_lag: bool = True) -> None:
        self.cell = cell
        self.receiver_ids = np.asarray(receiver_ids, dtype=np.uint32)
        self.rng = rng
        self.lag = F4Lag(cell.hw.f4_cutoff_hz) if f4_lag else None
        self.last_state: LinkState | None = None

    def reset_lag(self) -> None:
        """The F4 restarts settled (after a blackout the filtered phasor decays to zero)."""
        if self.lag is not None:
            self.lag = F4Lag(self.cell.hw.f4_cutoff_hz)

    def measure(self, t: float, emitter: np.ndarray) -> np.ndarray | None:
        state = self.cell.evaluate(emitter)
        self.last_state = state
        truth = None
        if self.lag is not None:   # the F4 lag of a moving robot (Section V-B)
            lagged = self.lag.update(t, state.ranges_m[0])
            main = state.main_index[0]
            if main >= 0:
                truth = (lagged - lagged[main])[None, :]
        if not state.pair_mask[0].any():
            return None
        est = self.cell.draw_dpoa(state, self.rng, truth)[0]
        return dpoa_records(self.cell, state, est, self.receiver_ids, 0.0)
