"""Motion control: control vector -> wheel rim speeds (docs/model.md#4-controller-dw-knn, III-E)."""

from __future__ import annotations

import numpy as np


def wheel_speeds(a: np.ndarray, v_max: float, omega_max_deg: float, k_w: float,
                 wheel_base: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 2) control vectors in the robot frame -> (wheels (N, 2) [left, right] m/s,
    forward speed v (N,) m/s, angular speed omega (N,) rad/s, counter-clockwise).

    alpha = atan2(a_y, a_x) (0 for a zero or non-finite vector: go straight);
    omega_deg = clip(k_w deg(alpha), +-omega_max); v = v_max / sqrt(|omega_deg| + 1).
    """
    a = np.asarray(a, dtype=float)
    finite = np.all(np.isfinite(a), axis=1)
    ax = np.where(finite, a[:, 0], 1.0)
    ay = np.where(finite, a[:, 1], 0.0)
    alpha = np.where((ax == 0) & (ay == 0), 0.0, np.arctan2(ay, ax))
    omega_deg = np.clip(k_w * np.degrees(alpha), -omega_max_deg, omega_max_deg)
    v = v_max / np.sqrt(np.abs(omega_deg) + 1.0)
    omega = np.radians(omega_deg)
    half = wheel_base / 2.0
    wheels = np.stack([v - half * omega, v + half * omega], axis=1)
    return wheels, v, omega
