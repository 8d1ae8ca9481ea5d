"""A user controller in one file: a random walk with obstacle avoidance.

Run it on either backend, straight from this file, and render it:

    dwknn run --controller experiments/random_walk.py:RandomWalk --backend dynamic \
        --set controller.turn_prob=0.05 --steps 600 --out runs/walk --video walk.mp4

Each robot drives straight at ``speed``; with probability ``turn_prob`` per step it starts
turning on the spot for a random number of steps (a tumble), in a random direction.
Whenever a proximity ray sees something closer than ``avoid_range``, it turns away from
the side that sees more. It broadcasts nothing and records its mode as telemetry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dwknn_mj.config import require
from dwknn_mj.control import Action, Controller, Observation, Requirements


@dataclass
class RandomWalkParams:
    speed: float = 0.08  # m/s, straight-line speed
    turn_prob: float = 0.02  # chance per step that a tumble starts
    max_turn_steps: int = 20  # a tumble lasts 1..max_turn_steps control steps
    avoid_range: float = 0.05  # m, a ray reading below this triggers avoidance


class RandomWalk(Controller):
    """Run-and-tumble with proximity avoidance."""

    name = "random_walk"
    Params = RandomWalkParams

    @classmethod
    def check_params(cls, p: RandomWalkParams, n: int) -> None:
        require(0 < p.speed <= 0.3, "speed", p.speed, "0 < speed <= 0.3 m/s")
        require(0 <= p.turn_prob <= 1, "turn_prob", p.turn_prob, "a probability in [0, 1]")
        require(p.max_turn_steps >= 1, "max_turn_steps", p.max_turn_steps, "an integer >= 1")
        require(0 < p.avoid_range <= 0.1, "avoid_range", p.avoid_range,
                "0 < avoid_range <= 0.1 m (the proximity range)")

    def requires(self) -> Requirements:
        return Requirements(sensors=("proximity",))

    def reset(self, n: int, rng: np.random.Generator) -> None:
        self.rng = rng
        self.turning = np.zeros(n, dtype=int)  # steps of tumble left
        self.direction = np.ones(n)  # +1 turns left (counter-clockwise), -1 right
        angles = np.asarray(self.robot.prox_angles())
        self.left = np.sin(angles) > 0  # rays on the robot's left side

    def step(self, obs: Observation) -> Action:
        p, n = self.params, len(self.turning)
        start = (self.turning == 0) & (self.rng.random(n) < p.turn_prob)
        self.turning[start] = self.rng.integers(1, p.max_turn_steps + 1, int(start.sum()))
        self.direction[start] = self.rng.choice([-1.0, 1.0], int(start.sum()))

        close = obs.proximity < p.avoid_range
        avoiding = close.any(axis=1)
        # Turn away from the side with more close rays (right when tied).
        more_left = close[:, self.left].sum(axis=1) >= close[:, ~self.left].sum(axis=1)
        turn_speed = p.speed * 0.5
        wheels = np.tile([p.speed, p.speed], (n, 1))
        tumbling = self.turning > 0
        wheels[tumbling] = np.outer(self.direction[tumbling], [-turn_speed, turn_speed])
        away = np.where(more_left, -1.0, 1.0)
        wheels[avoiding] = np.outer(away[avoiding], [-turn_speed, turn_speed])
        self.turning = np.maximum(self.turning - 1, 0)
        mode = np.where(avoiding, 2, np.where(tumbling, 1, 0)).astype(np.int8)
        return Action(wheels, telemetry={"mode": mode})


if __name__ == "__main__":  # the same thing from Python
    from dwknn_mj import make_config, simulate

    run = simulate(make_config(n=20, steps=300), controller=RandomWalk(
        RandomWalkParams(), make_config().robot, 0.1))
    share = np.mean(run.telemetry["mode"] == 2)
    print(f"largest cluster at the end: {run.metrics.get('largest_cluster', [math.nan])[-1]:.2f}, "
          f"time spent avoiding: {100 * share:.1f} %")
