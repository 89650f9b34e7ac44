"""plot_behavioural_map (shared/bmap/plot.py)."""

from __future__ import annotations

from pathlib import Path

from shared.bmap.plot import plot_behavioural_map
from tests.factories import small_corridor_bmap
from tests.factories import straight_path as straight


def test_plot(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bm, fmap = small_corridor_bmap()
    fig, ax = plt.subplots()
    plot_behavioural_map(bm, fmap, ax, route=straight(0.3, 1.0, 0.0, 7.0))
    fig.savefig(tmp_path / "b.png")
    plt.close(fig)
    assert (tmp_path / "b.png").read_bytes()[:4] == b"\x89PNG"
