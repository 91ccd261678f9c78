"""PointCloud2 record layouts: field names, datatypes and units, defined once.

Each layout is a batch of records carried in a ``sensor_msgs/PointCloud2`` (height 1, width = number
of records, little-endian, no padding when we pack). A driver written in any language fills the
same named fields; the decoder matches fields *by name and datatype*, so a driver may order them
differently, add fields of its own or pad its points.

PointField has no 64-bit integer type, so timer ticks travel as FLOAT64 holding an integer value
(exact below 2**53 ticks: 457 years at 625 kHz); the decoder checks they are integral.
This module imports no ROS package: ``render_markdown()`` writes the README table from it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

# sensor_msgs/PointField datatype constants (the message's own values).
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)

POINTFIELD_NAMES = {INT8: 'INT8', UINT8: 'UINT8', INT16: 'INT16', UINT16: 'UINT16',
                    INT32: 'INT32', UINT32: 'UINT32', FLOAT32: 'FLOAT32', FLOAT64: 'FLOAT64'}
_NUMPY_OF = {INT8: 'i1', UINT8: 'u1', INT16: 'i2', UINT16: 'u2', INT32: 'i4', UINT32: 'u4',
             FLOAT32: 'f4', FLOAT64: 'f8'}


@dataclass(frozen=True)
class Field:
    """One named field of a record layout."""

    name: str
    datatype: int          # sensor_msgs/PointField datatype constant
    unit: str
    description: str
    integral: bool = False  # FLOAT64 carrying an integer (timer ticks)

    @property
    def numpy(self) -> str:
        return '<' + _NUMPY_OF[self.datatype]


@dataclass(frozen=True)
class Layout:
    """A named record layout: an ordered tuple of fields."""

    name: str
    topic: str
    description: str
    fields: tuple[Field, ...]

    @functools.cached_property
    def dtype(self) -> np.dtype:
        """The packed numpy structured dtype of one record (built once: dtypes are immutable)."""
        return np.dtype([(f.name, f.numpy) for f in self.fields])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f'layout {self.name} has no field {name!r}')

    def empty(self, n: int = 0) -> np.ndarray:
        """A zero-filled batch of ``n`` records."""
        return np.zeros(n, dtype=self.dtype)


BEACONS = Layout(
    'beacons', '/beams/beacons',
    'one point per BeAMS beacon: where it is and what it emits',
    (
        Field('x', FLOAT64, 'm', 'beacon position in map'),
        Field('y', FLOAT64, 'm', 'beacon position in map'),
        Field('z', FLOAT64, 'm', 'beacon emitter height in map'),
        Field('beacon_id', UINT32, '-', 'unique beacon id'),
        Field('code_bits', UINT32, '-', 'OOK code, first emitted bit = most significant of '
              'code_length bits (1 = carrier on)'),
        Field('code_length', UINT32, 'bits', 'number of bits of the code (1..32)'),
        Field('bit_period', FLOAT64, 's', 'duration of one code bit T_b'),
        Field('power', FLOAT64, 'W/sr', 'peak radiant intensity of the emitter'),
        Field('phase', FLOAT64, 's', 'time into the code period at header.stamp, [0, period)'),
        Field('drift_ppm', FLOAT64, 'ppm', 'beacon clock drift (simulation; 0 for a real beacon)'),
    ))

# Detection status values of the BEARINGS layout (the decoder's counters, BeAMS Section IV-D:
# codes seen and bad durations are counted apart). Only STATUS_OK is a bearing.
STATUS_OK, STATUS_COLLISION, STATUS_UNKNOWN, STATUS_INVALID = 0, 1, 2, 3
STATUS_NAMES = {STATUS_OK: 'ok', STATUS_COLLISION: 'collision', STATUS_UNKNOWN: 'unknown',
                STATUS_INVALID: 'invalid'}

BEARINGS = Layout(
    'bearings', 'beams/bearings',
    'one point per BeAMS detection of one turret revolution',
    (
        Field('x', FLOAT32, '-', 'unit bearing vector in the turret frame'),
        Field('y', FLOAT32, '-', 'unit bearing vector in the turret frame'),
        Field('z', FLOAT32, '-', 'unit bearing vector in the turret frame (0)'),
        Field('beacon_id', INT32, '-', 'decoded beacon id, -1 when unknown'),
        Field('bearing', FLOAT64, 'rad', 'centre of the angular window, CCW from the turret x '
              'axis, [0, 2pi)'),
        Field('window', FLOAT64, 'rad', 'angular window width Phi_f - Phi_r as measured '
              '(falling - rising in turret angle), biased short by p0*phi0 (BeAMS eq. 24: '
              '-0.0185 deg for C5 with an ideal receiver, -0.045 deg with the AND hypothesis); '
              'add p0*phi0 for the true window'),
        Field('rising', FLOAT64, 'tick', 'absolute timer tick of the first rising edge',
              integral=True),
        Field('falling', FLOAT64, 'tick', 'absolute timer tick of the last falling edge',
              integral=True),
        Field('variance', FLOAT64, 'rad^2', 'variance of bearing (model bound + natural noise)'),
        Field('status', UINT8, '-', '0 ok (the only valid bearing), 1 collision (several '
              'codes or merged carriers), 2 unknown (no code, or too few votes/checksums), '
              '3 invalid (one code with bad durations)'),
        Field('time', FLOAT64, 's', 'measurement instant relative to header.stamp'),
    ))

DPOA = Layout(
    'dpoa', 'irlps/dpoa',
    'one point per IR-LPS receiver pair (receiver i vs the main/reference receiver)',
    (
        Field('x', FLOAT64, 'm', 'receiver i position in map'),
        Field('y', FLOAT64, 'm', 'receiver i position in map'),
        Field('z', FLOAT64, 'm', 'receiver i position in map'),
        Field('receiver_id', UINT32, '-', 'receiver i'),
        Field('reference_id', UINT32, '-', 'main (reference) receiver of the pair'),
        Field('ref_x', FLOAT64, 'm', 'reference receiver position in map'),
        Field('ref_y', FLOAT64, 'm', 'reference receiver position in map'),
        Field('ref_z', FLOAT64, 'm', 'reference receiver position in map'),
        Field('dpoa', FLOAT64, 'rad', 'differential phase of arrival at f0'),
        Field('range_difference', FLOAT64, 'm', '|p - r_i| - |p - r_ref|'),
        Field('snr_eff_db', FLOAT64, 'dB', 'effective SNR of receiver i after demodulation'),
        Field('variance', FLOAT64, 'm^2', 'variance of range_difference'),
        Field('reference_variance', FLOAT64, 'm^2', 'part of variance due to the reference '
              'channel, common to every pair of the batch (covariance between pairs)'),
        Field('time', FLOAT64, 's', 'measurement instant relative to header.stamp'),
    ))

# kind: a receiver edge, an optical-switch zero reference, or the end of the batch: a driver
# may end a message with that marker to say the capture is complete up to its tick (nothing
# else will come before it), so the decoder closes a window at once instead of at the next
# message. Its level is ignored.
EDGE_CAPTURE, EDGE_ZERO_REFERENCE, EDGE_END_OF_BATCH = 0, 1, 2

EDGES = Layout(
    'edges', 'beams/edges',
    'raw capture stream of the turret: receiver edges and optical-switch zero references',
    (
        Field('tick', FLOAT64, 'tick', 'absolute 625 kHz timer tick of the event', integral=True),
        Field('level', UINT8, '-', 'receiver output after the edge (1 = carrier present)'),
        Field('kind', UINT8, '-', '0 capture edge, 1 optical-switch zero reference, 2 end '
              'of batch (capture complete up to this tick)'),
    ))

ALL_LAYOUTS = (BEACONS, BEARINGS, DPOA, EDGES)
LAYOUT_BY_TOPIC = {layout.topic: layout for layout in ALL_LAYOUTS}


def render_markdown() -> str:
    """The README table of every layout (so a C++ driver can fill the same fields)."""
    out = []
    for layout in ALL_LAYOUTS:
        out.append(f'#### `{layout.topic}` — {layout.name}: {layout.description}\n')
        out.append('| field | PointField datatype | unit | meaning |')
        out.append('|---|---|---|---|')
        for f in layout.fields:
            note = ' (integer value)' if f.integral else ''
            out.append(f'| `{f.name}` | {POINTFIELD_NAMES[f.datatype]}{note} | {f.unit} | '
                       f'{f.description} |')
        out.append('')
    return '\n'.join(out)
