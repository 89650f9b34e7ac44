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
    """``out/runs/<label>.npz`` per run: torque, truth, loc_err, diag and route arrays."""
    from shared.common.files import save_npz_atomic

    d = out / "runs"
    d.mkdir(exist_ok=True)
    for rec in records.values():
        name = "_".join([file_stem(rec.map), rec.profile, rec.controller] + ([f"p{rec.person}"] if rec.person else []))
        save_npz_atomic(d / (name + ".npz"), torque=rec.torque, truth=rec.truth, loc_err=rec.loc_err, diag=rec.diag,
                        route=rec.route)  # fmt: skip
