"""The 10-byte RAB payload (docs/model.md#3-range-and-bearing-rab), encoded and decoded for real.

Bytes 0-1: density x 1000 as uint16 (rounded, saturating at 65535).
Bytes 2-3: forward speed in mm/s as int16 (rounded, saturating).
Bytes 4-9: zero. Little-endian.
"""

from __future__ import annotations

import numpy as np

PAYLOAD_BYTES = 10
_DTYPE = np.dtype([("rho", "<u2"), ("speed", "<i2"), ("pad", "u1", (6,))])


def encode(density: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """(N,) density and (N,) forward speed (m/s) -> (N, 10) uint8 payloads."""
    density = np.asarray(density, dtype=float)
    speed = np.asarray(speed, dtype=float)
    density = np.where(np.isnan(density), 0.0, density)  # +-inf saturate below
    speed = np.where(np.isnan(speed), 0.0, speed)
    rec = np.zeros(density.shape, dtype=_DTYPE)
    rec["rho"] = np.clip(np.rint(density * 1000.0), 0, 65535).astype(np.uint16)
    rec["speed"] = np.clip(np.rint(speed * 1000.0), -32768, 32767).astype(np.int16)
    return rec.view(np.uint8).reshape(*density.shape, PAYLOAD_BYTES)


def decode(payload: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 10) uint8 payloads -> (density, forward speed in m/s), each (...)."""
    payload = np.ascontiguousarray(payload, dtype=np.uint8)
    rec = payload.reshape(-1, PAYLOAD_BYTES).view(_DTYPE).reshape(payload.shape[:-1])
    return rec["rho"].astype(float) / 1000.0, rec["speed"].astype(float) / 1000.0
