"""Drawing maps with matplotlib (imported inside the functions: importing this module is cheap)."""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from shared.maps.model import FloorMap

__all__ = ["add_polygon_patches", "plot_map"]


def add_polygon_patches(ax: Any, geom: Any, **kw: Any) -> None:
    """Draw every polygon of a shapely geometry (holes included) as a matplotlib patch."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    for poly in shapely.get_parts(geom):
        if poly.geom_type != "Polygon" or poly.is_empty:
            continue
        verts: list[Any] = []
        codes: list[int] = []
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)
            verts.extend(c)
            codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(c) - 2) + [MplPath.CLOSEPOLY])
        ax.add_patch(PathPatch(MplPath(np.asarray(verts), codes), **kw))


def plot_map(
    fmap: FloorMap,
    ax: Any = None,
    *,
    labels: bool = True,
    markers: bool = True,
    title: str | None = None,
) -> Any:
    """Draw a map on a matplotlib axes (created if ``None``) and return the axes.

    Free space white, walls and obstacles grey, the rest of the extent (outside the boundary)
    light grey, danger zones red hatched, places as labelled blue dots, markers as labelled orange squares with a heading tick.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 7))

    def patch(geom: Any, **kw: Any) -> None:
        add_polygon_patches(ax, geom, **kw)

    minx, miny, maxx, maxy = fmap.bounds
    if fmap.obstacles:
        ominx, ominy, omaxx, omaxy = fmap.obstacle_union.bounds
        minx, miny, maxx, maxy = min(minx, ominx), min(miny, ominy), max(maxx, omaxx), max(maxy, omaxy)
    patch(box(minx, miny, maxx, maxy), facecolor="#e4e4e4", edgecolor="none", zorder=0)  # not free
    patch(fmap.obstacle_union, facecolor="#8c8c8c", edgecolor="#555555", linewidth=0.5, zorder=1)
    patch(fmap.free_space, facecolor="white", edgecolor="#333333", linewidth=0.8, zorder=1.5)
    for d in fmap.danger_zones:
        patch(Polygon(d.ring), facecolor=(1, 0, 0, 0.15), edgecolor="red", hatch="//", linewidth=1.0, zorder=2)
        if labels:
            c = Polygon(d.ring).representative_point()
            ax.annotate(d.name, (c.x, c.y), color="red", fontsize=8, ha="center", zorder=5)
    for p in fmap.places:
        ax.plot(p.x, p.y, "o", color="tab:blue", markersize=6, zorder=4)
        if labels:
            ax.annotate(p.name, (p.x, p.y), xytext=(4, 4), textcoords="offset points", color="tab:blue", fontsize=8, zorder=5)
    if markers and fmap.markers:
        mx = np.array([m.x for m in fmap.markers])
        my = np.array([m.y for m in fmap.markers])
        th = np.array([m.theta for m in fmap.markers])
        ax.plot(mx, my, "s", color="tab:orange", markersize=4, zorder=3)
        ax.quiver(mx, my, np.cos(th), np.sin(th), color="tab:orange", scale=25, width=0.003, zorder=3)
        if labels:
            for m in fmap.markers:
                ax.annotate(str(m.id), (m.x, m.y), xytext=(3, -9), textcoords="offset points", fontsize=6,
                            color="tab:orange", zorder=5)
    pad = 0.02 * max(maxx - minx, maxy - miny)
    ax.set_xlim(minx - pad, maxx + pad)
    ax.set_ylim(miny - pad, maxy + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title if title is not None else f"{fmap.name}  (free {fmap.free_area:.1f} m²)")
    return ax
