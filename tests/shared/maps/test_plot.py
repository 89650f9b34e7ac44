"""plot_map (shared/maps/plot.py)."""

from __future__ import annotations

from pathlib import Path

from shared.maps.loading import load_bundled
from shared.maps.plot import plot_map


def test_plot_map_draws_everything(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = load_bundled("povo2Atrium")
    fig, ax = plt.subplots()
    assert plot_map(m, ax) is ax
    texts = {t.get_text() for t in ax.texts}
    assert {"stairs", "hall", "21", "64"} <= texts
    assert any(p.get_hatch() == "//" for p in ax.patches)
    fig.savefig(tmp_path / "atrium.png")
    assert (tmp_path / "atrium.png").stat().st_size > 1000
    plt.close(fig)
