"""The demo's plots per map: every run's trajectory over the behavioural map, the torque and the
confidence / λ traces over time (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def plot_all(out: Path, records: dict[str, Any], maps: dict[str, Any], bmaps: dict[str, Any] | None = None) -> None:
    """``trajectories_<map>.png``, ``torque_<map>.png`` and ``confidence_<map>.png`` of every map (first person)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from services.demo.records import file_stem
    from shared.maps.plot import plot_map
    from shared.sim.metrics import mode_code

    disengaged = mode_code("disengaged")

    def save(fig: Any, title: str, name: str) -> None:
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / name, dpi=80)
        plt.close(fig)

    def traces(n: int) -> tuple[Any, Any]:
        """One row per profile over a shared time axis."""
        return plt.subplots(n, 1, figsize=(9, 1.9 * n), squeeze=False, sharex=True)

    for map_name, fmap in maps.items():
        recs = [r for r in records.values() if r.map == map_name and r.person == 0]  # --people: the first person
        if not recs:
            continue
        profiles = list(dict.fromkeys(r.profile for r in recs))
        ctrls = list(dict.fromkeys(r.controller for r in recs))
        run = {(r.controller, r.profile): r for r in recs}
        bmap = (bmaps or {}).get(map_name)
        stem = file_stem(map_name)
        # ---- trajectories
        fig, axes = plt.subplots(len(ctrls), len(profiles), figsize=(3.6 * len(profiles), 3.6 * len(ctrls)), squeeze=False)
        for i, c in enumerate(ctrls):
            for j, p in enumerate(profiles):
                ax = axes[i][j]
                r = run.get((c, p))
                drawn = False
                if bmap is not None:
                    try:
                        from shared.bmap.plot import plot_behavioural_map

                        plot_behavioural_map(bmap, fmap, ax)
                        drawn = True
                    except Exception:  # noqa: BLE001
                        drawn = False
                if not drawn:
                    plot_map(fmap, ax, labels=False, markers=False)
                ax.set_title(f"{p} — {c}", fontsize=9)
                if r is None:
                    continue
                if len(r.route):
                    ax.plot(r.route[:, 0], r.route[:, 1], "--", color="tab:green", lw=1.2, label="route")
                if len(r.truth):
                    ax.plot(r.truth[:, 1], r.truth[:, 2], color="tab:red", lw=1.5, label="walker")
                for t, k, _d in r.events:
                    if k == "collision" and len(r.truth):
                        i_t = min(len(r.truth) - 1, int(abs(r.truth[:, 0] - t).argmin()))
                        ax.plot(r.truth[i_t, 1], r.truth[i_t, 2], "kx", ms=8)
                if len(r.diag):
                    dis = r.diag[:, 1] == disengaged
                    if dis.any() and len(r.truth):
                        idx = [int(abs(r.truth[:, 0] - t).argmin()) for t in r.diag[dis, 0]]
                        ax.plot(r.truth[idx, 1], r.truth[idx, 2], ".", color="orange", ms=3, label="disengaged")
                ax.set_xlabel("")
                ax.set_ylabel("")
        axes[0][0].legend(fontsize=7, loc="best")
        save(fig, f"{fmap.name}: walker trajectories (red) and route (green)", f"trajectories_{stem}.png")
        # ---- torque traces
        fig, axes = traces(len(profiles))
        for j, p in enumerate(profiles):
            ax = axes[j][0]
            for c, col in zip(ctrls, ("tab:blue", "tab:orange", "tab:green"), strict=False):
                r = run.get((c, p))
                if r is not None and len(r.torque):
                    ax.plot(r.torque[:, 0], (r.torque[:, 1] + r.torque[:, 2]) / 2, color=col, lw=0.9, label=c)
            ax.axhline(0.5, color="grey", lw=0.5, ls=":")
            ax.axhline(-0.5, color="grey", lw=0.5, ls=":")
            ax.set_ylabel(f"{p}\nτ [N·m]", fontsize=8)
            ax.legend(fontsize=7, loc="upper right")
        axes[-1][0].set_xlabel("time since start [s]")
        save(fig, f"{fmap.name}: mean front-wheel torque (dotted: perception threshold)", f"torque_{stem}.png")
        # ---- confidence / λ traces (behavioural law)
        fig, axes = traces(len(profiles))
        for j, p in enumerate(profiles):
            ax = axes[j][0]
            r = run.get(("behavioural", p))
            if r is not None and len(r.diag):
                g = r.diag
                ax.plot(g[:, 0], g[:, 3], color="tab:purple", lw=0.9, label="ε (confidence of an accepted behaviour)")
                ax.plot(g[:, 0], g[:, 2], color="tab:gray", lw=0.9, label="λ = 1 − ε")
                dis = g[:, 1] == disengaged
                if dis.any():
                    ax.fill_between(g[:, 0], 0, 1, where=dis, color="orange", alpha=0.25, label="disengaged")
            ax.set_ylim(-0.05, 1.05)
            ax.set_ylabel(p, fontsize=8)
            ax.legend(fontsize=7, loc="upper right")
        axes[-1][0].set_xlabel("time since start [s]")
        save(fig, f"{fmap.name}: classifier confidence ε of the cell's accepted behaviours (behavioural law)",
             f"confidence_{stem}.png")
