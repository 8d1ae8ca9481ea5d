"""Virtual viscoelastic (Voigt) links and the repulsion primitive (III-C and III-D,
docs/model.md#4-controller-dw-knn)."""

from __future__ import annotations

import numpy as np

MIN_RANGE = 1e-3  # m; ranges and proximity readings are floored here so 1/sqrt(d) stays finite


def link_vector(ranges: np.ndarray, bearings: np.ndarray, vrel: np.ndarray,
                selected: np.ndarray, k_s: float, k_d: float, d0: float) -> np.ndarray:
    """p_i = sum_j [k_s_ij (d_ij - d0) + k_d_ij v_ij] u(theta_ij), (N, 2).

    ``ranges``, ``bearings``, ``vrel`` are (N, K) for each robot's selected links and
    ``selected`` (N, K) bool marks the ones that exist (fewer than K heard: False).
    k_s_ij = k_s / sqrt(d_ij), k_d_ij = k_d sqrt(k_s_ij). A stretched link pulls i to j.
    """
    d = np.maximum(ranges, MIN_RANGE)
    ks = k_s / np.sqrt(d)
    kd = k_d * np.sqrt(ks)
    mag = np.where(selected, ks * (d - d0) + kd * vrel, 0.0)
    return np.stack([np.sum(mag * np.cos(bearings), axis=1),
                     np.sum(mag * np.sin(bearings), axis=1)], axis=1)


def repulsion_vector(proximity: np.ndarray, angles: np.ndarray, k_r: float, L0: float
                     ) -> np.ndarray:
    """r_i = sum_m k_r (1/L_m - 1/L0) / L_m^2 * (-u(phi_m)) over rays with L_m <= L0, (N, 2).

    ``proximity`` (N, R), inf where no hit; ``angles`` (R,) ray angles in the robot frame.
    """
    L = np.maximum(proximity, MIN_RANGE)
    hit = proximity <= L0
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = np.where(hit, k_r * (1.0 / L - 1.0 / L0) / (L * L), 0.0)
    return -np.stack([mag @ np.cos(angles), mag @ np.sin(angles)], axis=1)
