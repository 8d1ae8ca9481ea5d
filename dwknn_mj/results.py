"""Run folders on disk, written atomically.

A run folder holds ``config.json`` (every resolved parameter, seed, backend, versions),
``metrics.csv`` (``step``, then whatever columns the run's metrics gave, in their order:
see :mod:`dwknn_mj.metrics`), ``trajectory.npz`` (``pose``, the controller's telemetry,
the loop's ``ground_speed`` and ``contacts``) and ``status.json``. Everything is first
written into a hidden sibling folder and then renamed into place, so a folder under the
final name is always whole; an interrupted or failed run leaves at most a folder whose
``status.json`` says ``incomplete`` or ``failed`` and holds no metrics.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

STATUS_FILE = "status.json"


class OutputError(RuntimeError):
    """The output folder cannot be used as asked."""


def versions() -> dict[str, str]:
    """Versions that a result depends on."""
    import mujoco
    import scipy

    from . import __version__

    return {"dwknn_mj": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "scipy": scipy.__version__, "python": platform.python_version()}


def check_output_dir(path: str | Path, overwrite: bool) -> Path:
    """Refuse a non-empty folder unless ``overwrite``; nothing is touched here."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"--out '{p}' exists and is not a folder")
    if p.is_dir() and any(p.iterdir()) and not overwrite:
        raise OutputError(f"--out '{p}' is not empty; pass --overwrite to replace it")
    return p


def recorded_steps(steps: int, every: int) -> np.ndarray:
    """The steps a run with ``record_every = every`` keeps in trajectory.npz: 0, every,
    2 every, ... and the last step ``steps`` (always)."""
    kept = np.arange(0, steps + 1, every)
    if kept[-1] != steps:
        kept = np.append(kept, steps)
    return kept


def metrics_csv(series: dict[str, np.ndarray]) -> str:
    """The metrics table as CSV text, columns in the order given: integer columns as
    integers, the others at full float precision (repr), 'nan' where undefined."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(series)
    w.writerow(names)
    fmt = [int if np.issubdtype(np.asarray(series[c]).dtype, np.integer)
           else (lambda x: repr(float(x))) for c in names]
    for row in zip(*(series[c] for c in names), strict=True):
        w.writerow([f(x) for f, x in zip(fmt, row, strict=True)])
    return buf.getvalue()


def npz_bytes(**arrays: np.ndarray) -> bytes:
    """A compressed .npz as bytes, with fixed zip timestamps so that equal arrays give
    bit-identical files (numpy's savez stamps the current time)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w") as f:
                np.lib.format.write_array(f, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def trajectory_arrays(run) -> dict[str, np.ndarray]:
    """What trajectory.npz holds: ``pose``, then the controller's telemetry in the order it
    recorded it, then the loop's own arrays (``ground_speed``)."""
    from .simulation import LOOP_ARRAYS

    own = {k: v for k, v in run.telemetry.items() if k not in LOOP_ARRAYS}
    loop = {k: run.telemetry[k] for k in LOOP_ARRAYS if k in run.telemetry}
    return {"pose": run.pose, **own, **loop}


def _write_bytes(folder: Path, name: str, data: bytes) -> None:
    with open(folder / name, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def commit_folder(tmp: Path, final: Path) -> None:
    """Move a fully written ``tmp`` folder to ``final``, replacing what was there."""
    final.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def staging_dir(final: Path) -> Path:
    """A hidden folder beside ``final`` on the same file system (for atomic rename)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.partial-", dir=final.parent))
    # mkdtemp makes the folder private (0700); the run folder it becomes should have the
    # permissions any folder the user makes has (0777 less the umask).
    os.chmod(tmp, 0o777 & ~current_umask())
    return tmp


def current_umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_run(run, out: str | Path, extra: dict[str, Any] | None = None) -> Path:
    """Write a :class:`~dwknn_mj.simulation.Run` into ``out`` atomically."""
    final = Path(out)
    tmp = staging_dir(final)
    try:
        cfg = run.config.to_dict()
        meta = {"config": cfg, "versions": versions(), "timing_s": run.timing,
                "health": run.health, **(extra or {})}
        _write_bytes(tmp, "config.json", json.dumps(meta, indent=2, sort_keys=True).encode())
        _write_bytes(tmp, "metrics.csv", metrics_csv(run.metrics).encode())
        _write_bytes(tmp, "trajectory.npz", npz_bytes(**trajectory_arrays(run)))
        _write_bytes(tmp, STATUS_FILE, json.dumps({"status": "complete"}).encode())
        commit_folder(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def write_failure(cfg, out: str | Path, status: str, message: str) -> Path:
    """Record a run that did not finish: config and the reason, no metrics."""
    final = Path(out)
    tmp = staging_dir(final)
    try:
        meta = {"config": cfg.to_dict(), "versions": versions()}
        _write_bytes(tmp, "config.json", json.dumps(meta, indent=2, sort_keys=True).encode())
        _write_bytes(tmp, STATUS_FILE,
                     json.dumps({"status": status, "error": message}, indent=2).encode())
        commit_folder(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def run_status(path: str | Path) -> str:
    """'complete', 'failed', 'incomplete' or 'missing'."""
    p = Path(path) / STATUS_FILE
    if not p.is_file():
        return "missing"
    try:
        return str(json.loads(p.read_text()).get("status", "incomplete"))
    except (OSError, ValueError):
        return "incomplete"


def load_run(path: str | Path) -> dict[str, Any]:
    """Read a complete run folder: config, metrics columns and trajectory arrays."""
    p = Path(path)
    status = run_status(p)
    if status != "complete":
        raise OutputError(f"run folder '{p}' is {status}, not a complete run")
    meta = json.loads((p / "config.json").read_text())
    with open(p / "metrics.csv", newline="") as f:
        rows = list(csv.reader(f))
    cols = {name: np.array([float(r[k]) for r in rows[1:]]) for k, name in enumerate(rows[0])}
    with np.load(p / "trajectory.npz") as z:
        traj = {k: z[k] for k in z.files}
    return {"meta": meta, "metrics": cols, **traj}
