"""The simulated turret, revolution by revolution: what a real turret's PIC would capture (no ROS).

``TurretSimulator`` owns the simulated world of one turret: its motor timing (with slip), its
optics and receiver, the beacons it can see, the fault injection (occlusions, mirror images), and
the schedule of revolutions against the robot's ground-truth pose history. ``step(now, poses)``
simulates every revolution that is complete by ``now`` and covered by the ground truth, and
returns their captures; ``capture_events`` turns a capture into the EDGES records a real driver
publishes (``interfaces_py.layouts.EDGES``), which ``bearings.BearingsDecoder`` decodes — the
same path for the simulator, a real turret and the offline pipeline.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from interfaces_py import layouts

from .motor import SlippingTurretTiming
from .turret import BeaconEmitter, Capture, PoseHistory, ReceiverModel, simulate_counts


@dataclass(frozen=True)
class TurretFaults:
    """Simulated faults (docs/faults_physics.md): beacons hidden from the turret, and a share of
    the detections that are mirror images of a beacon in a shiny wall (line x1, y1, x2, y2)."""

    occluded_beacons: frozenset = frozenset()
    reflection_rate: float = 0.0
    reflection_wall: tuple[float, float, float, float] = (0.0, 2.3, 3.0, 2.3)
    reflection_gain: float = 0.5


@dataclass(frozen=True)
class Revolution:
    """One simulated revolution k from t0 to t1 [s] (zero reference to zero reference)."""

    k: int
    t0: float
    t1: float
    capture: Capture


class TurretSimulator:
    """A turret's physics and schedule (see the module doc)."""

    def __init__(self, timing: SlippingTurretTiming, receiver: ReceiverModel,
                 mount: tuple[float, float, float], rng: np.random.Generator,
                 fault_rng: np.random.Generator, *, faults: TurretFaults = TurretFaults(),
                 max_catch_up: int = 3, ground_truth_wait_s: float = 0.05,
                 ground_truth_timeout_s: float = 0.5) -> None:
        self.timing = timing
        self.receiver = receiver
        self.mount = tuple(float(v) for v in mount)
        self.rng, self.fault_rng = rng, fault_rng      # faults: a stream of their own
        self.faults = faults
        self.max_catch_up = int(max_catch_up)
        self.gt_wait_s, self.gt_timeout_s = float(ground_truth_wait_s), float(ground_truth_timeout_s)
        self.emitters: dict[int, BeaconEmitter] = {}
        self.next_revolution = 0
        self.counts = {'revolutions_skipped': 0, 'revolution_without_ground_truth': 0,
                       'revolution_ground_truth_stale': 0, 'reflections_injected': 0}
        self._reflection_credit = 0.0

    def visible_emitters(self) -> list[BeaconEmitter]:
        """What the turret can see this revolution: the beacons not occluded, plus mirror
        images of some of them in the reflection wall: same code and clock (a valid identity),
        position mirrored, intensity × reflection_gain, simulated with the same physics. For a
        share r of the detections to be reflections, r / (1 − r) images per visible beacon are
        due per revolution: the fraction accumulates and each whole image goes to a beacon drawn
        at random (glints come and go; the count stays exact). Images carry the id −(id + 1) so
        the capture's ground truth tells them apart."""
        f = self.faults
        out = [e for bid, e in sorted(self.emitters.items()) if bid not in f.occluded_beacons]
        if f.reflection_rate <= 0:
            self._reflection_credit = 0.0
        elif out:
            self._reflection_credit += f.reflection_rate / (1.0 - f.reflection_rate) * len(out)
            n = min(int(self._reflection_credit), len(out))
            self._reflection_credit -= n
            x1, y1, x2, y2 = f.reflection_wall
            L = math.hypot(x2 - x1, y2 - y1)
            nx, ny = -(y2 - y1) / L, (x2 - x1) / L          # unit normal of the mirror line
            for i in self.fault_rng.choice(len(out), size=n, replace=False):
                e = out[int(i)]
                s = 2.0 * ((e.x - x1) * nx + (e.y - y1) * ny)
                out.append(dataclasses.replace(
                    e, beacon_id=-(e.beacon_id + 1), x=e.x - s * nx, y=e.y - s * ny,
                    power_w_sr=e.power_w_sr * f.reflection_gain))
        return out

    def step(self, now: float, poses: PoseHistory) -> list[Revolution]:
        """Simulate the revolutions complete by ``now`` [s] (sensor clock), in order. A finished
        revolution waits (up to ground_truth_wait_s) for the pose at its end; without ground
        truth, or with one older than ground_truth_timeout_s, it is counted and skipped; when
        more than max_catch_up are due at once (the process was late) the oldest are skipped."""
        tm = self.timing
        Tt = tm.true_ticks_per_turn          # a true turn [ticks] (motor slip: not 62 400)
        done = math.floor((tm.count_at(now) - tm.zero_count) / Tt)
        if done - self.next_revolution > self.max_catch_up:
            skip = done - self.max_catch_up - self.next_revolution
            self.counts['revolutions_skipped'] += skip
            self.next_revolution += skip
        out = []
        while self.next_revolution < done:
            k = self.next_revolution
            c0 = tm.revolution_start_count(k)
            t0, t1 = float(tm.time_at(c0)), float(tm.time_at(c0 + Tt))
            last = poses.last_time
            if last is not None and last < t1 and now - t1 < self.gt_wait_s:
                break        # the pose at the end of the turn is on its way: next call
            self.next_revolution += 1
            if last is None:
                self.counts['revolution_without_ground_truth'] += 1
                continue
            if t1 - last > self.gt_timeout_s:
                self.counts['revolution_ground_truth_stale'] += 1
                continue
            cap = simulate_counts(self.visible_emitters(), poses, c0, c0 + Tt, timing=tm,
                                  receiver=self.receiver, mount=self.mount, rng=self.rng)
            self.counts['reflections_injected'] += sum(w.beacon_id < 0 for w in cap.windows)
            out.append(Revolution(k, t0, t1, cap))
        return out


def capture_events(cap: Capture) -> np.ndarray:
    """The EDGES records of a capture: its zero references (kind 1) and receiver edges (kind 0,
    level after the edge), in tick order — what a real turret driver publishes."""
    n_e, n_z = cap.ticks.size, cap.zero_ticks.size
    ev = layouts.EDGES.empty(n_e + n_z)
    ev['tick'][:n_z] = cap.zero_ticks
    ev['kind'][:n_z] = layouts.EDGE_ZERO_REFERENCE
    ev['level'][:n_z] = 0
    ev['tick'][n_z:] = cap.ticks
    ev['level'][n_z:] = cap.levels
    ev['kind'][n_z:] = layouts.EDGE_CAPTURE
    return ev[np.argsort(ev['tick'], kind='stable')]
