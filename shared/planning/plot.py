"""A picture of a path set: walls, the roadmap and the paths coloured by their cross-protocol label."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from shared.planning.paths import CLASSES

#: label (index into CLASSES) → colour; unlabelled (random protocol) paths take viridis colours.
COLOURS = {0: "tab:blue", 1: "tab:red", 2: "tab:green"}


def plot_paths(fmap: Any, pathset: Any, out: str | Path, *, prm: Any = None, max_paths: int = 400,
               title: str | None = None) -> Path:
    """PNG of walls (grey), roadmap (light) and paths coloured by label (start ●, end ×)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import shapely
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    x0, y0, x1, y1 = fmap.bounds
    pad = 0.5
    frame = shapely.box(x0 - pad, y0 - pad, x1 + pad, y1 + pad)
    walls = frame.difference(fmap.free_space)
    w, h = x1 - x0 + 2 * pad, y1 - y0 + 2 * pad
    scale = 9.0 / max(w, h)
    fig, ax = plt.subplots(figsize=(max(4.0, w * scale), max(4.0, h * scale) + 0.4), dpi=130)
    for poly in shapely.get_parts(walls):
        if poly.is_empty:
            continue
        ax.fill(*poly.exterior.xy, color="0.55", lw=0)
        for r in poly.interiors:
            ax.fill(*r.xy, color="white", lw=0)
    if prm is not None:
        segs = prm.nodes[prm.edges]
        ax.add_collection(LineCollection(segs, colors="0.85", linewidths=0.3, zorder=1))
        ax.plot(prm.nodes[:, 0], prm.nodes[:, 1], ".", ms=1.0, color="0.7", zorder=1)
    n = len(pathset)
    idx = np.arange(n) if n <= max_paths else np.linspace(0, n - 1, max_paths).astype(int)
    cmap = plt.get_cmap("viridis")
    for k, i in enumerate(idx):
        sp = pathset.paths[i]
        lab = int(pathset.labels[i])
        col = COLOURS.get(lab, cmap(k / max(1, len(idx) - 1)))
        ax.plot(sp.x, sp.y, "-", lw=0.8, color=col, alpha=0.8, zorder=2)
        ax.plot(sp.x[0], sp.y[0], "o", ms=2.5, color=col, zorder=3)
        ax.plot(sp.x[-1], sp.y[-1], "x", ms=3.5, color=col, zorder=3)
    labels_present = sorted(set(int(v) for v in pathset.labels[idx]))
    handles = [Line2D([], [], color=COLOURS[c], label=CLASSES[c]) for c in labels_present if c in COLOURS]
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.9)
    ax.set_aspect("equal")
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{fmap.name}: {n} paths" + (f" ({len(idx)} shown)" if len(idx) < n else ""), fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
