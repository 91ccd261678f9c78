"""The localization node's parameters (one table, no ROS) and the settings they give its cores.

``LOCALIZATION`` is what the node declares (``interfaces_py.params.declare_schema``) and what
the offline pipeline resolves a system file's parameters against; :func:`localization_settings`
turns the resolved values (after the scenario's binding) into the FusionCore, consistency and
input-rule settings, for both.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from interfaces_py import frames
from interfaces_py.errors import ConfigError
from interfaces_py.param_schema import Param, ParamSchema

from .consistency import ConsistencyConfig
from .fusion_config import FusionConfig
from .motion import OdometryNoise

__all__ = ['LOCALIZATION', 'LocalizationSettings', 'localization_settings', 'receiver_layout']

LOCALIZATION = ParamSchema('localization', (
    Param('scenario_file', '', 'scenario YAML: sensor mounting offsets are taken from its robot '
          'section when set'),
    Param('map_frame', frames.MAP, 'frame of the published pose'),
    Param('odom_frame', frames.ODOM, 'frame of the odometry input'),
    Param('base_link_frame', frames.BASE_LINK, 'robot body frame'),
    Param('turret_frame', frames.TURRET, 'frame of the bearings input'),
    Param('use_beams', True, 'fuse BeAMS bearings'),
    Param('use_irlps', True, 'fuse IR-LPS range differences'),
    Param('turret_offset', [0.0, 0.0, 0.0], 'turret pose on base_link: x [m], y [m], yaw [rad]'),
    Param('emitter_offset', [0.0, 0.0, 0.5], 'IR emitter position on base_link: x, y, z [m] '
          '(z = height above the floor)'),
    Param('process_noise_alphas', [], 'odometry increment noise alpha1..alpha5: rad²/rad, '
          'rad²/m, m²/m, m²/rad, m²/m. Unset (empty): derived from the scenario\'s '
          'noise.odometry (x1.5 margin) when scenario_file is set, else from the default '
          'scenario\'s', min_value=0.0),
    Param('process_noise_floor', [1e-8, 1e-8], 'time floor of the process noise: q_xy [m²/s], '
          'q_theta [rad²/s]', min_value=0.0),
    Param('mahalanobis_gate_probability', 0.999, 'chi-square probability of the Mahalanobis '
          'gate of every measurement', min_value=0.5, max_value=0.999999),
    Param('history_length', 2.0, 'rewind/replay window for late measurements [s]',
          min_value=0.1, max_value=30.0),
    Param('max_future_stamp_s', 0.5, 'drop inputs stamped further in the future than this [s]',
          min_value=0.0),
    Param('max_stamp_age_s', 5.0, 'drop inputs older than this [s]', min_value=0.0),
    Param('sensor_timeout', 1.0, 'no absolute measurement for longer: status dead_reckoning '
          '[s]', min_value=0.01),
    Param('kidnap_window_s', 0.5, 'window of the kidnap detector [s]', min_value=0.05),
    Param('kidnap_min_rejections', 10, 'gated measurements within the window that declare a '
          'kidnapping', min_value=1),
    Param('kidnap_reject_fraction', 0.8, 'share of gated measurements within the window that '
          'declares a kidnapping', min_value=0.01, max_value=1.0),
    Param('bearing_variance_floor', 0.0, 'lower bound of every bearing variance [rad²]',
          min_value=0.0),
    Param('receiver_ids', [], 'IR-LPS receiver ids of the cell, with receiver_positions_m: a '
          'DPOA record naming another receiver, or placing one elsewhere, is dropped '
          '(unknown_receiver). Empty: the scenario\'s receivers when scenario_file is set, else '
          'no check'),
    Param('receiver_positions_m', [], 'x, y, z [m] in map of each receiver of receiver_ids (3 '
          'numbers per receiver)'),
    Param('receiver_position_tolerance_m', 0.01, 'a DPOA record whose receiver or reference '
          'position differs from the known layout by more than this is dropped [m]',
          min_value=0.0, max_value=1.0),
    Param('stream_timeout_s', 1.0, 'an enabled input silent for longer is reported as degraded '
          'in diagnostics [s]', min_value=0.05),
    Param('diagnostics_period_s', 1.0, 'diagnostics publication period [s]', min_value=0.05),
    Param('consistency_window_s', 3.0, 'window of the run-time consistency checks (NIS per '
          'sensor, unknown receivers / beacons) [s]', min_value=0.5, max_value=60.0),
))


@dataclass(frozen=True)
class LocalizationSettings:
    """What the localization's cores are built with: FusionCore's ``fusion``, the consistency
    monitor's ``consistency``, and LocalizationInputs' receiver layout ({id: (x, y, z)} or None:
    no check) and tolerance [m]."""

    fusion: FusionConfig
    consistency: ConsistencyConfig
    receiver_layout: dict[int, np.ndarray] | None
    receiver_tolerance_m: float


def receiver_layout(node: str, ids: list, positions: list) -> dict[int, np.ndarray] | None:
    """The receiver_ids / receiver_positions_m parameters of node ``node`` (its fully qualified
    name) as {id: (x, y, z)}, None if both are unset; ConfigError naming the parameter."""
    where = f'parameter {node}'
    if not ids and not positions:
        return None
    if not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < 2 ** 32
               for i in ids):
        raise ConfigError(f'{where}.receiver_ids: expected a list of integers in '
                          f'[0, 2^32), got {list(ids)!r}')
    if len(set(ids)) != len(ids):
        raise ConfigError(f'{where}.receiver_ids: ids must be unique, got {list(ids)}')
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
               for v in positions):
        raise ConfigError(f'{where}.receiver_positions_m: expected finite numbers [m], got '
                          f'{list(positions)!r}')
    if len(positions) != 3 * len(ids) or not ids:
        raise ConfigError(f'{where}.receiver_positions_m: expected 3 numbers (x, y, z) per '
                          f'receiver of receiver_ids ({3 * len(ids)}), got {len(positions)}')
    xyz = np.asarray(positions, dtype=float).reshape(-1, 3)
    return {int(i): xyz[k] for k, i in enumerate(ids)}


def localization_settings(values: Mapping[str, Any], node: str,
                          wheel_odometry_noise: Mapping[str, float]) -> LocalizationSettings:
    """The settings of node ``node``'s cores from its resolved parameter ``values`` (the
    scenario's binding applied). ``wheel_odometry_noise``: the scenario's ``noise.odometry``
    (or the default scenario's), from which the process noise is derived unless
    ``process_noise_alphas`` is set. ConfigError naming the parameter."""
    where = f'parameter {node}'
    alphas = values['process_noise_alphas']
    odometry_noise = OdometryNoise.from_wheel_odometry(**wheel_odometry_noise)
    if alphas:
        if len(alphas) != 5:
            raise ConfigError(f'{where}.process_noise_alphas: expected 5 numbers, got '
                              f'{len(alphas)}')
        if not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in alphas):
            raise ConfigError(f'{where}.process_noise_alphas: expected numbers, got {alphas!r}')
        odometry_noise = OdometryNoise(*(float(a) for a in alphas))
    turret, emitter, q = (values['turret_offset'], values['emitter_offset'],
                          values['process_noise_floor'])
    for name, value, n in (('turret_offset', turret, 3), ('emitter_offset', emitter, 3),
                           ('process_noise_floor', q, 2)):
        if len(value) != n:
            raise ConfigError(f'{where}.{name}: expected {n} numbers, got {len(value)}')
    try:
        fusion = FusionConfig(
            turret_offset=tuple(turret), emitter_offset=tuple(emitter),
            noise=dataclasses.replace(odometry_noise, q_xy=q[0], q_theta=q[1]),
            gate_probability=values['mahalanobis_gate_probability'],
            history_s=values['history_length'],
            dead_reckoning_timeout_s=values['sensor_timeout'],
            kidnap_window_s=values['kidnap_window_s'],
            kidnap_min_rejections=values['kidnap_min_rejections'],
            kidnap_reject_fraction=values['kidnap_reject_fraction'],
            bearing_variance_floor=values['bearing_variance_floor'])
    except ValueError as exc:
        raise ConfigError(f'node {node}: {exc}') from exc
    return LocalizationSettings(
        fusion=fusion,
        consistency=ConsistencyConfig(window_s=values['consistency_window_s']),
        receiver_layout=receiver_layout(node, values['receiver_ids'],
                                        values['receiver_positions_m']),
        receiver_tolerance_m=values['receiver_position_tolerance_m'])
