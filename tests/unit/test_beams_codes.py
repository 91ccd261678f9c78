"""BeAMS code families and their validation (paper Section IV-D, eq. 6)."""

import warnings

import pytest

from beams_beacons.codes import (MAX_BURST_S, TABLE2_CODES, CodeWarning, beams_code, bits_to_code,
                                 canonical_rotation, code_to_bits, code_warnings, cyclic_runs,
                                 validate_codes)


def test_beams_code_follows_eq6():
    # C_i = 1^i 0 1^(2Nc-i) 0, Nc = 5: 12 bits, 10 ones, 2 isolated zeros.
    assert beams_code(5, 5) == '111110111110'
    assert beams_code(1, 5) == '101111111110'
    assert beams_code(3, 5) == '111011111110'
    assert beams_code(2, 3) == '11011110'
    family = [beams_code(i, 5) for i in range(1, 6)]
    assert len(set(family)) == 5
    assert all(len(c) == 12 and c.count('0') == 2 for c in family)


@pytest.mark.parametrize('i, n', [(0, 5), (6, 5), (1, 0), (True, 5), (2.0, 5)])
def test_beams_code_rejects_bad_indices(i, n):
    with pytest.raises(ValueError):
        beams_code(i, n)


def test_paper_family_is_usable():
    assert validate_codes([beams_code(i, 5) for i in range(1, 6)]) == []
    # Up to 8 codes the longest burst (2*8-1 = 15 bits = 462 us) fits the TSOP7000's 500 us.
    assert validate_codes([beams_code(i, 8) for i in range(1, 9)]) == []


def test_nine_codes_exceed_the_burst_limit():
    # C_1 of a 9-code family holds a 17-bit burst: 17 x 30.8 = 523.6 us > 500 us.
    reasons = validate_codes([beams_code(i, 9) for i in range(1, 10)])
    assert len(reasons) == 1
    assert 'code 0' in reasons[0] and '17-bit burst of 523.6 us' in reasons[0]


def test_nine_codes_fit_at_13_carrier_periods():
    """The paper's "up to 9 beacons" (V-A) needs T_b <= 500/17 = 29.4 us: 13 periods of 455 kHz
    (28.57 us; 17-bit burst 485.7 us, gap 28.6 us >= 26 us) are accepted, and the 20-bit codes
    (571 us) still fit the 616 us minimum window; ten codes do not fit even then (19- and 18-bit
    bursts)."""
    t13 = 13 / 455e3
    nine = [beams_code(i, 9) for i in range(1, 10)]
    with warnings.catch_warnings():
        warnings.simplefilter('error', CodeWarning)
        assert validate_codes(nine, bit_period_s=t13) == []
    assert code_warnings(nine, t13) == []
    assert MAX_BURST_S / 17 == pytest.approx(29.41e-6, abs=5e-9)   # the largest T_b for 9
    assert validate_codes(nine, bit_period_s=29.5e-6) != []
    ten = validate_codes([beams_code(i, 10) for i in range(1, 11)], bit_period_s=t13)
    assert len(ten) == 2 and '19-bit burst of 542.9 us' in ten[0] and '18-bit' in ten[1]


def test_codes_longer_than_the_minimum_window_warn():
    """Section V-A: ~20 bits (616 us) at the maximum range should hold a code. A 24-bit code
    (739 us) is usable but warns; the 5- and 8-code families (12 and 18 bits) do not."""
    long_code = '1' * 11 + '0' + '1' * 11 + '0'
    with pytest.warns(CodeWarning, match=r'code 0 \(1{11}01{11}0\) lasts 739.2 us \(24 bits\), '
                      r'longer than the minimum window of 616 us \(20.0 bits\)'):
        assert validate_codes([long_code]) == []
    with warnings.catch_warnings():
        warnings.simplefilter('error', CodeWarning)
        assert validate_codes([beams_code(i, 5) for i in range(1, 6)]) == []
        assert validate_codes([beams_code(i, 8) for i in range(1, 9)]) == []
        assert validate_codes([long_code], min_window_s=800e-6) == []
    assert len(code_warnings([long_code, '10'])) == 1
    assert validate_codes(['10'], min_window_s=0.0) == ['min_window_s must be > 0 s, got 0.0']


def test_rotation_of_another_code_is_ambiguous():
    # The paper's example: [0101] and [1010] are the same signal in a loop.
    reasons = validate_codes(['0101', '1010'])
    assert any('code 1 (1010) is a rotation of code 0 (0101)' in r for r in reasons)
    # C_2 rotated by two bits is C_2 for the receiver.
    assert any('rotation of code 0' in r for r in validate_codes(['110111111110',
                                                                   '011111111011']))
    # A repetition emits the same loop as the shorter block.
    assert any('rotation of code 0' in r for r in validate_codes(['10', '1010']))
    assert canonical_rotation('111110111110') == canonical_rotation('011111')


def test_consecutive_zeros_inside_and_across_the_wrap_around():
    inside = validate_codes(['110011111110'])
    assert inside == ['code 0 (110011111110) has two consecutive zeros (inside the code)']
    wrap = validate_codes(['011111111110'])
    assert wrap == ['code 0 (011111111110) has two consecutive zeros (across the wrap-around)']


def test_receiver_burst_and_gap_limits():
    # With T_b = 10 us a 1-bit burst (10 us < 22 us) and every 1-bit gap (10 us < 26 us) fail.
    reasons = validate_codes(['101111111110'], bit_period_s=10e-6)
    assert any('1-bit burst of 10.0 us' in r for r in reasons)
    assert any('1-bit gap of 10.0 us, under the receiver minimum of 26 us' in r for r in reasons)
    # T_b = 30.8 us: 1 bit = 30.8 us burst and gap are fine (Section IV-D).
    assert validate_codes(['101111111110']) == []


def test_no_zero_and_bad_symbols():
    reasons = validate_codes(['1'])
    assert any('fewer than 1 zero' in r for r in reasons)
    assert validate_codes(['1021']) == ["code 0 ('1021') holds characters other than 0/1: '2'"]
    assert validate_codes([]) == ['codes must be a non-empty list of 0/1 strings']
    assert any('non-empty string' in r for r in validate_codes(['']))
    assert validate_codes(['10'], bit_period_s=0.0) == ['bit_period_s must be > 0 s, got 0.0']


def test_table2_test_codes_are_what_the_paper_uses_and_c_k_is_unusable_in_practice():
    assert TABLE2_CODES == {'C_k': '1', 'C5': '111110111110', 'C5b': '11111001111100',
                            'C5c': '1111100011111000'}
    assert validate_codes([TABLE2_CODES['C5']]) == []
    assert any('two consecutive zeros' in r for r in validate_codes([TABLE2_CODES['C5b']]))
    assert validate_codes([TABLE2_CODES['C_k']]) != []


def test_cyclic_runs_and_bit_packing():
    runs = [(r.level, r.length) for r in cyclic_runs('111011111110')]
    assert runs == [(1, 3), (0, 1), (1, 7), (0, 1)]
    # First emitted bit is the most significant bit (BEACONS layout).
    assert code_to_bits('111110111110') == (0b111110111110, 12)
    assert code_to_bits('011') == (3, 3)
    assert bits_to_code(3, 3) == '011'
    assert bits_to_code(*code_to_bits('101111111110')) == '101111111110'
    with pytest.raises(ValueError, match='33 bits long'):
        code_to_bits('1' * 33)
    with pytest.raises(ValueError, match='does not fit'):
        bits_to_code(8, 3)
