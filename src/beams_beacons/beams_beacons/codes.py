"""BeAMS On-Off-Keying code families and their validation (paper Section IV-D).

Pure module (no rclpy). A code is a string of '0'/'1' symbols, each lasting one bit period T_b
(30.8 us = 14 periods of the 455 kHz carrier, the TSOP7000's best sensitivity). A beacon emits its
code in a loop, unsynchronised with the receiver, so the receiver only ever sees *rotations* of it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

#: Bit period T_b of the paper [s] (14 / 455 kHz).
BIT_PERIOD_S = 30.8e-6
#: TSOP7000 burst length limits [s] (Section IV-D, constraint 1).
MIN_BURST_S = 22e-6
MAX_BURST_S = 500e-6
#: Longest code the BEACONS layout carries (code_bits is UINT32).
MAX_CODE_BITS = 32
#: TSOP7000 minimum gap between bursts [s].
MIN_GAP_S = 26e-6
#: Shortest angular window BeAMS is designed for, as a duration: "a minimum of 20 bits (~2 codes)
#: at the maximum range" (Pierlot & Van Droogenbroeck, BeAMS, Section V-A), 20 x 30.8 us at
#: 10 turn/s (2.22 deg). The window is an angle, so it is a time, not a number of bits.
MIN_WINDOW_S = 20 * BIT_PERIOD_S


class CodeWarning(UserWarning):
    """A usable code family that does not meet the paper's design (Section V-A)."""

#: The test codes of Section VII-A (Table II): constant carrier, C_5 and its two variants.
TABLE2_CODES: dict[str, str] = {
    'C_k': '1',
    'C5': '111110111110',
    'C5b': '11111001111100',
    'C5c': '1111100011111000',
}


def beams_code(i: int, n_codes: int) -> str:
    """Return code C_i = 1^i 0 1^(2·Nc−i) 0 of an Nc-code family (eq. 6), as a '0'/'1' string.

    ``i`` is 1-based (1 <= i <= n_codes). Every code has 2·Nc + 2 bits, two isolated zeros and
    2·Nc ones (the second half acts as a checksum), so all codes share p0 and φ0.
    """
    if isinstance(n_codes, bool) or not isinstance(n_codes, int) or n_codes < 1:
        raise ValueError(f'n_codes must be an integer >= 1, got {n_codes!r}')
    if isinstance(i, bool) or not isinstance(i, int) or not 1 <= i <= n_codes:
        raise ValueError(f'code index i must be an integer in [1, {n_codes}], got {i!r}')
    return '1' * i + '0' + '1' * (2 * n_codes - i) + '0'


def _check_symbols(code: object, k: int) -> str | None:
    if not isinstance(code, str) or not code:
        return f'code {k} ({code!r}) must be a non-empty string of 0/1'
    bad = sorted(set(code) - {'0', '1'})
    if bad:
        return f'code {k} ({code!r}) holds characters other than 0/1: {"".join(bad)!r}'
    return None


def primitive_period(code: str) -> int:
    """Smallest p dividing len(code) such that the code is a repetition of its first p bits."""
    n = len(code)
    for p in range(1, n + 1):
        if n % p == 0 and code[:p] * (n // p) == code:
            return p
    return n


def canonical_rotation(code: str) -> str:
    """Lexicographically smallest rotation of the code's primitive block.

    Two codes emitted in a loop produce the same infinite signal (up to a time shift) iff their
    canonical rotations are equal: that is the loop-emission ambiguity of Section IV-D.
    """
    block = code[:primitive_period(code)]
    return min(block[r:] + block[:r] for r in range(len(block)))


@dataclass(frozen=True)
class Run:
    """A maximal cyclic run of equal symbols: ``level`` 1 = burst (carrier), 0 = gap."""

    level: int
    start: int   # bit index of its first symbol in the code
    length: int  # bits


def cyclic_runs(code: str) -> list[Run]:
    """Maximal runs of the code seen as a loop, starting with the run that begins after a change.

    A code with a single symbol value (e.g. the constant carrier '1') is one run of len(code) bits
    that never ends; callers must treat it specially.
    """
    n = len(code)
    if '0' not in code or '1' not in code:
        return [Run(int(code[0]), 0, n)]
    # Start at a position where the symbol changes, so no run is cut by the wrap-around.
    s = next(k for k in range(n) if code[k] != code[k - 1])
    runs: list[Run] = []
    k = 0
    while k < n:
        level = code[(s + k) % n]
        m = k
        while m < n and code[(s + m) % n] == level:
            m += 1
        runs.append(Run(int(level), (s + k) % n, m - k))
        k = m
    return runs


def code_warnings(codes: list[str], bit_period_s: float = BIT_PERIOD_S,
                  min_window_s: float = MIN_WINDOW_S) -> list[str]:
    """Why a code family, usable, falls short of the paper's design: a code period longer than
    the minimum window (Section V-A: the window at the maximum range should hold a code, 20 bits
    for ~2 codes). Such a beacon can still be decoded from a part of its code (one complete
    burst between two gaps), but near the maximum range not every turn shows it whole."""
    out = []
    for k, code in enumerate(codes if isinstance(codes, (list, tuple)) else []):
        if _check_symbols(code, k) is None and len(code) * bit_period_s > min_window_s:
            out.append(f'code {k} ({code}) lasts {len(code) * bit_period_s * 1e6:.1f} us '
                       f'({len(code)} bits), longer than the minimum window of '
                       f'{min_window_s * 1e6:.0f} us ({min_window_s / bit_period_s:.1f} bits): '
                       f'at the maximum range a window may not hold a whole code')
    return out


def validate_codes(codes: list[str], bit_period_s: float = BIT_PERIOD_S,
                   min_window_s: float = MIN_WINDOW_S) -> list[str]:
    """Every reason why this code family is unusable by BeAMS; an empty list means usable.

    Checks (Section IV-D): symbols are 0/1; no code is, under loop emission, a rotation of another
    code — of its rotations or of a repetition of it: ``0101`` vs ``1010``, ``10`` vs ``1010``
    (loop emission ambiguity). A code equal to itself rotated by less than its length is only
    ambiguous through that rule: the paper's own C_5 = ``111110111110`` equals itself rotated by 6
    bits, and is usable, since no other code of the family emits ``111110`` in a loop;
    no two consecutive zeros, also across the wrap-around (precision rule); every burst lasts
    22–500 us and every gap at least 26 us (TSOP7000); at least one zero per code (no OFF symbol
    means no gap, hence an endless burst and no identification).

    A usable family whose codes are longer than ``min_window_s`` (Section V-A) is not refused but
    raises a :class:`CodeWarning` per code (:func:`code_warnings`).
    """
    reasons: list[str] = []
    if not isinstance(bit_period_s, (int, float)) or not bit_period_s > 0:
        return [f'bit_period_s must be > 0 s, got {bit_period_s!r}']
    if not isinstance(min_window_s, (int, float)) or not min_window_s > 0:
        return [f'min_window_s must be > 0 s, got {min_window_s!r}']
    if not isinstance(codes, (list, tuple)) or not codes:
        return ['codes must be a non-empty list of 0/1 strings']
    valid: list[tuple[int, str]] = []
    for k, code in enumerate(codes):
        msg = _check_symbols(code, k)
        if msg:
            reasons.append(msg)
        else:
            valid.append((k, code))
    tb_us = bit_period_s * 1e6
    for k, code in valid:
        if '0' not in code:
            reasons.append(f'code {k} ({code}) has fewer than 1 zero: no gap to identify it')
            reasons.append(f'code {k} ({code}) is an endless burst, longer than the receiver '
                           f'maximum of {MAX_BURST_S * 1e6:.0f} us')
            continue
        if '00' in code + code[0]:
            where = 'across the wrap-around' if '00' not in code else 'inside the code'
            reasons.append(f'code {k} ({code}) has two consecutive zeros ({where})')
        for run in cyclic_runs(code):
            dur = run.length * tb_us
            if run.level == 1 and not MIN_BURST_S * 1e6 <= dur <= MAX_BURST_S * 1e6:
                reasons.append(f'code {k} ({code}) has a {run.length}-bit burst of {dur:.1f} us '
                               f'outside the receiver range {MIN_BURST_S * 1e6:.0f}–'
                               f'{MAX_BURST_S * 1e6:.0f} us')
            if run.level == 0 and dur < MIN_GAP_S * 1e6:
                reasons.append(f'code {k} ({code}) has a {run.length}-bit gap of {dur:.1f} us, '
                               f'under the receiver minimum of {MIN_GAP_S * 1e6:.0f} us')
    canon: dict[str, int] = {}
    for k, code in valid:
        c = canonical_rotation(code)
        if c in canon:
            j = canon[c]
            reasons.append(f'code {k} ({code}) is a rotation of code {j} ({codes[j]}): the two '
                           f'beacons cannot be told apart under loop emission')
        else:
            canon[c] = k
    if not reasons:
        for msg in code_warnings(codes, bit_period_s, min_window_s):
            warnings.warn(msg, CodeWarning, stacklevel=2)
    return reasons


def code_to_bits(code: str) -> tuple[int, int]:
    """Pack a code into (code_bits, code_length) for the BEACONS layout.

    Bit k of the string (first emitted symbol first) is bit (length−1−k) of the integer, i.e. the
    first emitted bit is the most significant one. At most 64 bits.
    """
    msg = _check_symbols(code, 0)
    if msg:
        raise ValueError(msg.replace('code 0', 'code'))
    if len(code) > MAX_CODE_BITS:
        raise ValueError(f'code {code!r} is {len(code)} bits long; the BEACONS layout holds '
                         f'{MAX_CODE_BITS}')
    return int(code, 2), len(code)


def bits_to_code(code_bits: int, code_length: int) -> str:
    """Inverse of :func:`code_to_bits`."""
    if not 1 <= int(code_length) <= MAX_CODE_BITS:
        raise ValueError(f'code_length must be in [1, {MAX_CODE_BITS}], got {code_length}')
    if int(code_bits) < 0 or int(code_bits) >= 1 << int(code_length):
        raise ValueError(f'code_bits {code_bits} does not fit in {code_length} bits')
    return format(int(code_bits), f'0{int(code_length)}b')
