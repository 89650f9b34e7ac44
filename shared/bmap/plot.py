"""Drawing a behavioural map like the paper's figure (matplotlib, imported on use)."""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from shared.behaviour.windows import CLASSES
from shared.bmap.artefact import BehaviouralMap
from shared.maps.model import FloorMap

__all__ = ["CLASS_COLOURS", "plot_behavioural_map"]


CLASS_COLOURS = {"left": "tab:blue", "right": "tab:red", "straight": "tab:green"}


def plot_behavioural_map(bmap: BehaviouralMap, fmap: FloorMap, ax: Any = None, route: Any = None,
                         *, min_prior: float = 0.1) -> Any:
    """Cells coloured by dominant class (shade = its share), an arrow per mode (length ∝ prior)
    like the paper's behavioural-map figure; ``route`` (RouteReference or SampledPath) overlaid
    with its per-cell reference headings in black."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Patch

    from shared.maps.plot import add_polygon_patches, plot_map

    if ax is None:
        _, ax = plt.subplots(figsize=(8, 8))
    plot_map(fmap, ax, labels=True, markers=False, title=f"behavioural map of {fmap.name}")
    g = bmap.grid
    dom = bmap.dominant_class()
    tot = bmap.class_counts.sum(axis=1)
    cells = np.flatnonzero(g.valid & (tot > 0))
    anchor = g.center(np.arange(g.n_cells))
    if len(cells):
        ix, iy = g.unflat(cells)
        x0 = g.origin_x + ix * g.cell_m
        y0 = g.origin_y + iy * g.cell_m
        free_parts = shapely.intersection(shapely.box(x0, y0, x0 + g.cell_m, y0 + g.cell_m), fmap.free_space)
        # arrows start inside each cell's free part
        inside = shapely.contains_xy(free_parts, anchor[cells, 0], anchor[cells, 1])
        rp = shapely.get_coordinates(shapely.point_on_surface(free_parts[~inside]))
        if len(rp) == int((~inside).sum()):
            anchor[cells[~inside]] = rp
        for cell, geom in zip(cells, free_parts, strict=False):  # each cell's free part: the square minus walls
            share = bmap.class_counts[cell, dom[cell]] / tot[cell]
            colour = to_rgba(CLASS_COLOURS[CLASSES[dom[cell]]], alpha=0.15 + 0.35 * share)
            add_polygon_patches(ax, geom, facecolor=colour, edgecolor=(0, 0, 0, 0.15), linewidth=0.3, zorder=2)
    m = bmap.modes
    # the (up to) three most likely modes of each cell, arrows from the cell centre
    rank = np.arange(bmap.n_modes) - bmap._offsets[m["mode_cell"]] if bmap.n_modes else np.zeros(0, np.int64)
    sel = (m["mode_prior"] >= min_prior) & (rank < 3)
    if sel.any():
        c = anchor[m["mode_cell"][sel]]
        th = m["mode_theta"][sel].astype(float)
        length = 0.48 * g.cell_m * (0.35 + 0.65 * m["mode_prior"][sel])
        colours = [CLASS_COLOURS[CLASSES[k]] for k in m["mode_class"][sel]]
        ax.quiver(c[:, 0], c[:, 1], length * np.cos(th), length * np.sin(th), color=colours, angles="xy",
                  scale_units="xy", scale=1.0, width=0.0025, headwidth=4, headlength=4, zorder=3, pivot="tail")
    if route is not None:
        path = getattr(route, "path", route)
        ax.plot(path.x, path.y, "-", color="black", linewidth=1.5, zorder=4)
        cells = getattr(route, "cells", None)
        if cells:
            on = [cr for cr in cells if cr.distance_cells == 0]
            c = g.center(g.flat(np.array([cr.ix for cr in on]), np.array([cr.iy for cr in on])))
            th = np.array([cr.theta for cr in on])
            ax.quiver(c[:, 0], c[:, 1], 0.4 * np.cos(th), 0.4 * np.sin(th), color="black", angles="xy",
                      scale_units="xy", scale=1.0, width=0.004, zorder=5, pivot="middle")
    handles = [Patch(facecolor=CLASS_COLOURS[k], alpha=0.5, label=k) for k in CLASSES]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    return ax
