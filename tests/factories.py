"""Shared test builders: one home for the small fakes and fixtures-as-functions several test
modules need (tests never import other test modules)."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from shared.bus.messages import AcceptedMode, CellReference, Confidence, Mission, Pose, WheelState
from shared.planning.sampling import SampledPath
from shared.settings import REPO_ROOT

REPO = REPO_ROOT
KIT = REPO_ROOT.parent / "shared"  # the read-only reference kit beside the checkout
KIT_MAPS = KIT / "data" / "maps"
KIT_PEDESTRIANS = KIT / "data" / "pedestrians"
KIT_MAP_FILES = sorted(KIT_MAPS.glob("*.txt")) if KIT_MAPS.is_dir() else []  # the reference floor maps
needs_kit_maps = pytest.mark.skipif(not KIT_MAP_FILES, reason="reference data ../shared/data/maps not present")


# ---------------------------------------------------------------------- module layout
def module_imports(module: str) -> set[str]:
    """Every ``shared.*``/``services.*`` module a module imports, at any depth of its code (lazy
    imports inside functions included), read from its source without importing it."""
    import ast

    path = REPO / (module.replace(".", "/") + ".py")
    if not path.is_file():
        path = REPO / module.replace(".", "/") / "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:  # ``from shared.maps import model`` imports shared.maps.model
                sub = f"{node.module}.{a.name}"
                is_mod = (REPO / (sub.replace(".", "/") + ".py")).is_file() or (REPO / sub.replace(".", "/")).is_dir()
                out.add(sub if is_mod else node.module)
    return {m for m in out if m.split(".")[0] in ("shared", "services")}


def package_import_cycle(package: str) -> list[str] | None:
    """A cycle among the modules of ``package`` (its ``__init__`` excluded), or None."""
    base = REPO / package.replace(".", "/")
    mods = sorted(f"{package}.{p.stem}" for p in base.glob("*.py") if p.stem != "__init__")
    graph = {m: sorted(i for i in module_imports(m) if i in mods and i != m) for m in mods}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> list[str] | None:
        state[m] = 1
        for n in graph[m]:
            if state.get(n) == 1:
                return [*stack[stack.index(n):], n] if n in stack else [m, n]
            if n not in state:
                found = visit(n, [*stack, n])
                if found:
                    return found
        state[m] = 2
        return None

    for m in mods:
        if m not in state:
            found = visit(m, [m])
            if found:
                return found
    return None


# ---------------------------------------------------------------------- maps
def txt_square(x0: float, y0: float, size: float) -> str:
    """One polygon-text block: an axis-aligned square obstacle."""
    pts = [(x0, y0), (x0 + size, y0), (x0 + size, y0 + size), (x0, y0 + size), (x0, y0)]
    return "5\n" + "\n".join(f"{x} {y}" for x, y in pts) + "\n"


TWO_BLOCKS_TXT = txt_square(0, 0, 2) + txt_square(5, 5, 2)  # 7 x 7 box, two 2 x 2 blocks → 41 m²
FAST_HYPOTHESIS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def only_map_error(fn: Any, *args: Any) -> None:
    """``fn(*args)`` either returns a map (or a tuple of markers) or raises MapError, nothing else."""
    from shared.maps.model import FloorMap, MapError

    try:
        result = fn(*args)
    except MapError:
        return
    assert isinstance(result, (FloorMap, tuple))


MAP_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 30) | st.floats(allow_nan=False, width=32) | st.sampled_from(
        ["Feature", "FeatureCollection", "Polygon", "Point", "MultiPolygon", "wall", "obstacle", "danger", "place",
         "marker", "x"]
    ),
    lambda inner: st.lists(inner, max_size=6)
    | st.dictionaries(
        st.sampled_from(["type", "features", "geometry", "properties", "kind", "coordinates", "name", "id", "theta",
                         "meta", "cmd", "value", "x", "y"]),
        inner,
        max_size=6,
    ),
    max_leaves=40,
)  # fmt: skip  (JSON-like garbage shaped like GeoJSON / markers files)


def sq(x0: float, y0: float, x1: float, y1: float) -> tuple[tuple[float, float], ...]:
    """A closed axis-aligned rectangle ring."""
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))


class FakeModel:
    """Geometric stand-in for the classifier: heading change over the window → class."""

    n = 12
    latent = 5

    def __init__(self, model_id: str = "fake-geometric-v1") -> None:
        self.model_id = model_id
        self.meta = {"name": "fake"}

    def classify(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.asarray(w, np.float32).reshape(-1, 5, self.n)
        d = np.angle(np.exp(1j * (np.arctan2(w[:, 3, -1], w[:, 2, -1]) - np.arctan2(w[:, 3, 0], w[:, 2, 0]))))
        logits = np.stack([d / 0.05, -d / 0.05, np.full_like(d, 1.5)], 1)
        p = np.exp(logits - logits.max(1, keepdims=True))
        p /= p.sum(1, keepdims=True)
        z = np.stack([w[:, 0, -1], w[:, 1, -1], w[:, 2].mean(1), w[:, 3].mean(1), w[:, 4].mean(1)], 1)
        return p.astype(np.float32), z.astype(np.float32)

    def classify_one(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, z = self.classify(np.asarray(w)[None])
        return p[0], z[0]


def straight_path(x0: float, y0: float, theta: float, length: float, ds: float = 0.1) -> SampledPath:
    s = np.arange(0, length + 1e-9, ds)
    return SampledPath(s, x0 + s * math.cos(theta), y0 + s * math.sin(theta), np.full_like(s, theta), np.zeros_like(s))


def small_corridor_bmap(model_id: str = "fake-geometric-v1") -> tuple[Any, Any]:
    """(behavioural map, map) of an 8 x 2 m corridor from 3 + 3 straight paths in both directions (FakeModel)."""
    from shared.bmap.build import build_behavioural_map
    from shared.maps.model import FloorMap
    from shared.planning.sampling import PathSet

    fmap = FloorMap("corridor", sq(0, 0, 8, 2))
    paths = [straight_path(0.3, 0.4, 0.0, 7.4), straight_path(7.7, 0.8, math.pi, 7.4)] * 3
    bm = build_behavioural_map(fmap, FakeModel(model_id), paths=PathSet(paths, np.full(len(paths), -1)))
    return bm, fmap


def corridor_mission(mid: str = "m1", danger: Any = None, accepted: Any = ()) -> Mission:
    """A 20 m route along y = 2.5 (x 0 → 20), straight references in cells (0..19, 2)."""
    modes = [AcceptedMode(cls=k, theta_rad=t) for k, t in accepted]
    cells = [CellReference(ix=i, iy=2, cls="straight", theta_rad=0.0, kappa_1pm=0.0, z=[0.0] * 5, support=1.0,
                           accepted=modes)
             for i in range(0, 20)]  # fmt: skip
    xs = [i * 0.5 for i in range(41)]
    return Mission(mission_id=mid, map_hash="test", goal_x_m=20.0, goal_y_m=2.5, cell_m=1.0, origin_x_m=0.0,
                   origin_y_m=0.0, route_x_m=xs, route_y_m=[2.5] * len(xs), route_theta_rad=[0.0] * len(xs),
                   route_kappa_1pm=[0.0] * len(xs), cells=cells, danger_zones=danger or [])  # fmt: skip


def corridor_map(y0: float = 0.0, y1: float = 5.0, name: str = "corridor5") -> Any:
    """A 21 m corridor between y0 and y1 (the free space of :func:`corridor_mission`'s route along y = 2.5)."""
    from shared.maps.model import FloorMap

    return FloorMap(name, sq(0, y0, 21, y1))


def corridor_map_file(directory: Path, y0: float = 0.0, y1: float = 5.0) -> tuple[str, Any]:
    """:func:`corridor_map` written as GeoJSON in ``directory`` (for ``HUMANAV_MAPS__ACTIVE``): (path, the map as read back)."""
    from shared.maps.geojson import write_geojson
    from shared.maps.loading import load_map

    p = Path(directory) / f"corridor-{y0:g}-{y1:g}.geojson"
    write_geojson(corridor_map(y0, y1), p)
    return str(p), load_map(str(p))


def corridor_mission_on(fmap: Any, mid: str = "m1", **kw: Any) -> Mission:
    """:func:`corridor_mission` on ``fmap`` (its map hash: the guidance checks detours against its walls)."""
    return corridor_mission(mid, **kw).model_copy(update={"map_hash": fmap.content_hash()})


class Feeder:
    """Publishes pose + wheel state (+ confidence) at 50 Hz through a harness until stopped; fields mutable."""

    def __init__(self, h: Any, theta: float = 0.0, p_straight: float = 0.95, effort: float = 0.0, conf: bool = True,
                 x: float = 3.0) -> None:  # fmt: skip
        self.h, self.theta, self.p_straight, self.effort, self.conf, self.x = h, theta, p_straight, effort, conf, x
        self.stop = threading.Event()
        self.t = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        seq = 0
        while not self.stop.is_set():
            h = self.h
            h.publish(h.keys.wheels, WheelState(seq=seq, alpha_left_rad=0.0, alpha_right_rad=0.0,
                                                effort_left_nm=self.effort, effort_right_nm=self.effort))  # fmt: skip
            if self.conf:
                rest = (1 - self.p_straight) / 2
                h.publish(h.keys.confidence, Confidence(seq=seq, p_left=rest, p_right=1 - self.p_straight - rest,
                                                        p_straight=self.p_straight, latent=[0.0] * 5, x_m=self.x,
                                                        y_m=2.5))  # fmt: skip  # the window ends at the walker
            h.publish(h.keys.pose, Pose(seq=seq, x_m=self.x, y_m=2.5, theta_rad=self.theta, v_mps=0.6, odom_seq=seq))
            seq += 1
            self.stop.wait(0.02)

    def __enter__(self) -> Feeder:
        self.t.start()
        return self

    def __exit__(self, *a: Any) -> None:
        self.stop.set()
        self.t.join()


def wait_until(pred: Any, timeout: float = 5.0, period: float = 0.01) -> bool:
    """Poll ``pred`` until it is truthy or ``timeout`` passes; returns its last truth value."""
    end = time.monotonic() + timeout
    while True:
        if pred():
            return True
        if time.monotonic() > end:
            return bool(pred())
        time.sleep(period)


def wait_subscribed(h: Any, *keys: str, timeout: float = 10.0) -> None:
    """Wait until the harness's session knows a subscriber of every key (a started service's subscription
    has reached it, so a message published now is delivered). Keys the harness itself subscribes to match
    at once: use this for keys only a service subscribes to."""
    for key in keys:
        probe = h.bus.session.declare_publisher(key)
        try:
            assert wait_until(lambda p=probe: p.matching_status.matching, timeout), f"no subscriber of {key} within {timeout} s"
        finally:
            probe.undeclare()


def steps_after(coll: Any, first: Any, steps: int, pred: Any = None, timeout: float = 10.0) -> Any:
    """The first message of a harness collector whose ``seq`` is at least ``steps`` past ``first``'s (and that
    matches ``pred``): the publisher has stepped that often since ``first``, however loaded the machine is."""
    return coll.wait_for(lambda m: m.seq >= first.seq + steps and (pred is None or pred(m)), timeout=timeout)


__all__ = ["FAST_HYPOTHESIS", "KIT", "KIT_MAPS", "KIT_MAP_FILES", "KIT_PEDESTRIANS", "MAP_JSON_VALUES", "REPO",
           "TWO_BLOCKS_TXT", "FakeModel", "Feeder", "Path", "corridor_map", "corridor_map_file", "corridor_mission",
           "corridor_mission_on",
           "module_imports", "needs_kit_maps", "only_map_error", "package_import_cycle", "sq", "steps_after", "straight_path",
           "txt_square", "wait_subscribed",
           "wait_until"]
