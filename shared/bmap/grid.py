"""The behavioural map's grid: square cells over a floor map (paper: 1 m).

A cell's *free part* is the square minus walls and obstacles; cells whose free part is
smaller than ``settings.bmap.min_free_fraction`` of the square are excluded (``valid`` is
False) and never carry behaviour modes. Cells are addressed by integer ``(ix, iy)``
(column, row; ``ix`` grows with x, ``iy`` with y) or by a flat index ``iy * nx + ix``.

The behavioural map only talks to the grid through the small :class:`CellGrid` interface
(index of a point, centre / polygon of a cell, neighbourhood, JSON geometry), so other
cell shapes (the paper mentions them) can be added behind it. :func:`cell_index` is the
cheap, dependency-free lookup the controller uses with the ``origin``/``cell_m`` fields of
a :class:`shared.bus.messages.Mission`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from shared.maps.model import FloorMap

GRID_KINDS = ("square",)


class GridError(ValueError):
    """Invalid grid parameters or geometry."""


def cell_index(x: float, y: float, origin_x: float, origin_y: float, cell_m: float) -> tuple[int, int]:
    """``(ix, iy)`` of the square cell containing (x, y) for a grid with lower-left corner
    (origin_x, origin_y) and side ``cell_m``. No bounds check: indices can be negative or
    beyond the grid for points outside it (compare with the grid size yourself)."""
    if not cell_m > 0:
        raise GridError(f"cell_m must be > 0, got {cell_m}")
    return int(math.floor((x - origin_x) / cell_m)), int(math.floor((y - origin_y) / cell_m))


@runtime_checkable
class CellGrid(Protocol):
    """What the behavioural map needs from a grid (flat cell ids 0..n_cells-1)."""

    kind: str

    @property
    def n_cells(self) -> int: ...

    @property
    def valid(self) -> np.ndarray: ...  # (n_cells,) bool

    @property
    def free_fraction(self) -> np.ndarray: ...  # (n_cells,) float

    def flat_index(self, x: Any, y: Any) -> np.ndarray: ...  # -1 outside the grid

    def center(self, cell: Any) -> np.ndarray: ...

    def polygon(self, cell: int) -> Polygon: ...

    def neighbours(self, cell: int, radius: int) -> np.ndarray: ...

    def to_json(self) -> dict[str, Any]: ...


@dataclass(frozen=True, eq=False)
class SquareGrid:
    """Axis-aligned square cells of side ``cell_m``; cell (0, 0) has its lower-left corner at
    (origin_x, origin_y). ``free_fraction[iy, ix]`` is the free area of the cell / cell_m²."""

    origin_x: float
    origin_y: float
    cell_m: float
    nx: int
    ny: int
    free_fraction_2d: np.ndarray  # (ny, nx) float
    min_free_fraction: float = 0.1
    kind: str = field(default="square")

    def __post_init__(self) -> None:
        if not (self.cell_m > 0 and math.isfinite(self.cell_m)):
            raise GridError(f"cell size must be a positive number of metres, got {self.cell_m}")
        if self.nx < 1 or self.ny < 1:
            raise GridError(f"grid must have at least one cell, got {self.nx} x {self.ny}")
        ff = np.asarray(self.free_fraction_2d, dtype=np.float64)
        if ff.shape != (self.ny, self.nx):
            raise GridError(f"free_fraction has shape {ff.shape}, expected ({self.ny}, {self.nx})")
        object.__setattr__(self, "free_fraction_2d", ff)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_map(
        cls, fmap: FloorMap, cell_m: float | None = None, min_free_fraction: float | None = None
    ) -> SquareGrid:
        """Grid covering the map's bounds; free fractions computed exactly (cell ∩ free space)."""
        from shared.settings import get_settings

        cfg = get_settings().bmap
        cell_m = cfg.cell_m if cell_m is None else float(cell_m)
        mff = cfg.min_free_fraction if min_free_fraction is None else float(min_free_fraction)
        if not (cell_m > 0 and math.isfinite(cell_m)):
            raise GridError(f"cell size must be a positive number of metres, got {cell_m}")
        x0, y0, x1, y1 = fmap.bounds
        nx = max(1, int(math.ceil((x1 - x0) / cell_m - 1e-9)))
        ny = max(1, int(math.ceil((y1 - y0) / cell_m - 1e-9)))
        if nx * ny > 4_000_000:
            raise GridError(
                f"grid of {nx} x {ny} cells of {cell_m} m is too large; use a larger settings.bmap.cell_m"
            )
        ixs, iys = np.meshgrid(np.arange(nx), np.arange(ny))
        bx0 = x0 + ixs.ravel() * cell_m
        by0 = y0 + iys.ravel() * cell_m
        free = fmap.free_space
        # candidate cells: only those whose box meets the free space are clipped exactly
        boxes = shapely.box(bx0, by0, bx0 + cell_m, by0 + cell_m)
        tree = shapely.STRtree(boxes)
        parts = shapely.get_parts(free)
        hit = np.unique(tree.query(parts, predicate="intersects")[1]) if len(parts) else np.zeros(0, int)
        area = np.zeros(nx * ny)
        if len(hit):
            clipped = shapely.intersection(boxes[hit], free)
            area[hit] = shapely.area(clipped)
        ff = np.clip(area / (cell_m * cell_m), 0.0, 1.0).reshape(ny, nx)
        return cls(float(x0), float(y0), cell_m, nx, ny, ff, mff)

    # ------------------------------------------------------------------ CellGrid
    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    @property
    def free_fraction(self) -> np.ndarray:
        return self.free_fraction_2d.ravel()

    @property
    def valid(self) -> np.ndarray:
        return self.free_fraction >= max(self.min_free_fraction, 1e-9)

    @property
    def valid_2d(self) -> np.ndarray:
        return self.valid.reshape(self.ny, self.nx)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (
            self.origin_x,
            self.origin_y,
            self.origin_x + self.nx * self.cell_m,
            self.origin_y + self.ny * self.cell_m,
        )

    def index(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised ``(ix, iy)`` of points (unbounded: may be outside 0..nx-1 / 0..ny-1)."""
        ix = np.floor((np.asarray(x, float) - self.origin_x) / self.cell_m).astype(np.int64)
        iy = np.floor((np.asarray(y, float) - self.origin_y) / self.cell_m).astype(np.int64)
        return ix, iy

    def inside(self, ix: Any, iy: Any) -> np.ndarray:
        ix, iy = np.asarray(ix), np.asarray(iy)
        return (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)

    def flat(self, ix: Any, iy: Any) -> np.ndarray:
        """Flat index of (ix, iy); -1 where outside the grid."""
        ix, iy = np.asarray(ix, np.int64), np.asarray(iy, np.int64)
        return np.where(self.inside(ix, iy), iy * self.nx + ix, -1)

    def unflat(self, cell: Any) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(cell, np.int64)
        return c % self.nx, c // self.nx

    def flat_index(self, x: Any, y: Any) -> np.ndarray:
        return self.flat(*self.index(x, y))

    def center(self, cell: Any) -> np.ndarray:
        ix, iy = self.unflat(cell)
        return np.stack(
            [self.origin_x + (ix + 0.5) * self.cell_m, self.origin_y + (iy + 0.5) * self.cell_m], axis=-1
        )

    def polygon(self, cell: int) -> Polygon:
        ix, iy = (int(v) for v in self.unflat(cell))
        x0 = self.origin_x + ix * self.cell_m
        y0 = self.origin_y + iy * self.cell_m
        return box(x0, y0, x0 + self.cell_m, y0 + self.cell_m)

    def free_polygon(self, cell: int, fmap: FloorMap) -> Any:
        """The cell's free part: the square minus walls and obstacles."""
        return self.polygon(cell).intersection(fmap.free_space)

    def neighbours(self, cell: int, radius: int) -> np.ndarray:
        """Flat ids of the grid cells within Chebyshev distance ``radius`` (the cell included)."""
        ix, iy = (int(v) for v in self.unflat(cell))
        xs = np.arange(max(0, ix - radius), min(self.nx, ix + radius + 1))
        ys = np.arange(max(0, iy - radius), min(self.ny, iy + radius + 1))
        gx, gy = np.meshgrid(xs, ys)
        return (gy * self.nx + gx).ravel()

    # ------------------------------------------------------------------ serialisation
    def to_json(self) -> dict[str, Any]:
        """Geometry parameters (free fractions travel separately as an array)."""
        return {
            "kind": self.kind,
            "origin_x": self.origin_x,
            "origin_y": self.origin_y,
            "cell_m": self.cell_m,
            "nx": self.nx,
            "ny": self.ny,
            "min_free_fraction": self.min_free_fraction,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], free_fraction: np.ndarray) -> SquareGrid:
        if d.get("kind", "square") != "square":
            raise GridError(f"unknown grid kind {d.get('kind')!r} (known: {', '.join(GRID_KINDS)})")
        return cls(
            float(d["origin_x"]),
            float(d["origin_y"]),
            float(d["cell_m"]),
            int(d["nx"]),
            int(d["ny"]),
            np.asarray(free_fraction, float).reshape(int(d["ny"]), int(d["nx"])),
            float(d.get("min_free_fraction", 0.1)),
        )


def grid_from_json(d: dict[str, Any], free_fraction: np.ndarray) -> SquareGrid:
    """Rebuild a grid saved with ``to_json`` (dispatches on ``kind``)."""
    kind = d.get("kind", "square")
    if kind == "square":
        return SquareGrid.from_json(d, free_fraction)
    raise GridError(f"unknown grid kind {kind!r} (known: {', '.join(GRID_KINDS)})")
