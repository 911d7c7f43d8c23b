"""The stages behind `python -m experiments.run` (thin glue over the library)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np


def priors_stage(cfg, priors: list, workdir: Path) -> dict:
    """Writes a per-video summary of the priors to `workdir/priors_summary.json`."""
    rows = [
        {
            "frames": int(p.length),
            "contact_fraction": float(np.asarray(p.contact).mean()),
            "wrist_start": np.asarray(p.wrist_pos[0]).round(4).tolist(),
            "wrist_end": np.asarray(p.wrist_pos[-1]).round(4).tolist(),
        }
        for p in priors
    ]
    out = {"task": cfg.task, "videos": len(priors), "per_video": rows}
    (workdir / "priors_summary.json").write_text(json.dumps(out, indent=1))
    return out


def run(cfg, priors: list, workdir: Path, stages: set, args, t_start: float) -> int:
    """Runs the requested stages; returns the process exit code."""
    priors_stage(cfg, priors, workdir)
    print(f"[done] {time.time() - t_start:.1f} s; workdir {workdir}")
    return 0
