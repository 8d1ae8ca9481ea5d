"""Compiled twins of the RAB payload format (``sensing/payload.py``), for kernels that read
and write payloads inside their own loop (the DW-KNN step).

Same bytes and values as the numpy definitions ``payload.encode`` and ``payload.decode``
(tests/test_kernels.py checks that they agree, saturation and NaN included).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit


@njit
def encode_row(density, speed, out):
    """Write one robot's 10-byte payload into ``out`` (P >= 4 uint8, zeroed beyond byte 3):
    density x 1000 as uint16, speed in mm/s as int16, little-endian, rounded half to even
    and saturating; NaN is sent as 0."""
    if math.isnan(density):
        density = 0.0
    if math.isnan(speed):
        speed = 0.0
    rho = min(max(np.rint(density * 1000.0), 0.0), 65535.0)
    v = min(max(np.rint(speed * 1000.0), -32768.0), 32767.0)
    r = np.int64(rho)
    s = np.int64(v) & 0xFFFF  # two's complement of the int16
    out[0] = np.uint8(r & 0xFF)
    out[1] = np.uint8(r >> 8)
    out[2] = np.uint8(s & 0xFF)
    out[3] = np.uint8(s >> 8)
    for b in range(4, len(out)):
        out[b] = 0


@njit
def decode_rows(payload):
    """(N, P) uint8 payloads -> (density (N,), forward speed (N,) m/s)."""
    n = payload.shape[0]
    rho = np.empty(n)
    speed = np.empty(n)
    for i in range(n):
        r = np.int64(payload[i, 0]) | (np.int64(payload[i, 1]) << 8)
        s = np.int64(payload[i, 2]) | (np.int64(payload[i, 3]) << 8)
        if s >= 32768:
            s -= 65536
        rho[i] = r / 1000.0
        speed[i] = s / 1000.0
    return rho, speed
