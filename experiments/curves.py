"""Training curves of a run, in TensorBoard's event format: `tensorboard --logdir WORKDIR/tensorboard`.

Scalars (tag: what):
- `iaaformer/<term>`: the IAAformer's per-epoch mean loss and loss terms, read from the
  `iaa/metrics.jsonl` that `cia_jax.align.train.train` writes (one line per epoch);
- `trajgan/loss/<name>`: TrajGAN's per-chunk mean losses (discriminators, generator, R1);
- `trajgan/mmd/<name>`: MMD of 256 generated trajectories against the training trajectories
  every `MMD_EVERY` chunks (`cia_jax.trajgan.metrics.trajectory_mmd_test` with the training
  set as the reference; `ratio` near 1 means as close as two halves of the data are).

TrajGAN's scalars are recorded by `TrajGANCurves`, the host callback of
`cia_jax.trajgan.train.train` (the compiled training chunks stay pure), in
`trajgan/metrics.jsonl`; a resumed run drops the lines past its checkpoint. The event files are
then written from both JSONL files by `write_tensorboard` into a fresh folder that replaces the
previous one, so a rerun never duplicates points and a killed one never leaves half a curve.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import jax
import numpy as np

MMD_EVERY = 2  # chunks between MMD evaluations (a chunk is 200 steps)
MMD_SAMPLES = 256


class TrajGANCurves:
    """Host callback `(step, metrics, state)` for `cia_jax.trajgan.train.train`: appends one
    JSON line per chunk to `path` (losses, and MMD every `mmd_every` chunks)."""

    def __init__(
        self, path: str | os.PathLike, config, data, key: jax.Array, mmd_every: int = MMD_EVERY
    ):
        self.path, self.config, self.data, self.key = Path(path), config, data, key
        self.mmd_every = mmd_every
        self._first = True
        self._gen = None

    def _mmd(self, state) -> dict:
        from cia_jax.trajgan.metrics import trajectory_mmd_test
        from cia_jax.trajgan.train import generate, to_params

        params = to_params(self.config, state)
        if self._gen is None:
            self._gen = jax.jit(jax.vmap(generate, in_axes=(None, 0)))
        n = max(MMD_SAMPLES, self.data.shape[0] // 2)
        v = jax.random.normal(self.key, (n, self.config.latent_dim))
        out = trajectory_mmd_test(
            self._gen(params, v), self.data, params.norm.mean, params.norm.std
        )
        return {k: float(out[k]) for k in ("mmd_gen", "mmd_base", "ratio")}

    def __call__(self, step: int, metrics: dict, state) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self._first:  # resumed: forget what was recorded after the restored checkpoint
            self._first = False
            kept = [r for r in read_jsonl(self.path) if r["step"] < step]
            _write_lines(self.path, kept)
        rec = {"step": int(step), "loss": metrics}
        if (step // self.config.chunk) % self.mmd_every == 0 or step == self.config.num_steps:
            rec["mmd"] = self._mmd(state)
        with self.path.open("a") as f:
            f.write(json.dumps(rec) + "\n")


def _write_lines(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in rows))
    os.replace(tmp, path)


def read_jsonl(path: Path) -> list[dict]:
    """Records of a JSONL file (missing file: none; a torn last line is ignored)."""
    if not path.exists():
        return []
    out = []
    lines = path.read_text().splitlines()
    for n, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if n == len(lines) - 1:
                continue
            raise ValueError(f"{path}: line {n + 1}: not valid JSON") from None
    return out


def read_series(workdir: str | os.PathLike) -> dict[str, list[tuple[int, float]]]:
    """`{tag: [(step, value)]}` of the run's training curves (see the module docstring)."""
    workdir = Path(workdir)
    series: dict[str, list[tuple[int, float]]] = {}
    for r in read_jsonl(workdir / "iaa" / "metrics.jsonl"):
        for k, v in r.items():
            if k not in ("epoch", "step", "time") and isinstance(v, int | float):
                series.setdefault(f"iaaformer/{k}", []).append((int(r["step"]), float(v)))
    for r in read_jsonl(workdir / "trajgan" / "metrics.jsonl"):
        for group in ("loss", "mmd"):
            for k, v in r.get(group, {}).items():
                series.setdefault(f"trajgan/{group}/{k}", []).append((int(r["step"]), float(v)))
    return {k: [(s, x) for s, x in v if np.isfinite(x)] for k, v in series.items()}


def write_tensorboard(workdir: str | os.PathLike) -> Path | None:
    """Writes `workdir/tensorboard/` (one event file) from the run's curves; returns the folder,
    or None when there is nothing to write. The folder is built aside and swapped in."""
    from tensorboardX import SummaryWriter

    workdir = Path(workdir)
    series = read_series(workdir)
    if not series:
        return None
    final, tmp, old = (
        workdir / "tensorboard",
        workdir / ".tensorboard.tmp",
        workdir / ".tensorboard.old",
    )
    for p in (tmp, old):
        shutil.rmtree(p, ignore_errors=True)
    w = SummaryWriter(logdir=str(tmp), flush_secs=3600)
    for tag, pts in sorted(series.items()):
        for step, v in pts:
            w.add_scalar(tag, v, global_step=step)
    w.close()
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final


__all__ = ["TrajGANCurves", "read_series", "write_tensorboard", "read_jsonl"]
