"""What a demo writes besides its plots: ``metrics.json`` (runs + summary) and ``runs/*.npz`` (the raw
series of every :class:`shared.sim.metrics.RunRecord`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def save_metrics(out: Path, result: dict[str, Any]) -> Path:
    """``out/metrics.json``: ``{"runs": [...], "summary": {...}}``."""
    p = out / "metrics.json"
    p.write_text(json.dumps(result, indent=2))
    return p


def save_records(out: Path, records: dict[str, Any]) -> None:
    """``out/runs/<label>.npz`` per run: torque, truth, loc_err, diag and route arrays (among other people also
    peds, ped_ids, ped_roles and obstacles)."""
    import numpy as np

    d = out / "runs"
    d.mkdir(exist_ok=True)
    for label, rec in records.items():
        crowd = {"peds": rec.peds, "ped_ids": np.array(rec.ped_ids), "ped_roles": np.array(rec.ped_roles),
                 "obstacles": rec.obstacles} if rec.ped_ids else {}  # fmt: skip
        np.savez_compressed(d / (label.replace("/", "_") + ".npz"), torque=rec.torque, truth=rec.truth,
                            loc_err=rec.loc_err, diag=rec.diag, route=rec.route, **crowd)  # fmt: skip
