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


def file_stem(name: str) -> str:
    """A map name or file (``../x/room.yaml`` → ``room``) as a safe file-name part."""
    import re

    n = str(name)
    stem = Path(n).stem if ("/" in n or Path(n).suffix) else n
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", stem) or "map"


def save_records(out: Path, records: dict[str, Any]) -> None:
    """``out/runs/<map>_<profile>_<controller>[_p<k>].npz`` per run: torque, truth, loc_err, diag and route arrays
    (among other people also peds, ped_ids, ped_roles and obstacles)."""
    import numpy as np

    from shared.common.files import save_npz_atomic

    d = out / "runs"
    d.mkdir(exist_ok=True)
    for rec in records.values():
        crowd = {"peds": rec.peds, "ped_ids": np.array(rec.ped_ids), "ped_roles": np.array(rec.ped_roles),
                 "obstacles": rec.obstacles} if rec.ped_ids else {}  # fmt: skip
        name = "_".join([file_stem(rec.map), rec.profile, rec.controller] + ([f"p{rec.person}"] if rec.person else []))
        save_npz_atomic(d / (name + ".npz"), torque=rec.torque, truth=rec.truth, loc_err=rec.loc_err, diag=rec.diag,
                        route=rec.route, **crowd)  # fmt: skip
