"""CPU time per stage of one run (process time, not wall clock), for a machine too busy for
the wall-clock figures of ``dwknn bench``. Medians of repeats, after a warm-up run.

    python experiments/stage_cpu.py                  # kinematic, N = 150, K = 3, 2000 steps
    python experiments/stage_cpu.py -n 50 100 150 --repeats 5 --backend kinematic

A run's stage timers (``Run.timing``: physics, proximity, rab, controller, metrics) read
``time.perf_counter``; this script points that clock at ``time.process_time`` first, so
they count this process's CPU alone, whatever else the machine runs. "other" is the
loop's own bookkeeping (the total less the stages); "write" is writing the run folder
afterwards (``results.write_run``, as ``dwknn run`` and a sweep's workers do). Compare two
versions by running both in the same minutes (``PYTHONPATH=OTHER_CHECKOUT python ...``).
"""

from __future__ import annotations

import time

time.perf_counter = time.process_time  # before dwknn_mj is imported: its timers count CPU

import argparse  # noqa: E402
import itertools  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

from dwknn_mj import make_config  # noqa: E402
from dwknn_mj.results import write_run  # noqa: E402
from dwknn_mj.simulation import simulate  # noqa: E402

STAGES = ("physics", "proximity", "rab", "controller", "metrics")


def one(backend: str, n: int, k: int, steps: int, out: Path) -> dict[str, float]:
    """CPU seconds per stage of one seeded run, its total, and writing it into ``out``."""
    cfg = make_config(n=n, k=k, steps=steps, backend=backend, seed=0)
    t0 = time.process_time()
    run = simulate(cfg)
    total = time.process_time() - t0
    t1 = time.process_time()
    write_run(run, out)
    out = {s: run.timing.get(s, 0.0) for s in STAGES}
    out["other"] = total - sum(out.values()) - run.timing.get("setup", 0.0)
    out["setup"] = run.timing.get("setup", 0.0)
    out["total"] = total
    out["write"] = time.process_time() - t1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, nargs="+", default=[150])
    ap.add_argument("-k", type=int, default=3)
    ap.add_argument("--backend", default="kinematic", choices=["kinematic", "dynamic"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    cols = ("total", *STAGES, "other", "setup", "write")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        runs = (root / f"run{i}" for i in itertools.count())
        one(a.backend, 10, 2, 20, next(runs))  # warm-up: numba caches, imports
        print(f"{a.backend}, K = {a.k}, {a.steps} steps: CPU seconds, medians of {a.repeats}")
        print(f"{'N':>5} " + " ".join(f"{c:>10}" for c in cols))
        for n in a.n:
            rows = [one(a.backend, n, a.k, a.steps, next(runs)) for _ in range(a.repeats)]
            print(f"{n:>5} " + " ".join(f"{statistics.median(r[c] for r in rows):>10.3f}"
                                        for c in cols), flush=True)


if __name__ == "__main__":
    main()
