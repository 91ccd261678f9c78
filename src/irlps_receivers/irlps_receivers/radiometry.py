"""Radiometric link of the first segment: emitter -> line-of-sight channel -> detector (eq. 1-2).

The robot's IRED is a generalized Lambertian source of order n pointing up (u_e = +z); each ceiling
receiver points down (u_r = -z). The photocurrent at receiver i (eq. 1, third form, with scalar
products as the paper's program does):

    I_0i = rho * P_emx * A_s* / D_i^2 * (u_e . u_eri)^n * (-u_eri . u_ri) * Pi(theta_ri / (FOV*/2))

A_s* and FOV* are the effective area and field of view of the out-of-focus lens arrangement
(eq. 2). Line of sight only (the paper keeps a 70 cm band along walls uncovered to avoid multipath;
see ``coverage``). All functions are vectorised over many emitter positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .hardware import HardwareParams

UP = np.array([0.0, 0.0, 1.0])
DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class Optics:
    """Effective detector of eq. (2)."""

    area_m2: float             # A_s*
    fov_half_angle_rad: float  # FOV*/2: the window of eq. (1) is |theta_r| < FOV*/2
    beta: float                # lateral magnification s'/s (< 1), 1 without lens
    object_distance_m: float   # s, the equivalent detection plane in object space (inf w/o lens)


def lens_arrangement(hw: HardwareParams) -> Optics:
    """Effective area and FOV of the detector placed out of focus behind the lens (eq. 2).

    s = f' s' / (f' - s'),  beta = s'/s,  A_s* = A_s / beta^2,
    FOV* half-angle = arctan[(L f' + R_l (f' - s')) / (f'^2 - (f' - s') f')].

    The arctan of eq. (2) is the half-angle of the acceptance cone (the ray angle from the axis at
    which the blur disc of a distant point leaves the detector), so it is used as FOV*/2; it is
    capped at the bare detector's own half-angle. Without lens the bare detector is returned.
    """
    fov_det = math.radians(hw.detector_fov_half_angle_deg)
    if not hw.lens_enabled:
        return Optics(hw.detector_area_m2, fov_det, 1.0, math.inf)
    f = hw.lens_focal_length_mm * 1e-3
    sp = hw.lens_detector_distance_mm * 1e-3
    r_l = hw.lens_radius_mm * 1e-3
    side = hw.detector_side_m
    s = f * sp / (f - sp)                                        # eq. (2)
    beta = sp / s                                                # eq. (2)
    area = hw.detector_area_m2 / beta ** 2                       # eq. (2)
    half = math.atan((side * f + r_l * (f - sp)) / (f * f - (f - sp) * f))  # eq. (2)
    return Optics(area, min(half, fov_det), beta, s)


def link_geometry(emitters: np.ndarray, receivers: np.ndarray,
                  emitter_normal: np.ndarray = UP,
                  receiver_normals: np.ndarray | None = None):
    """Distances and cosines between M emitter positions and N receivers.

    ``emitters`` (M, 3) and ``receivers`` (N, 3) in metres (map frame). Returns ``(D, cos_e,
    cos_r)``, each (M, N): D_i = |r_i - p|, cos(theta_e) = u_e . u_er, cos(theta_r) = -u_er . u_r.
    """
    emitters = np.atleast_2d(np.asarray(emitters, dtype=float))
    receivers = np.atleast_2d(np.asarray(receivers, dtype=float))
    v = receivers[None, :, :] - emitters[:, None, :]            # (M, N, 3) emitter -> receiver
    dist = np.sqrt(np.einsum('mnk,mnk->mn', v, v))
    with np.errstate(invalid='ignore', divide='ignore'):
        u = v / dist[..., None]
    cos_e = np.einsum('mnk,k->mn', u, np.asarray(emitter_normal, dtype=float))
    if receiver_normals is None:     # all pointing down (no (N, 3) broadcast: ~7 µs a call)
        cos_r = -np.einsum('mnk,k->mn', u, DOWN)
    else:
        normals = np.broadcast_to(np.asarray(receiver_normals, dtype=float), receivers.shape)
        cos_r = -np.einsum('mnk,nk->mn', u, normals)
    return dist, cos_e, cos_r


def photocurrent_rms(hw: HardwareParams, emitters: np.ndarray, receivers: np.ndarray, *,
                     emitter_normal: np.ndarray = UP,
                     receiver_normals: np.ndarray | None = None,
                     optics: Optics | None = None) -> np.ndarray:
    """RMS photocurrent I_0i [A] of eq. (1) at each of N receivers for each of M emitter positions.

    Zero outside the effective FOV (the window Pi of eq. 1) and behind the emitter (cos_e <= 0).
    """
    return photocurrent_and_distance(hw, emitters, receivers, emitter_normal=emitter_normal,
                                     receiver_normals=receiver_normals, optics=optics)[0]


def photocurrent_and_distance(hw: HardwareParams, emitters: np.ndarray, receivers: np.ndarray, *,
                              emitter_normal: np.ndarray = UP,
                              receiver_normals: np.ndarray | None = None,
                              optics: Optics | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`photocurrent_rms`, the (M, N) distances D_i [m] it was computed from)."""
    optics = optics or lens_arrangement(hw)
    dist, cos_e, cos_r = link_geometry(emitters, receivers, emitter_normal, receiver_normals)
    visible = (cos_e > 0) & (cos_r > math.cos(optics.fov_half_angle_rad))  # Pi(.) of eq. (1)
    with np.errstate(invalid='ignore', divide='ignore'):
        current = (hw.responsivity_a_per_w * hw.emitter_radiant_intensity_w_per_sr
                   * optics.area_m2 / dist ** 2
                   * np.clip(cos_e, 0.0, None) ** hw.emitter_lambertian_order * cos_r)  # eq. (1)
    return np.where(visible, current, 0.0), dist
