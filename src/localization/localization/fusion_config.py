"""FusionConfig: the parameters of the fusion core (localization.fusion.FusionCore).

Why a module of its own: the core's parts (odometry_buffer, measurement_log, initialisation,
fixes) read these parameters too, and they must not import the core that composes them. The
values are validated once, here; units are in the field names and the class docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .motion import OdometryNoise

__all__ = ['FusionConfig']


@dataclass(frozen=True)
class FusionConfig:
    """Parameters of FusionCore (units in the names / comments).

    turret_offset: BeAMS turret pose on base_link (x [m], y [m], yaw [rad]);
    emitter_offset: IR-LPS emitter position on base_link (x, y, z) [m] (z = emitter height above
    the floor; base_link is on the floor, z = 0 in map);
    noise: odometry increment noise model (motion.OdometryNoise);
    gate_probability: χ² gate probability of the Mahalanobis test (per measurement dimension);
    history_s / max_history: rewind window [s] / maximum number of stored entries;
    odom_history_s: odometry kept beyond the rewind window [s];
    max_extrapolation_s: constant-velocity odometry extrapolation limit [s];
    dead_reckoning_timeout_s: no accepted absolute measurement for longer -> 'dead_reckoning';
    kidnap_window_s, kidnap_min_rejections, kidnap_reject_fraction: kidnap detection (see doc);
    fix_probability: χ² probability for the residual test of a revolution / TDOA fix;
    fix_max_position_std [m], fix_max_heading_std [rad]: a fix worse than this does not
    initialise the filter; init_cov_inflation: the fix covariance is multiplied by this when
    (re)initialising; fix_max_age_s: how old a fix may be to re-initialise after a kidnap;
    tdoa_init_min_travel [m], tdoa_init_max_age_s [s]: TDOA-only initialisation (two fixes);
    bearing_variance_floor [rad²]: lower bound applied to every bearing variance;
    reinitialised_status_s [s]: how long status says 'reinitialised' after a re-initialisation."""

    turret_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    emitter_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: OdometryNoise = field(default_factory=OdometryNoise)
    gate_probability: float = 0.999
    history_s: float = 2.0
    max_history: int = 4000
    odom_history_s: float = 3.0
    max_extrapolation_s: float = 0.1
    dead_reckoning_timeout_s: float = 1.0
    kidnap_window_s: float = 0.5
    kidnap_min_rejections: int = 10
    kidnap_reject_fraction: float = 0.8
    fix_probability: float = 0.999
    fix_max_position_std: float = 0.10
    fix_max_heading_std: float = 0.10
    init_cov_inflation: float = 1.0
    fix_max_age_s: float = 0.5
    tdoa_init_min_travel: float = 0.3
    tdoa_init_max_age_s: float = 10.0
    bearing_variance_floor: float = 0.0
    reinitialised_status_s: float = 1.0

    def __post_init__(self) -> None:
        if len(self.turret_offset) != 3 or not all(math.isfinite(v) for v in self.turret_offset):
            raise ValueError('turret_offset must be 3 finite numbers (x [m], y [m], yaw [rad])')
        if len(self.emitter_offset) != 3 or not all(math.isfinite(v)
                                                    for v in self.emitter_offset):
            raise ValueError('emitter_offset must be 3 finite numbers (x, y, z) [m]')
        positive = ('history_s', 'odom_history_s', 'dead_reckoning_timeout_s', 'kidnap_window_s',
                    'fix_max_position_std', 'fix_max_heading_std', 'init_cov_inflation',
                    'fix_max_age_s', 'tdoa_init_min_travel', 'tdoa_init_max_age_s',
                    'reinitialised_status_s')
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v!r}')
        for name in ('gate_probability', 'fix_probability'):
            v = getattr(self, name)
            if not 0.0 < v < 1.0:
                raise ValueError(f'{name} must be in (0, 1), got {v!r}')
        if not 0.0 < self.kidnap_reject_fraction <= 1.0:
            raise ValueError('kidnap_reject_fraction must be in (0, 1]')
        if self.kidnap_min_rejections < 1 or self.max_history < 1:
            raise ValueError('kidnap_min_rejections and max_history must be >= 1')
        if not (math.isfinite(self.max_extrapolation_s) and self.max_extrapolation_s >= 0):
            raise ValueError('max_extrapolation_s must be finite and >= 0')
        if not (math.isfinite(self.bearing_variance_floor) and self.bearing_variance_floor >= 0):
            raise ValueError('bearing_variance_floor must be finite and >= 0 [rad²]')
