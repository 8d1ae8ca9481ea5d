"""Sweeps: a grid of runs, executed in parallel, resumable and crash-safe.

A grid file (TOML) has a ``[grid]`` table whose values are lists (every combination is
run) and an optional ``[base]`` table of fixed overrides; ``seeds = 25`` is short for
``seed = [0, ..., 24]``. Keys are any parameter name ``--set`` accepts::

    [base]
    steps = 2000
    [grid]
    backend = ["kinematic", "dynamic"]
    n = [50, 100, 150]
    k = [2, 3, 4, 5]
    seeds = 25

Layout of the output folder: ``manifest.json`` (the grid and each run's state, rewritten
atomically by the coordinating process) and ``runs/<run id>/`` (ordinary run folders,
each written atomically by its worker). Re-running the same command skips the runs whose
folder is complete and redoes the rest; a kill at any moment loses at most the runs in
flight. Execution goes through a ``concurrent.futures`` executor: local worker processes
by default, or a Dask cluster's executor with ``--scheduler`` (one code path).
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import sys
import time
from concurrent.futures import Executor, as_completed
from pathlib import Path
from typing import Any

from .config import ConfigError, RunConfig, apply_overrides, load_toml, validate
from .results import run_status

MANIFEST = "manifest.json"
ID_KEYS = ("backend", "n", "k", "seed")  # always named in a run id, in this order


def load_grid(path: str | Path) -> tuple[dict[str, Any], dict[str, list]]:
    """(base overrides, grid axes) from a grid TOML file."""
    data = load_toml(path)
    base = {k[len("base."):]: v for k, v in data.items() if k.startswith("base.")}
    grid: dict[str, list] = {}
    for key, value in data.items():
        if not key.startswith("grid."):
            if not key.startswith("base."):
                raise ConfigError(f"grid file '{path}': '{key}' must sit in [base] or [grid]")
            continue
        name = key[len("grid."):]
        if name == "seeds":
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"grid file '{path}': 'seeds' = {value!r}; allowed: an integer >= 1")
            grid["seed"] = list(range(value))
        else:
            grid[name] = value if isinstance(value, list) else [value]
            if not grid[name]:
                raise ConfigError(f"grid file '{path}': '{name}' is an empty list")
    if not grid:
        raise ConfigError(f"grid file '{path}' has no [grid] table")
    return base, grid


def _canonical(name: str) -> str:
    """The bare field name a grid key refers to (for ids)."""
    cfg = RunConfig()
    from .config import _field_index

    owner, attr = _field_index(cfg)[name]
    if owner is cfg.controller:
        return "controller"
    return {"range": "Dr"}.get(attr, attr)


def run_name(cfg: RunConfig) -> str:
    """``backend-n<N>-k<K>-seed<S>`` (``-k<K>`` only for controllers that have a K)."""
    k = getattr(cfg.controller.params, "k", None)
    return f"{cfg.backend}-n{cfg.n}{'' if k is None else f'-k{k}'}-seed{cfg.seed}"


def expand(base: dict[str, Any], grid: dict[str, list]) -> list[dict[str, Any]]:
    """Every run of the grid as (id, overrides), validated up front (nothing runs if one
    combination is invalid)."""
    axes = list(grid)
    runs = []
    for values in itertools.product(*(grid[a] for a in axes)):
        overrides = {**base, **dict(zip(axes, values, strict=True))}
        cfg = validate(apply_overrides(RunConfig(), overrides))
        extra = [f"{_canonical(a)}={v}" for a, v in zip(axes, values, strict=True)
                 if _canonical(a) not in ID_KEYS and a not in ("K", "N")]
        rid = run_name(cfg)
        if extra:
            rid += "-" + "-".join(str(e).replace("/", "_").replace(" ", "") for e in extra)
        runs.append({"id": rid, "overrides": overrides, "config": cfg.to_dict()})
    ids = [r["id"] for r in runs]
    if len(set(ids)) != len(ids):
        raise ConfigError("grid has duplicate combinations")
    return runs


def run_one(run_dir: str, overrides: dict[str, Any],
            checkpoint_every: str = "30s") -> tuple[str, str, float]:
    """Worker: one run into ``run_dir`` (atomic), checkpointed at ``checkpoint_every`` and
    continued from its checkpoint when an earlier sweep was stopped in the middle of it.
    Returns (dir, status, wall seconds of this call)."""
    from . import checkpoint as ckp
    from .backends import PhysicsError
    from .control import ControllerError
    from .metrics import MetricError
    from .results import write_failure, write_run

    cfg = validate(apply_overrides(RunConfig(), overrides))
    every = ckp.parse_interval(checkpoint_every)
    t0 = time.perf_counter()
    started = None
    if ckp.unfinished(run_dir) is not None:
        try:
            sim, obs, ck, _ = ckp.resume(run_dir, every, expect=cfg)
            started = (sim, obs, ck)
        except ckp.CheckpointError:  # damaged, another version or config: start over
            started = None
    if started is None:
        started = ckp.start(cfg, run_dir, every, options={"checkpoint_every": str(every)})
    sim, obs, ck = started
    try:
        run = ckp.drive(sim, obs, ck)
    except (PhysicsError, ControllerError, MetricError) as exc:
        write_failure(cfg, run_dir, "failed", str(exc))
        ckp.discard(run_dir)
        return run_dir, "failed", time.perf_counter() - t0
    wall = time.perf_counter() - t0
    extra: dict[str, Any] = {"wall_time_s": ck.wall() if ck is not None else wall}
    if ck is not None:
        extra["checkpoints"] = {"every": str(ck.every), "written": ck.count,
                                "seconds": ck.seconds_spent, "resumed_at_steps": ck.resumed_at}
    write_run(run, run_dir, extra=extra)
    ckp.discard(run_dir)
    return run_dir, "complete", wall


def _write_manifest(out: Path, manifest: dict) -> None:
    tmp = out / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    os.replace(tmp, out / MANIFEST)


def _clean_stale(runs_dir: Path) -> int:
    """Remove staging folders left by runs that were killed mid-write."""
    count = 0
    for p in runs_dir.glob(".*.partial-*"):
        shutil.rmtree(p, ignore_errors=True)
        count += 1
    for p in runs_dir.glob(".*.old-*"):
        shutil.rmtree(p, ignore_errors=True)
    return count


def make_executor(workers: int | None, scheduler: str | None) -> tuple[Executor, Any]:
    """A concurrent.futures executor: local processes, or a Dask cluster's."""
    if scheduler:
        try:
            from distributed import Client
        except ImportError as exc:
            raise ConfigError("--scheduler needs the 'distributed' package: "
                              "pip install 'dwknn-mj[dask]'") from exc
        client = Client(scheduler)
        return client.get_executor(), client
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    n = workers or os.cpu_count() or 1
    if n < 1:
        raise ConfigError(f"parameter 'workers' = {n} is not allowed; allowed: an integer >= 1")
    return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")), None


def run_sweep(grid_file: str | Path, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, quiet: bool = False,
              checkpoint_every: str = "30s") -> int:
    """Run (or resume) the grid in ``grid_file`` into ``out``; 0 when every run completed.
    Each run checkpoints at ``checkpoint_every``; a run stopped half way continues from its
    checkpoint."""
    from .checkpoint import parse_interval
    from .progress import Progress

    parse_interval(checkpoint_every)  # a bad interval is refused before anything runs

    if workers is not None and workers < 1:
        raise ConfigError(f"parameter 'workers' = {workers} is not allowed; allowed: an integer >= 1")
    base, grid = load_grid(grid_file)
    runs = expand(base, grid)
    out = Path(out)
    runs_dir = out / "runs"
    old = None
    if (out / MANIFEST).is_file():
        old = json.loads((out / MANIFEST).read_text())
        if old.get("grid") != grid or old.get("base") != base:
            raise ConfigError(f"'{out}' holds a different sweep; use another --out")
    runs_dir.mkdir(parents=True, exist_ok=True)
    _clean_stale(runs_dir)
    state = {}
    for r in runs:
        st = run_status(runs_dir / r["id"])
        state[r["id"]] = st if st in ("complete", "failed") else "pending"
    manifest = {"grid": grid, "base": base, "grid_file": str(grid_file),
                "runs": {r["id"]: {"overrides": r["overrides"], "state": state[r["id"]]}
                         for r in runs}}
    _write_manifest(out, manifest)
    todo = [r for r in runs if state[r["id"]] == "pending"]
    done0 = len(runs) - len(todo)
    if not quiet:
        print(f"sweep: {len(runs)} runs, {done0} already done, {len(todo)} to run", flush=True)
    progress = Progress("sweep", enabled=None if not quiet else False, unit="runs")
    failed = sum(1 for s in state.values() if s == "failed")
    executor, client = make_executor(workers, scheduler)
    try:
        futures = {executor.submit(run_one, str(runs_dir / r["id"]), r["overrides"],
                                   str(checkpoint_every)): r["id"]
                   for r in todo}
        for k, fut in enumerate(as_completed(futures), start=1):
            rid = futures[fut]
            _, status, wall = fut.result()
            manifest["runs"][rid]["state"] = status
            manifest["runs"][rid]["wall_s"] = round(wall, 3)
            failed += status == "failed"
            _write_manifest(out, manifest)
            progress(k, len(todo))
    finally:
        if client is None:
            executor.shutdown(wait=True, cancel_futures=True)
        else:
            executor.shutdown(wait=True)
        if client is not None:
            client.close()
    if not quiet:
        print(f"sweep: {len(runs) - failed} complete, {failed} failed; manifest in "
              f"{out / MANIFEST}", file=sys.stderr if failed else sys.stdout)
    return 1 if failed else 0
