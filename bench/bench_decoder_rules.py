"""Identification rules of the BeAMS decoder measured on the property tests' windows.

The rule the decoder uses by default accepts a window when one code (and only one) matched at least
one (gap, burst, gap) triple and no duration was bad (``min_votes = 1``, ``min_checksums = 0``).
The paper (Pierlot & Van Droogenbroeck, BeAMS, IV-D and V-A) asks more: the checksum (two
complete bursts summing to 2·N_c, ``min_checksums = 1``) and several repetitions of the code in the
window (``min_checksums >= 2``). This script draws the windows of ``tests/unit/test_properties.py``
(same generators, same parameter ranges, numpy draws instead of hypothesis) and counts, per rule:

- false identifications: two-code windows (two beacons' windows overlapping or touching, each at
  least two code periods long) that come out 'ok';
- lost detections: one beacon's window alone (2-4 code periods) that is not 'ok' with its id;
- the same loss for the paper's own range of windows, one beacon of the 5-code family seen from
  6 m (20.3 bits) to 1 m (52 bits), binned by window length;
- the loss at the paper's maximum range (6 m, 20.3 bits) through the turret physics with the
  sensor node's receiver (AND hypothesis, AGC jitter), every code of the 5-code family.

Run: ``.venv/bin/python bench/bench_decoder_rules.py [--cases N] [--seed S]`` (prints figures;
~1 min at the default 20 000 cases per set).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests' / 'unit'))
from test_properties import BIT, carrier_intervals, family, receiver_edges  # noqa: E402

from beams_sensor.decoder import STATUS_OK, decode_batch, decode_edges  # noqa: E402
from beams_sensor.turret import (BeaconEmitter, ReceiverModel, TurretTiming,  # noqa: E402
                                 simulate_static_turns)

NO_BAD_RULE = 10 ** 6     # max_bad so large that bad durations never reject
RULES = [('default: 1 triple, no bad duration', 0, 0),
         ('checksum (min_checksums 1)', 1, 0),
         ('checksum x2 (min_checksums 2)', 2, 0),
         ('checksum x3 (min_checksums 3)', 3, 0),
         ('default, bad-duration rule off', 0, NO_BAD_RULE),
         ('checksum, bad-duration rule off', 1, NO_BAD_RULE)]


def two_code_cases(rng: np.random.Generator, n: int) -> list[tuple[dict, list]]:
    out = []
    while len(out) < n:
        n_codes = int(rng.integers(2, 7))
        i, j = (int(v) for v in rng.choice(np.arange(1, n_codes + 1), 2, replace=False))
        codes = family(n_codes)
        bits = len(codes[i])
        len_a, len_b = (rng.uniform(2.0, 4.0, 2) * bits * BIT).tolist()
        a0 = rng.uniform(1000.0, 50_000.0)
        b0 = a0 - len_b + rng.uniform() * (len_a + len_b)
        sig = carrier_intervals(codes[i], rng.uniform() * bits, a0, a0 + len_a) + \
            carrier_intervals(codes[j], rng.uniform() * bits, b0, b0 + len_b)
        out.append((codes, receiver_edges(sig)))
    return out


def one_code_cases(rng: np.random.Generator, n: int, *, n_codes: int | None = None,
                   bits_range: tuple[float, float] | None = None) -> list[tuple]:
    """(codes, edges, beacon id, window length [bits]); 2-4 periods unless ``bits_range``."""
    out = []
    while len(out) < n:
        nc = n_codes or int(rng.integers(2, 7))
        i = int(rng.integers(1, nc + 1))
        codes = family(nc)
        bits = len(codes[i])
        w = rng.uniform(*bits_range) if bits_range else rng.uniform(2.0, 4.0) * bits
        start = rng.uniform(1000.0, 50_000.0)
        edges = receiver_edges(carrier_intervals(codes[i], rng.uniform() * bits, start,
                                                 start + w * BIT))
        out.append((codes, edges, i, w))
    return out


def max_range_turns(rng: np.random.Generator, n: int) -> list[tuple]:
    """(rise, fall, n_bursts, id) of n turns per code of the 5-code family at 6 m."""
    timing, rx = TurretTiming(), ReceiverModel()
    w = 2 * rx.half_window(0.04, 6.0)
    out = []
    for i, code in family(5).items():
        edges = simulate_static_turns(BeaconEmitter(i, 6.0, 0.0, 0.0, code), w, 0.5,
                                      np.arange(n), timing=timing, receiver=rx, rng=rng,
                                      phase_offsets_s=rng.uniform(0, len(code) * 30.8e-6, n))
        r, f = edges.ticks()
        out.append((r, f, edges.n_bursts, i))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--cases', type=int, default=20_000, help='windows per set (default 20000)')
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    two = two_code_cases(rng, args.cases)
    one = one_code_cases(rng, args.cases)
    paper = one_code_cases(rng, args.cases, n_codes=5, bits_range=(20.26, 52.3))
    turns = max_range_turns(rng, args.cases // 5)
    bins = [(20.26, 23.0), (23.0, 29.0), (29.0, 35.0), (35.0, 52.3)]
    print(f'{args.cases} windows per set, seed {args.seed}')
    print(f'{"rule":36} | {"false id (2 codes)":>18} | {"lost (1 code, 2-4 per.)":>23} | '
          + ' | '.join(f'lost {a:.0f}-{b:.0f} bits' for a, b in bins) + ' | lost at 6 m, node rx')
    for name, checks, max_bad in RULES:
        kw = dict(min_checksums=checks, max_bad=max_bad)
        false_id = sum(any(d.status == STATUS_OK for d in decode_edges(e, c, **kw))
                       for c, e in two)

        def lost(cases):
            n = 0
            for c, e, i, _ in cases:
                dets = decode_edges(e, c, **kw)
                n += not (len(dets) == 1 and dets[0].status == STATUS_OK
                          and dets[0].beacon_id == i)
            return n
        lost_one = lost(one)
        per_bin = []
        for a, b in bins:
            sel = [x for x in paper if a <= x[3] < b]
            per_bin.append(f'{100 * lost(sel) / max(len(sel), 1):>5.2f} % of {len(sel):>5}')
        n_turns = lost_turns = 0
        for r, f, nb, i in turns:
            res, _, _ = decode_batch(r, f, nb, family(5), **kw)
            n_turns += nb.size
            lost_turns += int(np.sum((res.status != 0) | (res.code_index != i - 1)))
        print(f'{name:36} | {100 * false_id / len(two):>16.3f} % | '
              f'{100 * lost_one / len(one):>21.3f} % | ' + ' | '.join(per_bin)
              + f' | {100 * lost_turns / n_turns:5.2f} % of {n_turns}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
