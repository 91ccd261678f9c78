"""The receivers node's parameters (one table, no ROS) and the cell they describe.

``RECEIVERS`` is what the node declares (``interfaces_py.params.declare_schema``) and what the
offline pipeline resolves a system file's parameters against; :func:`cell_layout`,
:func:`hardware_path` and :func:`single_emitter_cell` turn resolved values (the scenario's
binding applied) into the cell the node and the offline pipeline measure with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from interfaces_py import frames
from interfaces_py.errors import ConfigError
from interfaces_py.param_schema import Param, ParamSchema

from .cell import ReceiverCell, square_cell
from .hardware import HardwareParams, default_hardware_path
from .measurement import SingleEmitterCell

__all__ = ['RECEIVERS', 'CellLayout', 'cell_layout', 'hardware_path', 'single_emitter_cell']


def _pair(value: list, _values) -> None:
    if len(value) != 2:
        raise ValueError(f'expected [x, y], got {value}')


def _triples(value: list, _values) -> None:
    if len(value) < 3 or len(value) % 3:
        raise ValueError(f'expected x, y, z triples, got {len(value)} numbers')


def _default_layout(values: Mapping[str, Any]) -> list[float]:
    """Four corners then the centre of the cell the cell_* parameters describe."""
    return square_cell(values['cell_center_m'], values['cell_side_m'],
                       values['ceiling_height_m']).ravel().tolist()


def _one_id_per_receiver(value: list, values: Mapping[str, Any]) -> None:
    n = len(values['receiver_positions_m']) // 3
    if len(value) != n or len(set(value)) != len(value):
        raise ValueError(f'expected {n} distinct ids, got {value}')


def _xyz(value: list, _values) -> None:
    if len(value) != 3:
        raise ValueError(f'expected [x, y, z], got {value}')


RECEIVERS = ParamSchema('irlps_receivers', (
    Param('hardware_file', '', 'hardware YAML (units in key names); empty = the package '
          'config/irlps_hardware.yaml'),
    Param('scenario_file', '', 'scenario YAML: receivers, emitter offsets and the IR-LPS slot '
          'plan are taken from it when set (empty = the parameters below)'),
    Param('rate_hz', 10.0, 'DPOA batch rate [Hz] (single robot; the slot plan sets it for '
          'several)', min_value=0.1, max_value=1000.0),
    Param('robot_namespaces', [], 'robots served by this cell, one namespace each (e.g. '
          '[/robot1, /robot2]); empty = one robot, relative topics'),
    Param('slot_s', 0.1, 'IR-LPS time slot length [s] (several robots)', min_value=1e-3,
          max_value=10.0),
    Param('slot_order', [], 'robot namespace of each slot of a cycle (may repeat a robot); '
          'empty = robot_namespaces'),
    Param('slot_guard_s', 0.001, 'switch-over guard: the DPOAs of a slot are read this long '
          'before its end [s]', min_value=0.0, max_value=1.0),
    Param('pose_wait_s', 0.25, 'several robots: how long to wait for a pose after a slot\'s '
          'readout instant before giving the slot up [s]', min_value=0.0, max_value=10.0),
    Param('cell_center_m', [1.5, 1.0], 'cell centre x, y in map [m] (used for the default '
          'receiver layout)', check=_pair),
    Param('cell_side_m', 3.0, 'separation of the corner receivers [m] (default layout)',
          min_value=0.1, max_value=100.0),
    Param('ceiling_height_m', 3.0, 'receiver height [m] (default layout)', min_value=0.1,
          max_value=100.0),
    Param('receiver_positions_m', _default_layout, 'receiver positions in map, flat [x1, y1, z1, '
          'x2, ...] [m]; default: four corners then the centre of the cell', check=_triples),
    Param('receiver_ids', lambda v: list(range(1, len(v['receiver_positions_m']) // 3 + 1)),
          'receiver ids, one per receiver (default 1..N)', min_value=0, max_value=2 ** 32 - 1,
          check=_one_id_per_receiver),
    Param('emitter_offset_m', [0.0, 0.0, 0.5], 'emitter position on base_link x, y, z [m] '
          '(Table I: 0.5 m high)', check=_xyz),
    Param('main_receiver_id', -1, 'main (reference) receiver: -1 = the best signal (Section '
          'II-A); a receiver id = that receiver wherever it is above threshold (Section VII: '
          'the centre RP5), else the best signal', min_value=-1, max_value=2 ** 32 - 1),
    Param('seed', -1, 'noise seed (-1 = random)', min_value=-1),
    Param('frame_id', frames.MAP, 'map frame of poses and receivers'),
    Param('pose_timeout_s', 1.0, 'no pose for this long = stale [s]', min_value=0.0),
    Param('coverage_grid_m', 0.05, 'resolution of the published CI grid [m]', min_value=0.001,
          max_value=10.0),
    Param('coverage_margin_m', 0.0, 'CI grid extends beyond the table (the scenario\'s) or the '
          'receivers by this much [m]', min_value=0.0),
    Param('wall_margin_m', 0.0, 'band along the grid border excluded from coverage (walls; '
          'paper: 0.7 m) [m]', min_value=0.0),
    Param('apply_f4_lag', True, 'lag the true ranges through the first-order F4 (Section V-B: '
          'movement error)'),
    Param('diagnostics_period_s', 1.0, 'diagnostics period [s]', min_value=0.05),
    # Fault injection (run time): every receiver loses the emitters (issue 6, row 3).
    Param('blackout', False, 'fault injection, settable at run time: no receiver gets any '
          'emitter, no DPOA is published', read_only=False),
))


@dataclass(frozen=True)
class CellLayout:
    """The receivers of the cell: positions (N, 3) [m, map], their ids, the index of the fixed
    main receiver (None: the best signal)."""

    receivers: np.ndarray
    ids: list[int]
    main_index: int | None


def cell_layout(values: Mapping[str, Any], node: str) -> CellLayout:
    """The cell of node ``node``'s resolved ``values`` (the scenario's binding applied);
    ConfigError naming the parameter."""
    where = f'parameter {node}'
    receivers = np.asarray(values['receiver_positions_m'], dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(receivers)):
        raise ConfigError(f'{where}.receiver_positions_m: must be finite')
    ids = list(values['receiver_ids'])
    main_id = values['main_receiver_id']
    if main_id >= 0 and main_id not in ids:
        raise ConfigError(f'{where}.main_receiver_id: {main_id} is not a receiver id '
                          f'({", ".join(map(str, ids))}); -1 = best signal')
    return CellLayout(receivers, ids, ids.index(main_id) if main_id >= 0 else None)


def hardware_path(values: Mapping[str, Any]) -> str:
    """The hardware YAML the node loads: ``hardware_file``, else the package's."""
    return values['hardware_file'] or str(default_hardware_path())


def single_emitter_cell(values: Mapping[str, Any], node: str, hardware: HardwareParams,
                        rng: np.random.Generator) -> SingleEmitterCell:
    """The cell measuring one robot's emitter (single-robot mode)."""
    layout = cell_layout(values, node)
    return SingleEmitterCell(ReceiverCell(hardware, layout.receivers,
                                          main_receiver=layout.main_index),
                             layout.ids, rng, f4_lag=values['apply_f4_lag'])
