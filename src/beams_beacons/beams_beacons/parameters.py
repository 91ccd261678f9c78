"""The beacon node's parameters (one table, no ROS).

``BEACON`` is what the beacon node declares (``interfaces_py.params.declare_schema``). The offline
pipeline builds its beacons from the scenario, not from these parameters; the table is here so
that every node's parameters are declared the same way, next to the code family they configure.
"""

from __future__ import annotations

from interfaces_py.param_schema import Param, ParamSchema

from .codes import BIT_PERIOD_S, MAX_CODE_BITS

__all__ = ['BEACON']

BEACON = ParamSchema('beacon_node', (
    Param('id', 1, 'unique beacon id', min_value=0, max_value=2 ** 31 - 1),
    Param('position', [0.0, 0.0, 0.35], 'beacon x, y, z in map [m]'),
    Param('code', '', "OOK code as a '0'/'1' string; empty: use code_index"),
    Param('code_index', 0, 'i of C_i = 1^i 0 1^(2Nc-i) 0 (eq. 6); 0: the beacon id',
          min_value=0, max_value=MAX_CODE_BITS),
    Param('n_codes', 5, 'Nc, number of codes of the family', min_value=1,
          max_value=(MAX_CODE_BITS - 2) // 2),
    Param('bit_period_s', BIT_PERIOD_S, 'bit duration T_b [s]', min_value=1e-6, max_value=1e-3),
    Param('power', 0.04, 'peak radiant intensity [W/sr]', min_value=1e-6, max_value=100.0),
    Param('clock_drift_ppm', 0.0, 'beacon clock drift [ppm] (simulation; 0 for a real beacon)',
          min_value=-1000.0, max_value=1000.0),
    Param('initial_phase', -1.0, 'emission phase at start [s], in [0, code period); negative: '
          'random (beacons are not synchronised)'),
    Param('startup_check_s', 0.5, 'listen this long for a beacon with the same id before '
          'publishing [s]', min_value=0.0, max_value=30.0),
    Param('seed', -1, 'seed of the random initial phase; negative: entropy'),
))
