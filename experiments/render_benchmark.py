"""Rendering speed: median milliseconds per frame, by swarm size and camera layout.

    python experiments/render_benchmark.py [--sizes 50 500] [--frames 20] [--repeats 5]

Each case renders ``frames`` frames of a short kinematic run (arena scaled beyond N = 150
to the paper's 2.5 robots per m^2, as ``dwknn bench`` does) ``repeats`` times after one
warm-up frame, and prints the median per frame, with and without links, and the frame
composition (header, colour bar) apart from the GL render.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from dwknn_mj.render.gl import select_gl

select_gl()

from dwknn_mj.bench import bench_config  # noqa: E402
from dwknn_mj.render.scene import ColourScale, SwarmRenderer  # noqa: E402
from dwknn_mj.simulation import simulate  # noqa: E402

LAYOUTS = (("top", 640, 480), ("top,perspective,follow", 1280, 480))


def case(run, cameras: list[str], width: int, height: int, frames: int, repeats: int,
         links: bool) -> float:
    scale = ColourScale.for_values("density", run.telemetry["density"])
    r = SwarmRenderer(run.config, width, height, cameras, colour=scale)
    steps = np.linspace(0, len(run.pose) - 1, frames).astype(int)
    link = run.telemetry["links"] if links else None
    r.frame(run.pose[0], 0, None if link is None else link[0], run.telemetry["density"][0])
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for t in steps:
            r.frame(run.pose[t], int(t), None if link is None else link[t],
                    run.telemetry["density"][t])
        times.append((time.perf_counter() - t0) / frames)
    r.close()
    return 1000 * statistics.median(times)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 500])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    print(f"{'N':>5}  {'cameras':<24}{'frame':>10}  {'ms/frame':>9}  {'no links':>9}")
    for n in a.sizes:
        run = simulate(bench_config("kinematic", n, 400))
        for cams, w, h in LAYOUTS:
            with_links = case(run, cams.split(","), w, h, a.frames, a.repeats, True)
            without = case(run, cams.split(","), w, h, a.frames, a.repeats, False)
            print(f"{n:>5}  {cams:<24}{f'{w}x{h}':>10}  {with_links:>9.1f}  {without:>9.1f}",
                  flush=True)
    print(f"medians of {a.repeats} repeats of {a.frames} frames each")
