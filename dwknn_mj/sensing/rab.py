"""Range-and-bearing emulator (docs/model.md#3-range-and-bearing-rab), vectorised over all robots.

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

from .. import kernels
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
    sent    (N, P) uint8 the payload each robot has on the air this step; a broadcast is
            the same bytes for every receiver, so message (i, m) carries sent[sender[i, m]]
    """

    sender: np.ndarray
    range: np.ndarray
    bearing: np.ndarray
    sent: np.ndarray

    @property
    def payload(self) -> np.ndarray:
        """(N, M, P) uint8: each message's payload bytes (zeros in padding)."""
        out = self.sent[np.maximum(self.sender, 0)]
        out[self.sender < 0] = 0
        return out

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


class RabEmulator:
    """Holds the payloads in flight; ``receive`` builds this step's messages from poses.

    Noise (ARGoS's recipe): a random 3D vector, of Gaussian length (sigma ``noise_std``),
    inclination uniform in [0, pi] and azimuth uniform in [0, 2 pi), is added to the true
    planar vector from receiver to sender; range and bearing are read from the sum.
    """

    def __init__(self, params: RabParams, body_radius: float, boxes: np.ndarray, seed: int,
                 payload_bytes: int = PAYLOAD_BYTES):
        self.params = params
        self.payload_bytes = payload_bytes
        self.body_radius = body_radius
        self.boxes = boxes
        self.seed = seed
        self.payloads: np.ndarray | None = None

    def reset(self, n: int) -> None:
        """Forget all payloads: nothing has been sent yet."""
        self.payloads = np.zeros((n, self.payload_bytes), dtype=np.uint8)

    def broadcast(self, payloads: np.ndarray) -> None:
        """Each robot writes its (P,) payload; receivers read it next step."""
        self.payloads = np.array(payloads, dtype=np.uint8, copy=True)

    def links_in_range(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ordered (receiver, sender) pairs in range and in line of sight, sorted."""
        if kernels.HAVE_NUMBA:
            i, j, _ = kernels.rab_visible(np.ascontiguousarray(pos[:, 0]),
                                          np.ascontiguousarray(pos[:, 1]), self.params.range,
                                          self.body_radius, self.boxes, self.params.occlusion)
            return i, j
        return self.links_in_range_numpy(pos)

    def links_in_range_numpy(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference implementation of :meth:`links_in_range` in numpy."""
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
            blocked = segments_blocked(a, b, pos, self.body_radius, self.boxes, table[a])
            n = len(pos)
            key = a * n + b
            blocked_keys = key[blocked]
            pair_key = np.minimum(i, j) * n + np.maximum(i, j)
            visible = ~np.isin(pair_key, blocked_keys)
            i, j = i[visible], j[visible]
        return i, j

    @staticmethod
    def _messages_numpy(pose, i, j, lost, length, incl, azim):
        """Reference for kernels.rab_messages: noise, loss and padding in numpy."""
        n = len(pose)
        pos = pose[:, :2]
        world = pos[j] - pos[i]
        c, s = np.cos(pose[i, 2]), np.sin(pose[i, 2])
        dx = c * world[:, 0] + s * world[:, 1]
        dy = -s * world[:, 0] + c * world[:, 1]
        sx = dx + length * np.sin(incl) * np.cos(azim)
        sy = dy + length * np.sin(incl) * np.sin(azim)
        sz = length * np.cos(incl)
        keep = ~lost
        i, j = i[keep], j[keep]
        rng_range = np.sqrt(sx * sx + sy * sy + sz * sz)[keep]
        rng_bearing = np.arctan2(sy, sx)[keep]
        counts = np.bincount(i, minlength=n)
        m = int(counts.max()) if len(i) else 0
        sender = np.full((n, m), -1, dtype=np.int64)
        rng_out = np.zeros((n, m))
        bearing = np.zeros((n, m))
        if len(i):
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
            col = np.arange(len(i)) - starts[i]
            sender[i, col] = j
            rng_out[i, col] = rng_range
            bearing[i, col] = rng_bearing
        return sender, rng_out, bearing

    def receive(self, pose: np.ndarray, step: int) -> Messages:
        """Messages every robot receives at ``step`` from poses (N, 3)."""
        n = len(pose)
        if self.payloads is None or len(self.payloads) != n:
            self.reset(n)
        pos = pose[:, :2]
        i, j = self.links_in_range(pos)
        rng = step_rng(self.seed, step)
        p = len(i)
        # Fixed stream layout: loss, then noise length, inclination, azimuth, for all
        # candidates in (receiver, sender) order, whether or not they are then lost.
        lost = rng.random(p) < self.params.loss
        length = rng.normal(0.0, self.params.noise_std, p)
        incl = rng.uniform(0.0, np.pi, p)
        azim = rng.uniform(0.0, 2 * np.pi, p)
        if kernels.HAVE_NUMBA:
            sender, rng_out, bearing = kernels.rab_messages(
                np.ascontiguousarray(pose[:, 0]), np.ascontiguousarray(pose[:, 1]),
                np.ascontiguousarray(pose[:, 2]), i, j, lost, length, incl, azim, n)
        else:
            sender, rng_out, bearing = self._messages_numpy(pose, i, j, lost, length, incl,
                                                            azim)
        # broadcast() replaces the array rather than writing into it, so sharing it is safe.
        return Messages(sender, rng_out, bearing, self.payloads)
