"""The robot_sim node's parameters (one table, no ROS) and the settings of its simulated base.

``ROBOT_SIM`` is what the node declares (``interfaces_py.params.declare_schema``) and what the
offline pipeline resolves a system file's parameters against; :func:`base_settings` gives both
the same step and noise seed. The trajectory and the noise model are the scenario's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from interfaces_py.param_schema import Param, ParamSchema

__all__ = ['ROBOT_SIM', 'BaseSettings', 'base_settings']

ROBOT_SIM = ParamSchema('robot_sim', (
    Param('scenario_file', '', 'scenario YAML (trajectory, initial pose, odometry noise)'),
    Param('rate_hz', 50.0, 'ground truth / odometry rate (Hz)', min_value=1.0, max_value=1000.0),
    Param('seed', -1, 'random seed of the odometry noise (-1: random)', min_value=-1),
    Param('publish_odom', True, 'publish wheel odometry'),
))


@dataclass(frozen=True)
class BaseSettings:
    """How the simulated base is stepped: ``rate_hz`` ground-truth / odometry samples a second,
    the odometry noise drawn from ``seed`` (None: entropy), odometry published or not."""

    rate_hz: float
    seed: int | None
    publish_odom: bool

    @property
    def step_s(self) -> float:
        """The nominal time step of the base [s]."""
        return 1.0 / self.rate_hz


def base_settings(values: Mapping[str, Any]) -> BaseSettings:
    """The base's settings from the node's resolved parameter ``values``."""
    return BaseSettings(values['rate_hz'], None if values['seed'] < 0 else values['seed'],
                        values['publish_odom'])
