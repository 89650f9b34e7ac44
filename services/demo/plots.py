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


def plot_crowd(out: Path, records: dict[str, Any], maps: dict[str, Any], *, body_radius_m: float = 0.33,
               body_offset_m: float = 0.3) -> list[Path]:  # fmt: skip
    """``crossing_<map>.png`` for runs among other people (first person of each profile): top, the walker's
    trajectory (red), its route (green), each other person's walk (blue) with both positions every 2 s
    (numbered) and the walker's footprint and the person's disc at their closest approach (gap in metres);
    bottom, that gap and the walker's speed over time (grey: a detour in force; orange: no safe detour)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Circle

    from services.demo.records import file_stem
    from shared.maps.plot import plot_map
    from shared.sim.metrics import mode_code

    written = []
    for map_name, fmap in maps.items():
        recs = [r for r in records.values() if r.map == map_name and r.person == 0 and r.ped_ids]
        if not recs:
            continue
        fig, axes = plt.subplots(2, len(recs), figsize=(5.2 * len(recs), 8.4), squeeze=False,
                                 gridspec_kw={"height_ratios": [2.2, 1]})  # fmt: skip
        for j, r in enumerate(recs):
            ax = axes[0][j]
            plot_map(fmap, ax, labels=False, markers=False)
            ax.set_title(f"{r.profile} — {r.controller}", fontsize=9)
            tr = r.truth
            if len(r.route):
                ax.plot(r.route[:, 0], r.route[:, 1], "--", color="tab:green", lw=1.2, label="route")
            if len(tr):
                ax.plot(tr[:, 1], tr[:, 2], color="tab:red", lw=1.6, label="walker")
            body = np.column_stack([tr[:, 1] + body_offset_m * np.cos(tr[:, 3]), tr[:, 2] + body_offset_m * np.sin(tr[:, 3])])
            gax = axes[1][j]
            for k, pid in enumerate(r.ped_ids):
                rows = r.peds[r.peds[:, 1] == k]
                if not len(rows) or len(tr) < 2:
                    continue
                ax.plot(rows[:, 2], rows[:, 3], color="tab:blue", lw=1.2, label="other people" if k == 0 else None)
                ax.annotate("", xy=rows[-1, 2:4], xytext=rows[max(0, len(rows) - 8), 2:4],
                            arrowprops={"arrowstyle": "->", "color": "tab:blue"})  # fmt: skip
                bx, by = np.interp(rows[:, 0], tr[:, 0], body[:, 0]), np.interp(rows[:, 0], tr[:, 0], body[:, 1])
                gap = np.hypot(rows[:, 2] - bx, rows[:, 3] - by) - rows[:, 4] - body_radius_m
                i = int(np.argmin(gap))
                ax.add_patch(Circle((bx[i], by[i]), body_radius_m, fill=False, color="tab:red", lw=1.0))
                ax.add_patch(Circle((rows[i, 2], rows[i, 3]), rows[i, 4], fill=False, color="tab:blue", lw=1.0))
                ax.text(rows[i, 2], rows[i, 3] + rows[i, 4] + 0.1, f"{gap[i]:.2f} m", color="tab:blue", fontsize=7)
                for tm in np.arange(np.ceil(rows[0, 0] / 2) * 2, rows[-1, 0], 2.0):
                    q = int(np.argmin(abs(rows[:, 0] - tm)))
                    w = int(np.argmin(abs(tr[:, 0] - tm)))
                    ax.plot(rows[q, 2], rows[q, 3], ".", color="tab:blue", ms=4)
                    ax.plot(tr[w, 1], tr[w, 2], ".", color="tab:red", ms=4)
                    ax.text(rows[q, 2] + 0.1, rows[q, 3], f"{tm:.0f}", color="tab:blue", fontsize=6)
                    ax.text(tr[w, 1] + 0.1, tr[w, 2] - 0.25, f"{tm:.0f}", color="tab:red", fontsize=6)
                gax.plot(rows[:, 0], gap, lw=1.0, label=f"gap to {pid} [m]")
            if len(tr) > 1:  # over ±0.1 s (the real stack's ground truth arrives in bursts)
                tt = np.arange(tr[0, 0] + 0.1, tr[-1, 0] - 0.1, 0.05)
                xa, ya = np.interp(tt - 0.1, tr[:, 0], tr[:, 1]), np.interp(tt - 0.1, tr[:, 0], tr[:, 2])
                xb, yb = np.interp(tt + 0.1, tr[:, 0], tr[:, 1]), np.interp(tt + 0.1, tr[:, 0], tr[:, 2])
                gax.plot(tt, np.hypot(xb - xa, yb - ya) / 0.2, color="tab:red", lw=0.8, label="walker speed [m/s]")
            ob = r.obstacles
            if len(ob):
                gax.fill_between(ob[:, 0], 0, 3, where=ob[:, 2] > 0.5, color="grey", alpha=0.25, label="detour")
            if len(r.diag):
                blocked = r.diag[:, 1] == mode_code("blocked")
                if blocked.any():
                    gax.fill_between(r.diag[:, 0], 0, 3, where=blocked, color="orange", alpha=0.3, label="no safe detour")
            gax.axhline(0.5, color="grey", lw=0.5, ls=":")
            gax.set_ylim(0, 3)
            gax.set_xlabel("time since start [s]")
            gax.legend(fontsize=6, loc="upper right")
        axes[0][0].legend(fontsize=7, loc="best")
        fig.suptitle(f"{fmap.name}: the walker (red) among other people (blue); dotted: 0.5 m gap")
        fig.tight_layout()
        path = out / f"crossing_{file_stem(map_name)}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written
