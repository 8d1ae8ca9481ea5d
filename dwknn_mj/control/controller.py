"""The DW-KNN aggregation controller (SPEC section 4), composed from the pure pieces.

The only state carried between steps is what a real robot would keep: its own last
commanded forward speed and, in ``range_rate`` mode, last step's measured ranges.
"""

from __future__ import annotations

import numpy as np

from .. import kernels
from ..config import ControllerParams, RobotParams
from ..sensing import payload as pl
from .base import Action, Observation
from .links import link_vector, repulsion_vector
from .motion import wheel_speeds
from .selection import dwknn_weights, select_k
from .sph import sph_density


class DWKNNController:
    """DW-KNN (or, with ``selection='knn'``, plain KNN) with virtual viscoelastic links."""

    def __init__(self, params: ControllerParams, robot: RobotParams, dt: float):
        self.p = params
        self.robot = robot
        self.dt = dt
        self.angles = np.asarray(robot.prox_angles())
        self.speed = np.zeros(0)
        self.prev_range: np.ndarray | None = None

    def reset(self, n: int) -> None:
        self.speed = np.zeros(n)
        self.prev_range = np.full((n, n), np.nan) if self.p.v_mode == "range_rate" else None

    def relative_speed(self, msgs_range: np.ndarray, sender: np.ndarray,
                       sender_speed: np.ndarray) -> np.ndarray:
        """v_ij per message (N, M): literal v_i - v_j, or the measured range rate."""
        if self.p.v_mode == "literal":
            return self.speed[:, None] - sender_speed
        n = len(sender)
        rows = np.broadcast_to(np.arange(n)[:, None], sender.shape)
        valid = sender >= 0
        prev = np.where(valid, self.prev_range[rows, np.maximum(sender, 0)], np.nan)
        rate = np.where(np.isnan(prev), 0.0, (msgs_range - prev) / self.dt)
        self.prev_range.fill(np.nan)
        self.prev_range[rows[valid], sender[valid]] = msgs_range[valid]
        return rate

    def step(self, obs: Observation) -> Action:
        m = obs.messages
        n = len(m.sender)
        if len(self.speed) != n:
            self.reset(n)
        valid = m.valid
        p = self.p
        if kernels.HAVE_NUMBA:
            density = kernels.sph_density(np.ascontiguousarray(m.range, dtype=float),
                                          np.ascontiguousarray(m.sender, dtype=np.int64), p.h)
        else:
            density = sph_density(m.range, valid, p.h)
        # Every receiver reads the same broadcast bytes: decode each sender's once.
        rho_sent, v_sent = pl.decode(m.sent)
        src = np.maximum(m.sender, 0)
        rho_j, v_j = rho_sent[src], v_sent[src]
        vrel = self.relative_speed(m.range, m.sender, v_j)

        if obs.step == 0:  # senses and broadcasts only: no density has been received yet
            wheels = np.zeros((n, 2))
            self.speed = np.zeros(n)
            links = np.full((n, p.k), -1, dtype=np.intp)
            return Action(wheels, links, pl.encode(density, self.speed), density, self.speed)

        weights = dwknn_weights(m.range, rho_j) if p.selection == "dwknn" else m.range
        cols = select_k(weights, m.range, m.sender, p.k)  # (N, K)
        selected = cols >= 0
        if m.sender.shape[1]:
            c = np.maximum(cols, 0)
            links = np.where(selected, np.take_along_axis(m.sender, c, axis=1), -1)
            d_sel = np.take_along_axis(m.range, c, axis=1)
            b_sel = np.take_along_axis(m.bearing, c, axis=1)
            v_sel = np.take_along_axis(vrel, c, axis=1)
        else:
            links = np.full((n, p.k), -1)
            d_sel = b_sel = v_sel = np.zeros((n, p.k))

        a = link_vector(d_sel, b_sel, v_sel, selected, p.k_s, p.k_d, p.d0)
        a += repulsion_vector(obs.proximity, self.angles, p.k_r, p.L0)
        wheels, v, _ = wheel_speeds(a, p.v_max, p.omega_max, p.k_w, self.robot.wheel_base)
        self.speed = v
        return Action(wheels, links.astype(np.intp), pl.encode(density, v), density, v)
