"""Training of the IAAformer (and its peers) on pairs of videos of one task.

The data set (all training videos, padded to one length) lives on the device; a jitted
`train_step(state, data, key)` samples `pairs` ordered pairs of distinct videos and
`frames` sorted random frames of each (TCC's sampling), builds the hindsight-augmented
copies, embeds, and takes one optax step. A whole epoch of `steps_per_epoch` steps is one
`lax.scan`, so the host is touched once per epoch: it appends the epoch's mean metrics to
`metrics.jsonl`, saves an orbax checkpoint (keeping the last `keep`), and prints one
progress line to stderr. A run restarted in the same workdir resumes from the last
checkpoint; keys derive from `(seed, epoch)`, so a resumed run gives the same parameters as
an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
from flax import struct

from cia_jax import checkpoint, fault
from cia_jax.align import augment, losses, metrics, peers
from cia_jax.align.augment import HindsightConfig
from cia_jax.align.model import IAAConfig, embed, embed_frames, init_params
from cia_jax.priors.format import Priors, pad_batch


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything one alignment run depends on (hashable, JSON-serialisable).

    Attributes:
      task: task name (`cia_jax.tasks.TASKS`).
      method: a key of `peers.METHODS` ("iaa", "tcc", "lav", "casa", ablations).
      model: encoder structure (the method may override fields).
      aug: hindsight-augmentation strengths.
      frames: frames sampled per video per step.
      pairs: video pairs per step.
      epochs, steps_per_epoch: training length; one epoch is one compiled `lax.scan`.
      lr, warmup, weight_decay, clip: AdamW with linear warmup and cosine decay.
      temperature: `lambda_temp` of all softmaxes.
      seed: PRNG seed of initialisation and sampling.
      keep: checkpoints kept.
      n_train, n_val, data_seed: synthetic videos (used by `experiments.alignment`).
      eval_stride: stride of Kendall's tau.
    """

    task: str = "grasp"
    method: str = "iaa"
    # CPU-sized defaults (2 shared cores): a 15-frame receptive field matters more than width.
    model: IAAConfig = IAAConfig(window=15, dim=32, heads=2, temporal_layers=1)
    aug: HindsightConfig = HindsightConfig()
    frames: int = 24
    pairs: int = 4
    epochs: int = 8
    steps_per_epoch: int = 25
    lr: float = 1e-3
    warmup: int = 50
    weight_decay: float = 1e-4
    clip: float = 1.0
    temperature: float = 0.1
    seed: int = 0
    keep: int = 3
    n_train: int = 40
    n_val: int = 12
    data_seed: int = 1000
    eval_stride: int = 1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        d["model"] = IAAConfig(**d["model"])
        d["aug"] = HindsightConfig(**d["aug"])
        return cls(**d)


def get_config(quick: bool = False, **overrides) -> TrainConfig:
    """Default config; `quick=True` is the < 3 minute CPU smoke configuration."""
    cfg = TrainConfig()
    if quick:
        cfg = dataclasses.replace(
            cfg,
            model=IAAConfig(window=7, dim=32, heads=2, temporal_layers=1),
            epochs=4,
            n_train=16,
            n_val=6,
        )
    return dataclasses.replace(cfg, **overrides)


@struct.dataclass
class TrainState:
    """Step counter, encoder parameters, optimiser state."""

    step: jax.Array
    params: dict
    opt_state: optax.OptState


def make_optimizer(cfg: TrainConfig) -> optax.GradientTransformation:
    total = cfg.epochs * cfg.steps_per_epoch
    sched = optax.warmup_cosine_decay_schedule(
        0.0, cfg.lr, min(cfg.warmup, total // 2), max(total, 1), end_value=0.05 * cfg.lr
    )
    return optax.chain(
        optax.clip_by_global_norm(cfg.clip), optax.adamw(sched, weight_decay=cfg.weight_decay)
    )


def init_state(cfg: TrainConfig, key: jax.Array) -> TrainState:
    mcfg = peers.get_method(cfg.method).model_config(cfg.model)
    params = init_params(mcfg, key)
    return TrainState(jnp.zeros((), jnp.int32), params, make_optimizer(cfg).init(params))


def sample_frames(key: jax.Array, mask: jax.Array, k: int) -> tuple[jax.Array, jax.Array]:
    """`k` distinct real frames in increasing order (Gumbel top-k); `(frames [k], valid [k])`."""
    scores = jnp.where(mask, jax.random.gumbel(key, mask.shape), -jnp.inf)
    top, idx = jax.lax.top_k(scores, k)
    order = jnp.argsort(jnp.where(jnp.isfinite(top), idx, mask.shape[0] + idx))
    return idx[order], jnp.isfinite(top)[order]


def _take(data: Priors, i: jax.Array) -> Priors:
    return jax.tree.map(lambda x: x[i], data)


def pair_loss(params, data: Priors, idx: jax.Array, key: jax.Array, cfg: TrainConfig):
    """Loss and metrics of one pair `idx = (i, j, other)` of videos in `data: [V, T, ...]`."""
    method = peers.get_method(cfg.method)
    mcfg = method.model_config(cfg.model)
    k_fi, k_fj, k_aug, k_casa = jax.random.split(key, 4)
    p_i, p_j, p_o = _take(data, idx[0]), _take(data, idx[1]), _take(data, idx[2])
    f_i, v_i = sample_frames(k_fi, p_i.mask, cfg.frames)
    z_i = embed_frames(params, p_i, f_i, mcfg)
    t = cfg.temperature
    if method.loss == "casa":
        # Temporal augmentation of video i: another frame subset, small wrist noise.
        f_a, v_a = sample_frames(k_casa, p_i.mask, cfg.frames)
        p_aug = augment.action_augment(
            k_aug,
            p_i.replace(body_pose=None),
            p_i,
            dataclasses.replace(cfg.aug, p_swap=0.0, sigma_pos=0.01, sigma_rot=0.05),
        )
        z_a = embed_frames(params, p_aug, f_a, mcfg)
        length = jnp.sum(p_i.mask)
        loss = peers.casa_loss(z_i, z_a, f_i.astype(z_i.dtype), f_a.astype(z_i.dtype), length, t)
        return loss, {"total": loss}
    f_j, v_j = sample_frames(k_fj, p_j.mask, cfg.frames)
    z_j = embed_frames(params, p_j, f_j, mcfg)
    if method.loss == "tcc":
        loss = losses.tcc_loss(z_i, z_j, t, v_i, v_j)
        return loss, {"total": loss, "tcc": loss}
    if method.loss == "lav":
        len_i, len_j = jnp.sum(p_i.mask), jnp.sum(p_j.mask)
        loss = peers.lav_loss(z_i, z_j, f_i.astype(z_i.dtype), f_j.astype(z_j.dtype), len_i, len_j)
        return loss, {"total": loss}
    if not method.hindsight:
        return peers.iaa_loss_without_hindsight(z_i, z_j, t, method.weights, v_i, v_j)
    # Action augmentation (swap branch from a third video); object copy: video j's first
    # object frame, or video i's own object stream stalled part way (its negative frames only).
    p_act = augment.action_augment(k_aug, p_i, p_o, cfg.aug)
    p_obj, neg = augment.object_negatives(jax.random.fold_in(k_aug, 1), p_i, p_j, cfg.aug)
    z_act = embed_frames(params, p_act, f_i, mcfg)
    z_obj = embed_frames(params, p_obj, f_i, mcfg)
    return losses.total_loss(
        z_i, z_j, z_act, z_obj, t, method.weights, v_i, v_j, mask_object=neg[f_i]
    )


def sample_pairs(key: jax.Array, n: int, cfg: TrainConfig) -> tuple[jax.Array, jax.Array]:
    """The `cfg.pairs` pairs of one step among `n` videos: `(idx [pairs, 3], keys [pairs])`.

    `idx[p] = (i, j, other)` with `j != i` and `other != i`; `keys[p]` drives the frame
    sampling and augmentation of pair `p` (`pair_loss`).
    """
    k_i, k_j, k_o, k_loss = jax.random.split(key, 4)
    i = jax.random.randint(k_i, (cfg.pairs,), 0, n)
    j = (i + jax.random.randint(k_j, (cfg.pairs,), 1, n)) % n
    o = (i + jax.random.randint(k_o, (cfg.pairs,), 1, n)) % n
    return jnp.stack([i, j, o], axis=1), jax.random.split(k_loss, cfg.pairs)


def batch_loss(params, data: Priors, idx: jax.Array, keys: jax.Array, cfg: TrainConfig):
    """Mean loss and mean metrics of the pairs `idx [B, 3]` (keys `[B]`) -> `(loss, parts)`.

    `B` is any number of pairs (the data-parallel step calls it on each device's share).
    """
    loss, parts = jax.vmap(lambda ix, k: pair_loss(params, data, ix, k, cfg))(idx, keys)
    return jnp.mean(loss), jax.tree.map(jnp.mean, parts)


def apply_gradients(state: TrainState, grads: dict, cfg: TrainConfig) -> TrainState:
    """One AdamW update (`make_optimizer(cfg)`) of `state` with `grads`; `step + 1`."""
    updates, opt_state = make_optimizer(cfg).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    return state.replace(step=state.step + 1, params=params, opt_state=opt_state)


def train_step(state: TrainState, data: Priors, key: jax.Array, cfg: TrainConfig):
    """One optax step on `cfg.pairs` random pairs of `data: [V, T, ...]` -> `(state, metrics)`.

    Pure; jit it with `cfg` static (as `make_epoch_fn` does inside `lax.scan`). Composed of
    `sample_pairs`, `batch_loss` and `apply_gradients`, which `cia_jax.parallel.data_parallel`
    reuses with the pairs sharded over devices.
    """
    idx, keys = sample_pairs(key, data.mask.shape[0], cfg)
    (loss, parts), grads = jax.value_and_grad(batch_loss, has_aux=True)(
        state.params, data, idx, keys, cfg
    )
    out = {**parts, "loss": loss, "grad_norm": optax.global_norm(grads)}
    return apply_gradients(state, grads, cfg), out


def make_epoch_fn(cfg: TrainConfig):
    """Jitted `(state, data, key) -> (state, mean metrics)` running one epoch in `lax.scan`."""

    def epoch(state, data, key):
        keys = jax.random.split(key, cfg.steps_per_epoch)
        state, ms = jax.lax.scan(lambda s, k: train_step(s, data, k, cfg), state, keys)
        return state, jax.tree.map(jnp.mean, ms)

    return jax.jit(epoch, donate_argnums=0)


def _progress(cfg: TrainConfig, epoch: int, loss: float, t0: float, done0: int) -> None:
    total = cfg.epochs * cfg.steps_per_epoch
    step = (epoch + 1) * cfg.steps_per_epoch
    rate = (time.time() - t0) / max(step - done0, 1)
    eta = int(rate * (total - step))
    sys.stderr.write(
        f"\r[align {cfg.method} {cfg.task} seed {cfg.seed}] epoch {epoch + 1}/{cfg.epochs} "
        f"step {step}/{total} loss {loss:.4f} eta {eta // 60}:{eta % 60:02d}  "
    )
    if epoch + 1 == cfg.epochs:
        sys.stderr.write("\n")
    sys.stderr.flush()


def train(cfg: TrainConfig, workdir: str | Path, videos: Sequence[Priors]) -> TrainState:
    """Trains (or resumes) in `workdir` on unpadded `videos`; returns the final state.

    A finished run is only restored (`videos` is then not read).
    """
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    tmp = workdir / "config.json.tmp"  # a kill mid-write leaves the old file, never half of one
    tmp.write_text(json.dumps(cfg.to_dict(), indent=1))
    os.replace(tmp, workdir / "config.json")
    base = jax.random.key(cfg.seed)
    state = init_state(cfg, jax.random.fold_in(base, 0))
    mngr = ocp.CheckpointManager(
        workdir / "ckpt", options=ocp.CheckpointManagerOptions(max_to_keep=cfg.keep, create=True)
    )
    start = 0
    state, latest = checkpoint.restore_newest(mngr, state, "[align]")
    if latest is not None:
        start = latest
        sys.stderr.write(f"[align] resumed from checkpoint epoch {latest} in {workdir}\n")
    if start >= cfg.epochs:
        mngr.close()
        return state
    data = pad_batch(list(videos))
    log_path = workdir / "metrics.jsonl"
    if log_path.exists():  # drop lines of epochs after the restored checkpoint (and a torn one)
        lines = log_path.read_text().split("\n")
        kept = [ln for ln in lines[:-1] if ln.strip() and json.loads(ln)["epoch"] <= start]
        tmp = log_path.with_name(log_path.name + ".tmp")
        tmp.write_text("".join(ln + "\n" for ln in kept))
        os.replace(tmp, log_path)
    run_epoch = make_epoch_fn(cfg)
    t0 = time.time()
    for epoch in range(start, cfg.epochs):
        key = jax.random.fold_in(jax.random.fold_in(base, 1), epoch)
        state, ms = run_epoch(state, data, key)
        ms = {k: float(v) for k, v in jax.device_get(ms).items()}
        fault.point("iaa_epoch")
        mngr.save(epoch + 1, args=ocp.args.StandardSave(state))
        mngr.wait_until_finished()
        with log_path.open("a") as f:
            f.write(
                json.dumps(
                    {"epoch": epoch + 1, "step": int(state.step), **ms, "time": time.time() - t0}
                )
                + "\n"
            )
        _progress(cfg, epoch, ms["loss"], t0, start * cfg.steps_per_epoch)
    mngr.close()
    return state


def embed_videos(params: dict, mcfg: IAAConfig, videos: Sequence[Priors]) -> list[np.ndarray]:
    """Per-video `[T_k, out_dim]` numpy embeddings (one vmapped call over the padded batch)."""
    data = pad_batch(list(videos))
    z = jax.vmap(embed, in_axes=(None, 0, None))(params, data, mcfg)
    z = np.asarray(z)
    return [z[k, : v.length] for k, v in enumerate(videos)]


def evaluate_params(
    params: dict, cfg: TrainConfig, train_videos: Sequence[Priors], val_videos: Sequence[Priors]
) -> dict[str, float]:
    """The three metrics (Sec. 4.1.3) of a frozen encoder on held-out videos."""
    mcfg = peers.get_method(cfg.method).model_config(cfg.model)
    tr = embed_videos(params, mcfg, train_videos)
    va = embed_videos(params, mcfg, val_videos)
    tr_ph = [np.asarray(v.phase) for v in train_videos]
    va_ph = [np.asarray(v.phase) for v in val_videos]
    return metrics.evaluate(tr, tr_ph, va, va_ph, cfg.eval_stride)


def train_and_evaluate(
    cfg: TrainConfig,
    workdir: str | Path,
    train_videos: Sequence[Priors],
    val_videos: Sequence[Priors],
) -> dict[str, float]:
    """Trains (resuming if possible), evaluates on `val_videos`, writes `eval.json`."""
    state = train(cfg, workdir, train_videos)
    result = evaluate_params(state.params, cfg, train_videos, val_videos)
    (Path(workdir) / "eval.json").write_text(json.dumps(result, indent=1))
    return result
