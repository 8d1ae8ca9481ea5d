"""Checkpoints: a run's complete state on disk at an interval, so that a run that was
interrupted or killed continues (``dwknn run --resume DIR``) and ends with metrics.csv and
trajectory.npz byte-identical to the same run never stopped.

Where it lives. While a run into ``DIR`` is in progress its state is kept in the hidden
sibling ``.NAME.inprogress/`` (``NAME`` = DIR's name), a deterministic name that
``--resume DIR`` finds again; ``DIR`` itself appears only when the run is complete (or has
failed), renamed into place whole, as before. The in-progress folder never holds results:

    status.json       {"status": "running", "step": t, "steps": S} - not a result
    checkpoint.pkl    the run's state at step t (see :func:`save`)
    rows-000001.pkl   the recorded rows added since the previous checkpoint, one file per
    rows-000002.pkl   checkpoint, so each checkpoint writes what is new, not the whole run

What is saved: the configuration; :meth:`Simulation.state_dict` - MuJoCo's integration state
or the kinematic poses, the RAB payloads in flight, the controller's ``state_dict()`` and
every attribute of the loop (recorded rows, metric columns, counters, the current step's
sensed state); the versions and a fingerprint of the package's code, since another code
gives other numbers; and a SHA-256 of each file, so damage is found before it is used.
Every file is written to a temporary name, flushed and renamed, so a kill at any moment
leaves the previous checkpoint whole.

A checkpoint is a pickle: load only those your own runs wrote (like running their code).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import ConfigError, RunConfig, validate
from .results import OutputError
from .simulation import RowStore, Run, Simulation, controller_state

FORMAT = 1
CHECKPOINT = "checkpoint.pkl"
STATUS = "status.json"
MAGIC = b"dwknn-mj checkpoint\n"
CHUNK_MAGIC = b"dwknn-mj checkpoint rows\n"
DEFAULT_EVERY = "30s"
_CHUNK = re.compile(r"rows-(\d{6})\.pkl")


class CheckpointError(OutputError):
    """A run cannot be checkpointed or resumed as asked (exit code 2)."""


@dataclass(frozen=True)
class Interval:
    """How often to checkpoint: every ``steps`` control steps, or every ``seconds`` of wall
    time (checked between steps); both None: never."""

    steps: int | None = None
    seconds: float | None = None

    @property
    def never(self) -> bool:
        return self.steps is None and self.seconds is None

    def __str__(self) -> str:
        if self.never:
            return "0"
        return f"{self.steps}" if self.steps is not None else f"{self.seconds:g}s"


def parse_interval(text: str | int) -> Interval:
    """``"500"``: every 500 steps; ``"30s"``: every 30 s of wall time; ``"0"``: never."""
    s = str(text).strip()
    allowed = ("allowed: STEPS (an integer >= 0; 0 = never) or SECONDS followed by 's', "
               "e.g. 30s")
    try:
        if s.endswith("s"):
            sec = float(s[:-1])
            if not (np.isfinite(sec) and sec > 0):
                raise ValueError(s)
            return Interval(seconds=sec)
        if isinstance(text, bool):
            raise ValueError(s)
        steps = int(s)
        if steps < 0:
            raise ValueError(s)
        return Interval() if steps == 0 else Interval(steps=steps)
    except ValueError:
        raise ConfigError(f"--checkpoint-every '{text}' is not allowed; {allowed}") from None


def inprogress_dir(out: str | Path) -> Path:
    """The hidden folder beside ``out`` that holds a run's checkpoint while it runs."""
    out = Path(out)
    return out.parent / f".{out.name}.inprogress"


_FINGERPRINT: str | None = None
_VERSIONS: dict[str, str] = {}


def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the package's Python sources and robot models: a
    checkpoint continues only under the code that wrote it."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        root = Path(__file__).resolve().parent
        h = hashlib.sha256()
        files = sorted(root.rglob("*.py"))
        models = root.parent / "models"
        if not (root / "models").is_dir() and models.is_dir():
            files += sorted(models.glob("*.xml"))
        else:
            files += sorted((root / "models").glob("*.xml"))
        for p in files:
            if "__pycache__" in p.parts:
                continue
            h.update(p.name.encode())
            h.update(p.read_bytes())
        _FINGERPRINT = h.hexdigest()[:16]
    return _FINGERPRINT


def versions() -> dict[str, str]:
    """What a checkpoint must match to be continued."""
    if not _VERSIONS:
        import mujoco

        from . import __version__

        _VERSIONS.update({"dwknn_mj": __version__, "code": code_fingerprint(),
                          "mujoco": mujoco.__version__, "numpy": np.__version__})
    return dict(_VERSIONS)


# -- files -----------------------------------------------------------------------------------
def _write_atomic(path: Path, data: bytes | list[bytes], sync: bool = True) -> None:
    """Write ``data`` (bytes, or pieces written in turn) to a temporary name and rename: a
    kill leaves the old file or the new one. ``sync`` also flushes it to the disk first
    (survives a power cut; about 10 ms)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        for piece in [data] if isinstance(data, bytes) else data:
            f.write(piece)
        if sync:
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, path)


def _frame(magic: bytes, payload: bytes) -> list[bytes]:
    """The file's pieces: magic line, the payload's SHA-256 (hex) and a newline, payload."""
    return [magic, hashlib.sha256(payload).hexdigest().encode() + b"\n", payload]


def _unframe(path: Path, magic: bytes, where: str, expect: str | None = None) -> bytes:
    """The payload of a framed file, checked against its own checksum (and ``expect``)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{where}: {path.name} cannot be read ({exc.strerror})") from None
    head = len(magic) + 65
    if not data.startswith(magic) or len(data) < head or data[head - 1:head] != b"\n":
        raise CheckpointError(f"{where}: {path.name} is not a dwknn-mj checkpoint file")
    payload = data[head:]
    digest = hashlib.sha256(payload).hexdigest()
    if digest.encode() != data[len(magic):head - 1] or (expect is not None and digest != expect):
        raise CheckpointError(f"{where} is damaged: {path.name} does not match its checksum")
    return payload


def _status(folder: Path, step: int, steps: int) -> None:
    _write_atomic(folder / STATUS, json.dumps({"status": "running", "step": step,
                                               "steps": steps}).encode(), sync=False)


# -- saving ----------------------------------------------------------------------------------
class Checkpointer:
    """Writes a run's checkpoints into its in-progress folder at an interval."""

    def __init__(self, folder: Path, cfg: RunConfig, every: Interval,
                 options: dict[str, Any] | None = None):
        self.folder = folder
        self.cfg = cfg
        self.every = every
        self.options = dict(options or {})
        self.chunks: list[dict[str, str]] = []
        self.saved_rows: dict[str, int] = {}
        self.wall0 = 0.0  # wall seconds of earlier sessions of this run
        self.resumed_at: list[int] = []
        self.t_start = time.perf_counter()
        self.t_last = self.t_start
        self.last_step = 0
        self.seconds_spent = 0.0  # writing checkpoints, all sessions
        self.count = 0  # checkpoints written, all sessions

    def wall(self) -> float:
        """Wall seconds of the whole run so far, all sessions."""
        return self.wall0 + time.perf_counter() - self.t_start

    def due(self, sim: Simulation) -> bool:
        """Whether a checkpoint is due now (between steps)."""
        if self.every.steps is not None:
            return sim.step_index % self.every.steps == 0
        if self.every.seconds is not None:
            return time.perf_counter() - self.t_last >= self.every.seconds
        return False

    def probe(self, sim: Simulation) -> None:
        """Fail before the work starts if the controller's state cannot be saved."""
        versions()  # imports and fingerprints once, before the clock of the first save
        try:
            pickle.dumps(controller_state(sim.controller), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            raise CheckpointError(
                f"controller '{sim.name}' cannot be checkpointed ({type(exc).__name__}: "
                f"{exc}); give it state_dict()/load_state_dict() whose state pickles, or "
                "pass --checkpoint-every 0") from None

    def save(self, sim: Simulation) -> None:
        """Write the checkpoint of ``sim`` at its current step boundary."""
        # Held-back metrics are computed first: work the run does anyway, not the
        # checkpoint's cost (state_dict would do it otherwise).
        sim._flush_metrics()
        t0 = time.perf_counter()
        state = sim.state_dict()
        new_rows: dict[str, dict[str, Any]] = {}
        for name, value in list(state.items()):
            if isinstance(value, RowStore):
                start = self.saved_rows.get(name, 0)
                if value.rows > start:
                    new_rows[name] = {"start": start, "arrays": value.since(start)}
                state[name] = {"__rowstore__": True, "capacity": value.capacity,
                               "rows": value.rows}
        chunks = list(self.chunks)
        if new_rows:
            chunk = f"rows-{len(chunks) + 1:06d}.pkl"
            pieces = _frame(CHUNK_MAGIC, pickle.dumps(new_rows, protocol=pickle.HIGHEST_PROTOCOL))
            _write_atomic(self.folder / chunk, pieces)
            # The checkpoint names each rows file by its payload's checksum: an older or
            # newer file under the same name is refused too.
            chunks.append({"file": chunk, "sha256": pieces[1][:-1].decode()})
        step = sim.step_index
        meta = {"format": FORMAT, "versions": versions(), "config": self.cfg.to_dict(),
                "options": self.options, "step": step, "steps": self.cfg.steps,
                "wall_s": self.wall(), "resumed_at": self.resumed_at, "chunks": chunks,
                "written": self.count + 1, "seconds": self.seconds_spent + time.perf_counter() - t0,
                "state": state}
        _write_atomic(self.folder / CHECKPOINT,
                      _frame(MAGIC, pickle.dumps(meta, protocol=pickle.HIGHEST_PROTOCOL)))
        _status(self.folder, step, self.cfg.steps)
        self.chunks = chunks
        for name, value in state.items():
            if isinstance(value, dict) and value.get("__rowstore__"):
                self.saved_rows[name] = value["rows"]
        self.t_last = time.perf_counter()
        self.last_step = step
        self.count += 1
        self.seconds_spent += self.t_last - t0


# -- loading ---------------------------------------------------------------------------------
def describe(out: str | Path) -> str:
    """How the user names a run folder in messages (never the hidden folder)."""
    return f"'{Path(out)}'"


def read_checkpoint(out: str | Path) -> dict[str, Any]:
    """The checkpoint of the unfinished run into ``out``, checked (format, versions, every
    file's checksum), with its row stores rebuilt; :class:`CheckpointError` otherwise."""
    folder = inprogress_dir(out)
    where = f"the checkpoint of {describe(out)}"
    if not (folder / CHECKPOINT).is_file():
        raise CheckpointError(f"{describe(out)} has no unfinished run to resume (no checkpoint)")
    try:
        meta = pickle.loads(_unframe(folder / CHECKPOINT, MAGIC, where))
    except CheckpointError:
        raise
    except Exception as exc:  # a payload that passed its checksum but does not unpickle
        raise CheckpointError(f"{where} cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{where} has format {meta.get('format') if isinstance(meta, dict) else '?'}"
                              f"; this dwknn-mj reads format {FORMAT}")
    mine = versions()
    theirs = meta.get("versions", {})
    diff = [f"{k} {theirs.get(k)} (now {v})" for k, v in mine.items() if theirs.get(k) != v]
    if diff:
        raise CheckpointError(f"{where} was written by another version: {', '.join(diff)}; "
                              "resume it with that version, or run again with --overwrite")
    try:
        _rebuild_rows(meta, folder, where)
    except CheckpointError:
        raise
    except Exception as exc:  # a structure this code did not write
        raise CheckpointError(f"{where} is damaged ({type(exc).__name__}: {exc})") from None
    return meta


def _rebuild_rows(meta: dict[str, Any], folder: Path, where: str) -> None:
    """Replace the row-store references in ``meta['state']`` by stores filled from the
    rows files, checking each file's checksum and that the rows join up."""
    rows: dict[str, list[dict[str, Any]]] = {}
    for c in meta["chunks"]:
        path = folder / c["file"]
        if not path.is_file():
            raise CheckpointError(f"{where} is damaged: {c['file']} is missing")
        payload = _unframe(path, CHUNK_MAGIC, where, c["sha256"])
        for name, part in pickle.loads(payload).items():
            rows.setdefault(name, []).append(part)
    state = meta["state"]
    for name, value in list(state.items()):
        if isinstance(value, dict) and value.get("__rowstore__"):
            store = RowStore(value["capacity"])
            for part in rows.get(name, []):
                if part["start"] != store.rows:
                    raise CheckpointError(f"{where} is damaged: rows of '{name}' are not contiguous")
                store.extend(part["arrays"])
            if store.rows != value["rows"]:
                raise CheckpointError(f"{where} is damaged: '{name}' has {store.rows} rows "
                                      f"of {value['rows']}")
            state[name] = store


def unfinished(out: str | Path) -> dict[str, Any] | None:
    """``{"step": t, "steps": S}`` if ``out`` has a checkpointed unfinished run, else None
    (no checksum checks: for messages)."""
    p = inprogress_dir(out) / STATUS
    if not (inprogress_dir(out) / CHECKPOINT).is_file():
        return None
    try:
        st = json.loads(p.read_text())
        return {"step": int(st["step"]), "steps": int(st["steps"])}
    except (OSError, ValueError, KeyError, TypeError):
        return {"step": None, "steps": None}


def discard(out: str | Path) -> None:
    """Remove the in-progress folder of ``out`` (after the run completed or failed)."""
    shutil.rmtree(inprogress_dir(out), ignore_errors=True)


# -- running ---------------------------------------------------------------------------------
Progress = Callable[[int, int], None]
OnStep = Callable[[int, np.ndarray, dict[str, np.ndarray]], None]


def start(cfg: RunConfig, out: str | Path, every: Interval,
          options: dict[str, Any] | None = None) -> tuple[Simulation, Any, Checkpointer | None]:
    """A fresh run into ``out`` (any earlier in-progress folder of ``out`` is replaced):
    (simulation, first observation, checkpointer or None when ``every`` is never)."""
    sim = Simulation(cfg)
    try:
        obs = sim.reset()
        ck = None
        if not every.never:
            ck = Checkpointer(inprogress_dir(out), cfg, every, options)
            ck.probe(sim)
            folder = ck.folder
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            _status(folder, 0, cfg.steps)
    except BaseException:
        sim.close()
        raise
    return sim, obs, ck


def resume(out: str | Path, every: Interval | None = None, expect: RunConfig | None = None
           ) -> tuple[Simulation, Any, Checkpointer, dict[str, Any]]:
    """Continue the unfinished run into ``out`` from its checkpoint: (simulation, the
    observation of the step to decide next, checkpointer, the checkpoint's metadata).
    ``every`` replaces the interval the run was started with; ``expect``, when given, is
    the configuration the checkpoint must hold (a sweep's point)."""
    meta = read_checkpoint(out)
    where = f"the checkpoint of {describe(out)}"
    if expect is not None and meta["config"] != expect.to_dict():
        raise CheckpointError(f"{where} is of another configuration")
    try:
        cfg = validate(RunConfig.from_dict(meta["config"]))
    except ConfigError as exc:
        raise CheckpointError(f"{where} holds a configuration this version refuses: {exc}") from None
    options = dict(meta.get("options", {}))
    if every is None:
        every = parse_interval(options.get("checkpoint_every", DEFAULT_EVERY))
    sim = Simulation(cfg)
    try:
        obs = sim.load_state_dict(meta["state"])
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        sim.close()
        raise CheckpointError(f"{where} does not fit this run ({type(exc).__name__}: {exc})"
                              ) from None
    except BaseException:
        sim.close()
        raise
    if sim.step_index != meta["step"]:
        sim.close()
        raise CheckpointError(f"{where} is damaged: its state is at step {sim.step_index}, "
                              f"not {meta['step']}")
    ck = Checkpointer(inprogress_dir(out), cfg, every, options)
    ck.chunks = list(meta["chunks"])
    ck.saved_rows = {k: v.rows for k, v in meta["state"].items() if isinstance(v, RowStore)}
    ck.wall0 = float(meta.get("wall_s", 0.0))
    ck.resumed_at = [*meta.get("resumed_at", []), int(meta["step"])]
    ck.last_step = sim.step_index
    ck.count = int(meta.get("written", 0))
    ck.seconds_spent = float(meta.get("seconds", 0.0))
    # Rows files written after this checkpoint (a kill between the two renames) go.
    keep = {c["file"] for c in ck.chunks}
    for p in ck.folder.iterdir():
        if (_CHUNK.fullmatch(p.name) and p.name not in keep) or p.name.endswith(".tmp"):
            p.unlink(missing_ok=True)
    return sim, obs, ck, meta


def drive(sim: Simulation, obs: Any, ck: Checkpointer | None, progress: Progress | None = None,
          on_step: OnStep | None = None) -> Run:
    """Step ``sim`` from ``obs`` to the end, checkpointing when due, and return its
    :class:`Run`. Whatever ``progress`` raises between two steps (an interrupt honoured
    there) is raised after a last checkpoint at that step, so nothing done is lost."""
    steps = sim.cfg.steps
    try:
        while obs is not None:
            step = obs.step
            action = sim.decide(obs)
            pose = sim.state.pose
            obs = sim.advance(action)
            if on_step is not None:
                on_step(step, pose, action.telemetry)
            if ck is not None and obs is not None and ck.due(sim):
                ck.save(sim)
            if progress is not None:
                try:
                    progress(step, steps)
                except BaseException:
                    if ck is not None and obs is not None and ck.last_step != sim.step_index:
                        try:
                            ck.save(sim)
                        except Exception:  # noqa: BLE001 - the interrupt matters more
                            pass
                    raise
    finally:
        sim.close()
    return sim.result()
