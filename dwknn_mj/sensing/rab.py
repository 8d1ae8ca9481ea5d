"""Range-and-bearing emulator (SPEC section 3), vectorised over all robots.

Computed from poses alone, so both backends share it. Each step every robot receives one
message from each other robot that is strictly within range, in line of sight (no other
body or wall crosses the segment between the two RAB points) and not dropped. The range
and bearing carry ARGoS's noise; the payload is the one its sender wrote at the end of the
previous step.

Randomness: step ``t`` draws from its own generator, seeded by ``(seed, "rab", t)``, in
the order of the candidate pairs sorted by (receiver, sender). Same seed, same messages;
and the stream at step ``t`` does not depend on what earlier steps consumed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import RabParams
from ..geometry import neighbour_table, segments_blocked
from .payload import PAYLOAD_BYTES

RAB_STREAM = 0x5241_4200  # "RAB" tag for the per-step seed sequence


@dataclass
class Messages:
    """What each robot received this step; padded to M columns per receiver.

    sender  (N, M) int   sender id (ground truth, for ties and bookkeeping); -1 pads
    range   (N, M) float measured centre-to-centre range, m
    bearing (N, M) float measured bearing in the receiver's frame, rad in (-pi, pi]
    payload (N, M, 10) uint8
    """

    sender: np.ndarray
    range: np.ndarray
    bearing: np.ndarray
    payload: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.sender >= 0

    @property
    def count(self) -> np.ndarray:
        """Messages received per robot, (N,)."""
        return np.sum(self.sender >= 0, axis=1)


def step_rng(seed: int, step: int, stream: int = RAB_STREAM) -> np.random.Generator:
    """The generator for one step of one random stream."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, stream, step])))


def noisy_vectors(dx: np.ndarray, dy: np.ndarray, std: float, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """ARGoS's RAB noise: add a random 3D vector (Gaussian length, inclination uniform in
    [0, pi], azimuth uniform in [0, 2 pi)) to the planar vector (dx, dy, 0); return the
    noisy (range, bearing)."""
    p = len(dx)
    length = rng.normal(0.0, std, p)
    incl = rng.uniform(0.0, np.pi, p)
    azim = rng.uniform(0.0, 2 * np.pi, p)
    sx = dx + length * np.sin(incl) * np.cos(azim)
    sy = dy + length * np.sin(incl) * np.sin(azim)
    sz = length * np.cos(incl)
    return np.sqrt(sx * sx + sy * sy + sz * sz), np.arctan2(sy, sx)


class RabEmulator:
    """Holds the payloads in flight; ``receive`` builds this step's messages from poses."""

    def __init__(self, params: RabParams, body_radius: float, boxes: np.ndarray, seed: int):
        self.params = params
        self.body_radius = body_radius
        self.boxes = boxes
        self.seed = seed
        self.payloads: np.ndarray | None = None

    def reset(self, n: int) -> None:
        """Forget all payloads: nothing has been sent yet."""
        self.payloads = np.zeros((n, PAYLOAD_BYTES), dtype=np.uint8)

    def broadcast(self, payloads: np.ndarray) -> None:
        """Each robot writes its (10,) payload; receivers read it next step."""
        self.payloads = np.array(payloads, dtype=np.uint8, copy=True)

    def links_in_range(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ordered (receiver, sender) pairs in range and in line of sight, sorted."""
        r = self.params.range
        # Blockers must lie within reach of the segment: range + one body radius.
        i, j, table = neighbour_table(pos, r + self.body_radius)
        d = np.linalg.norm(pos[j] - pos[i], axis=1)
        keep = d < r
        i, j = i[keep], j[keep]
        if self.params.occlusion and len(i):
            # Test each unordered pair once, then mirror.
            fwd = i < j
            a, b = i[fwd], j[fwd]
            blocked = segments_blocked(pos[a], pos[b], a, b, pos, self.body_radius, self.boxes,
                                       table[a])
            n = len(pos)
            key = a * n + b
            blocked_keys = key[blocked]
            pair_key = np.minimum(i, j) * n + np.maximum(i, j)
            visible = ~np.isin(pair_key, blocked_keys)
            i, j = i[visible], j[visible]
        return i, j

    def receive(self, pose: np.ndarray, step: int) -> Messages:
        """Messages every robot receives at ``step`` from poses (N, 3)."""
        n = len(pose)
        if self.payloads is None or len(self.payloads) != n:
            self.reset(n)
        pos = pose[:, :2]
        i, j = self.links_in_range(pos)
        rng = step_rng(self.seed, step)
        p = len(i)
        # Draw loss first, then noise, always for all candidates (fixed stream layout).
        lost = rng.random(p) < self.params.loss
        world = pos[j] - pos[i]
        c, s = np.cos(pose[i, 2]), np.sin(pose[i, 2])
        dx = c * world[:, 0] + s * world[:, 1]
        dy = -s * world[:, 0] + c * world[:, 1]
        rng_range, rng_bearing = noisy_vectors(dx, dy, self.params.noise_std, rng)
        i, j = i[~lost], j[~lost]
        rng_range, rng_bearing = rng_range[~lost], rng_bearing[~lost]

        counts = np.bincount(i, minlength=n)
        m = int(counts.max()) if len(i) else 0
        sender = np.full((n, m), -1, dtype=np.intp)
        rng_out = np.zeros((n, m))
        bearing = np.zeros((n, m))
        payload = np.zeros((n, m, PAYLOAD_BYTES), dtype=np.uint8)
        if len(i):
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
            col = np.arange(len(i)) - starts[i]
            sender[i, col] = j
            rng_out[i, col] = rng_range
            bearing[i, col] = rng_bearing
            payload[i, col] = self.payloads[j]
        return Messages(sender, rng_out, bearing, payload)
