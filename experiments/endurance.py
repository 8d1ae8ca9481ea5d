"""Endurance: 150 robots for 20,000 control steps on the dynamic backend (33 simulated
minutes), paper controller, reporting the physics health counters.

    python experiments/endurance.py [--steps 20000] [--n 150] [--seed 0]

Exits non-zero if the run fails a health check (NaN, tipping, escape, MuJoCo warning).
"""

import argparse
import sys
import time

from dwknn_mj import make_config, simulate
from dwknn_mj.backends import PhysicsError

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--n", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    cfg = make_config(n=a.n, k=3, steps=a.steps, seed=a.seed, backend="dynamic")
    t0 = time.perf_counter()
    try:
        run = simulate(cfg)
    except PhysicsError as exc:
        print(f"endurance: FAILED after {time.perf_counter() - t0:.0f} s: {exc}")
        sys.exit(1)
    wall = time.perf_counter() - t0
    h = run.health
    m = run.metrics
    print(f"endurance: {a.n} robots, {a.steps} steps ({a.steps * cfg.dt / 60:.0f} simulated min) "
          f"in {wall:.0f} s (real-time factor {a.steps * cfg.dt / wall:.1f}): no failure")
    print(f"  bumper contacts (robot-robot, robot-wall) summed over steps: {h['contacts']}")
    print(f"  deepest body penetration {1000 * h['max_penetration']:.2f} mm, max tilt "
          f"{h['max_tilt_deg']:.2f} deg")
    print(f"  wheel slip: mean {100 * h.get('slip_mean', 0):.2f} %, max {100 * h['slip_max']:.1f} %"
          f" over {h['slip_samples']} robot-steps with |v| > 0.01 m/s")
    print(f"  final metrics: F_w {m['fw'][-1]:.3f}, F_ag {m['fag'][-1]:.3f}, AMDE "
          f"{m['amde'][-1]:.3f} m, {m['link_clusters'][-1]} link-graph clusters")
