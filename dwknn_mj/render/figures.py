"""Publication figures with matplotlib (no GL needed): the paper's Figure 2 snapshots."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import RunConfig
from ..results import load_run


def draw_swarm(ax, cfg: RunConfig, pose: np.ndarray, links: np.ndarray | None,
               title: str = "") -> None:
    """Arena walls, robots (discs with a heading tick) and selected links on ``ax``."""
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle, Rectangle

    from ..geometry import arena_boxes

    boxes = arena_boxes(cfg.arena.width, cfg.arena.height, cfg.arena.obstacles)
    ax.add_collection(PatchCollection(
        [Rectangle((b[0] - b[2], b[1] - b[3]), 2 * b[2], 2 * b[3]) for b in boxes],
        facecolor="0.3", edgecolor="none"))
    if links is not None:
        i, kk = np.nonzero(links >= 0)
        segs = np.stack([pose[i, :2], pose[links[i, kk], :2]], axis=1)
        ax.add_collection(LineCollection(segs, colors="tab:orange", linewidths=0.6, zorder=2))
    r = cfg.robot.body_radius
    ax.add_collection(PatchCollection([Circle((x, y), r) for x, y in pose[:, :2]],
                                      facecolor="tab:blue", edgecolor="k", linewidths=0.3, zorder=3))
    tip = pose[:, :2] + r * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
    ax.add_collection(LineCollection(np.stack([pose[:, :2], tip], axis=1), colors="w",
                                     linewidths=0.6, zorder=4))
    w, h = cfg.arena.width / 2 + 0.1, cfg.arena.height / 2 + 0.1
    ax.set_xlim(-w, w)
    ax.set_ylim(-h, h)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)


def figure2(run_dirs: list[str | Path], out: str | Path,
            steps: tuple[int, ...] = (0, 400, 1200, 2000)) -> list[Path]:
    """Snapshots of each run (a row) at ``steps`` (columns); writes OUT.png and OUT.pdf."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [load_run(d) for d in run_dirs]
    fig, axes = plt.subplots(len(runs), len(steps), figsize=(2.6 * len(steps), 1.75 * len(runs) + 0.3),
                             squeeze=False)
    for row, run in enumerate(runs):
        cfg = RunConfig.from_dict(run["meta"]["config"])
        last = len(run["pose"]) - 1
        for col, t in enumerate(steps):
            tt = min(t, last)
            label = (f"N={cfg.n} K={cfg.controller.k} {cfg.backend}, " if col == 0 else "") + \
                f"t = {tt}"
            draw_swarm(axes[row, col], cfg, run["pose"][tt], run["links"][tt] if "links" in run else None,
                       label)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in (".png", ".pdf"):
        p = out.with_suffix(ext) if out.suffix in (".png", ".pdf") else Path(f"{out}{ext}")
        fig.savefig(p, dpi=200)
        paths.append(p)
    plt.close(fig)
    return paths
