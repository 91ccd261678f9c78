"""The turret nodes' parameters (one table, no ROS) and the settings they give the cores.

``TURRET_SENSOR`` is what ``turret_sensor_node`` declares, ``TURRET_SIMULATOR`` the part the
physics-only ``turret_simulator`` declares (no decoder, no source); both nodes declare from them
(``interfaces_py.params.declare_schema``) and the offline pipeline resolves a system file's
parameters against them. The builders below turn resolved values (the scenario's binding applied)
into the receiver model, the decoder, the turret timing and the simulated faults, for both.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from interfaces_py.param_schema import Param, ParamSchema

from .bearings import BearingsDecoder, DecoderSettings
from .motor import SlippingTurretTiming
from .simulation import TurretFaults
from .turret import BIT_PERIOD_S, ReceiverModel

__all__ = ['TURRET_SENSOR', 'TURRET_SIMULATOR', 'DECODER_ONLY', 'FAULT_PARAMETERS',
           'fault_value', 'receiver_model', 'bearings_decoder', 'turret_timing',
           'turret_faults', 'turret_mount']


def fault_value(name: str, value: Any) -> Any:
    """The validated value of a fault-injection / correction parameter (start-up and run time;
    a value it returned passes again unchanged); ValueError with the problem otherwise."""
    if hasattr(value, 'tolist'):
        value = value.tolist()

    def number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if name == 'occluded_beacons':
        items = list(value) if isinstance(value, (list, tuple, frozenset)) else None
        if items is None or not all(isinstance(i, int) and not isinstance(i, bool)
                                    for i in items):
            raise ValueError(f'expected a list of beacon ids (integers), got {value!r}')
        return frozenset(items)
    if name == 'reflection_wall':
        items = list(value) if isinstance(value, (list, tuple)) else []
        if len(items) != 4 or not all(number(i) for i in items):
            raise ValueError(f'expected 4 finite numbers x1, y1, x2, y2 [m], got {value!r}')
        x1, y1, x2, y2 = (float(i) for i in items)
        if math.hypot(x2 - x1, y2 - y1) < 1e-6:
            raise ValueError('the two points of the mirror line must differ')
        return (x1, y1, x2, y2)
    if name == 'turn_rate_correction':
        if not isinstance(value, bool):
            raise ValueError(f'expected a bool, got {value!r}')
        return value
    limits = {'reflection_rate': (0.0, 0.5), 'reflection_gain': (1e-3, 1.0)}[name]
    if not number(value) or not limits[0] <= value <= limits[1]:
        raise ValueError(f'expected a number in [{limits[0]}, {limits[1]}], got {value!r}')
    return float(value)


def _fault_check(name: str):
    return lambda value, _values: fault_value(name, value)


TURRET_SENSOR = ParamSchema('turret_sensor_node', (
    Param('scenario_file', '', 'scenario YAML: the turret mounting (its robot\'s turret_offset) '
          'and the code bit period are taken from it when set'),
    Param('source', 'simulate', 'simulate the turret, or decode beams/edges from a real driver',
          choices=('simulate', 'edges')),
    Param('mount_x', 0.0, 'turret offset on base_link, x [m]'),
    Param('mount_y', 0.0, 'turret offset on base_link, y [m]'),
    Param('mount_z', 0.35, 'turret height on base_link [m]'),
    Param('timer_hz', 625_000.0, 'common timer clock [Hz]', min_value=1e3),
    Param('ticks_per_turn', 62_400, 'virtual motor steps per turn', min_value=16),
    Param('bit_period_s', BIT_PERIOD_S, 'code bit period T_b [s]', min_value=1e-6,
          max_value=1e-3),
    Param('separation_bits', 4.0, 'edge-group timeout [bits]', min_value=1.5, max_value=100.0),
    Param('tolerance_bits', 0.4, 'duration classification tolerance [bits]', min_value=0.05,
          max_value=0.49),
    Param('max_bad_durations', 0, 'bad durations tolerated in an accepted group', min_value=0,
          max_value=100),
    Param('min_votes', 1, 'code triples needed to accept a group', min_value=1, max_value=100),
    Param('min_checksums', 0, 'checksums (two complete bursts of the code, summing to 2 Nc) '
          'needed to accept a group; 0 = one code triple suffices', min_value=0, max_value=100),
    Param('first_edge_slack_bits', 4.0, 'extra length allowed to the first cut burst (AGC '
          'jitter) [bits]', min_value=0.0, max_value=50.0),
    Param('fov_sigma_deg', 1.0, 'width (sigma) of the optical power curve [deg]',
          min_value=0.01, max_value=30.0),
    Param('threshold_w_m2', 5.9e-4, 'receiver power threshold P_th [W/m^2]', min_value=1e-12),
    Param('and_hypothesis', True, 'bursts shorter than min_burst_s do not trigger the receiver '
          '(Section VII-E)'),
    Param('min_burst_s', 0.56 * BIT_PERIOD_S, 'shortest burst that triggers [s]',
          min_value=0.0, max_value=1e-3),
    Param('first_edge_sigma_s', 25e-6, 'jitter of the first edge after a silence (AGC) [s]',
          min_value=0.0, max_value=1e-3),
    Param('edge_sigma_s', 1.5e-6, 'jitter of the other edges [s]', min_value=0.0,
          max_value=1e-4),
    Param('first_edge_delay_s', 0.0, 'mean extra delay of the first edge (AGC bias) [s]',
          min_value=-1e-3, max_value=1e-3),
    Param('noise_burst_rate_hz', 0.0, 'spurious IR bursts per second', min_value=0.0,
          max_value=1e5),
    Param('publish_edges', False, 'also publish the simulated capture stream on beams/edges'),
    Param('seed', -1, 'random seed of the simulation; negative: entropy'),
    Param('ground_truth_timeout_s', 0.5, 'simulate only while the ground truth is fresher than '
          'this [s]', min_value=0.01, max_value=60.0),
    Param('max_catch_up_revolutions', 3, 'revolutions simulated at once when late; older ones '
          'are skipped', min_value=1, max_value=100),
    Param('diagnostics_period_s', 1.0, 'diagnostics period [s]', min_value=0.05,
          max_value=60.0),
    # Fault injection (simulation only; the dynamic ones can be changed at run time with
    # set_parameters) and the turn-rate correction (both sources).
    Param('occluded_beacons', [], 'beacon ids whose light is blocked (an obstacle between them '
          'and the turret); dynamic', read_only=False, check=_fault_check('occluded_beacons')),
    Param('reflection_rate', 0.0, 'share of the detections that are mirror images of a beacon '
          'in reflection_wall (a shiny wall: valid code, wrong bearing); dynamic',
          min_value=0.0, max_value=0.5, read_only=False),
    Param('reflection_wall', [0.0, 2.3, 3.0, 2.3], 'the mirror: two points x1, y1, x2, y2 of '
          'its line in map [m]; dynamic', read_only=False, check=_fault_check('reflection_wall')),
    Param('reflection_gain', 0.5, 'radiant intensity of a mirror image over its beacon\'s [-]; '
          'dynamic', min_value=1e-3, max_value=1.0, read_only=False),
    Param('turn_rate_correction', True, 'angles from the ticks per turn measured between '
          'optical-switch zero references (false: the nominal ticks_per_turn); dynamic',
          read_only=False),
    Param('turret_speed_error', 0.0, 'simulation: relative error of the true turret speed '
          '(motor slip; 0.01 = 1 % fast) [-]', min_value=-0.1, max_value=0.1),
    Param('turn_rate_window', 8, 'zero-reference periods averaged to measure the ticks per turn '
          '[turns]', min_value=1, max_value=1000),
    Param('ground_truth_wait_s', 0.25, 'simulation: the capture waits at most this long behind '
          'the clock for the ground truth covering it (then the pose is extrapolated with the '
          'last twist, counted in chunks_extrapolated) [s]', min_value=0.0, max_value=1.0),
))

# The decoder's parameters are not the simulator's: it does not declare them (a params file
# setting one for it is refused as unknown); it always simulates and publishes beams/edges.
DECODER_ONLY = ('source', 'separation_bits', 'tolerance_bits', 'max_bad_durations', 'min_votes',
                'min_checksums', 'first_edge_slack_bits', 'publish_edges',
                'turn_rate_correction', 'turn_rate_window')
TURRET_SIMULATOR = TURRET_SENSOR.without(DECODER_ONLY, node_name='turret_simulator')
# The parameters settable at run time (set_parameters), all validated by fault_value.
FAULT_PARAMETERS = ('occluded_beacons', 'reflection_rate', 'reflection_wall', 'reflection_gain',
                    'turn_rate_correction')


def receiver_model(values: Mapping[str, Any]) -> ReceiverModel:
    """The optics and receiver of the turret (simulated physics and decoder alike)."""
    return ReceiverModel(
        fov_sigma_rad=math.radians(values['fov_sigma_deg']),
        threshold_w_m2=values['threshold_w_m2'],
        and_hypothesis=values['and_hypothesis'],
        min_burst_s=values['min_burst_s'],
        first_edge_sigma_s=values['first_edge_sigma_s'],
        edge_sigma_s=values['edge_sigma_s'],
        first_edge_delay_s=values['first_edge_delay_s'],
        noise_burst_rate_hz=values['noise_burst_rate_hz'])


def bearings_decoder(values: Mapping[str, Any]) -> BearingsDecoder:
    """The capture stream -> bearings decoder of a ``turret_sensor_node``'s ``values``."""
    return BearingsDecoder(
        timer_hz=values['timer_hz'], ticks_per_turn=values['ticks_per_turn'],
        bit_period_s=values['bit_period_s'], receiver=receiver_model(values),
        settings=DecoderSettings(values['separation_bits'], values['tolerance_bits'],
                                 values['max_bad_durations'], values['min_votes'],
                                 values['first_edge_slack_bits'], values['min_checksums']),
        turn_rate_window=values['turn_rate_window'],
        turn_rate_correction=fault_value('turn_rate_correction',
                                         values['turn_rate_correction']))


def turret_timing(values: Mapping[str, Any], t0_s: float, zero_tick: int) -> SlippingTurretTiming:
    """The simulated turret's timer and motor (its true speed off by ``turret_speed_error``)."""
    return SlippingTurretTiming(timer_hz=values['timer_hz'],
                                ticks_per_turn=values['ticks_per_turn'], t0_s=t0_s,
                                zero_tick=zero_tick, speed_error=values['turret_speed_error'])


def turret_faults(values: Mapping[str, Any]) -> TurretFaults:
    """The simulated faults (ValueError on a value ``fault_value`` refuses)."""
    return TurretFaults(*(fault_value(name, values[name]) for name in
                          ('occluded_beacons', 'reflection_rate', 'reflection_wall',
                           'reflection_gain')))


def turret_mount(values: Mapping[str, Any]) -> tuple[float, float, float]:
    """The turret's position on base_link (x, y, z) [m]."""
    return (values['mount_x'], values['mount_y'], values['mount_z'])
