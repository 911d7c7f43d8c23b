"""TrajGAN adversarial training on the action priors of one task (Sec. 3.4).

Loss: the non-saturating logistic GAN loss (Goodfellow et al. 2014) for both discriminators,
with the R1 penalty `gamma / 2 * E_real |grad_x D(x)|^2` (Mescheder et al. 2018) on real
trajectories for D (`r1_gamma`) and on real contact points for D_c (`r1_gamma_c`). The generator minimises
`softplus(-D(G(v))) + contact_weight * softplus(-D_c(C(G(v))))`. Adam (b1 = 0.5, b2 = 0.99)
for both players, one D step and one G step per training step. The returned generator is the
exponential moving average of G's weights (decay `config.ema_decay` per step), which averages
out the oscillation of the adversarial game (Karras et al. 2018).

`train_step(state, batch, key) -> (state, metrics)` is pure and jitted; `train_chunk` runs
`config.chunk` steps in one `lax.scan`, drawing batches from the whole data set on device.
`train` is the host loop: progress (step, losses, ETA) on stderr once per chunk and, with a
workdir, orbax checkpoints of the full `TrainState` that a later call resumes from.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import optax
import orbax.checkpoint as ocp
from flax import struct

from cia_jax import checkpoint, fault
from cia_jax.trajgan.contact import contact_point
from cia_jax.trajgan.data import Normalizer, fit_normalizer
from cia_jax.trajgan.model import (
    ContactDiscriminator,
    Discriminator,
    Generator,
    TrajGANConfig,
    gripper_sigmoid,
)


@struct.dataclass
class TrajGANParams:
    """A trained generator: weights, data normalisation and (static) configuration.

    Attributes:
      generator: flax variables of `Generator(config)`.
      norm: per-channel normalisation of the training data.
      config: the static `TrajGANConfig` (not a pytree leaf).
    """

    generator: dict
    norm: Normalizer
    config: TrajGANConfig = struct.field(pytree_node=False)


@struct.dataclass
class TrainState:
    """Full training state (a pytree; checkpointed as a whole)."""

    step: jax.Array
    g_params: dict
    g_ema: dict
    d_params: dict
    g_opt: optax.OptState
    d_opt: optax.OptState
    norm: Normalizer


def _optimizers(config: TrajGANConfig) -> tuple[optax.GradientTransformation, ...]:
    return (
        optax.adam(config.lr_g, b1=0.5, b2=0.99),
        optax.adam(config.lr_d, b1=0.5, b2=0.99),
    )


def _check_data(config: TrajGANConfig, data: jax.Array) -> None:
    if data.ndim != 3 or data.shape[1:] != (config.steps, 7):
        raise ValueError(f"TrajGAN data: shape {list(data.shape)}, expected [N,{config.steps},7]")
    if data.shape[0] < 2:
        raise ValueError(f"TrajGAN data: {data.shape[0]} trajectories, need at least 2")


def init_state(config: TrajGANConfig, data: jax.Array, key: jax.Array) -> TrainState:
    """Initial `TrainState` for training on `data [N, steps, 7]` (fits the normaliser on it)."""
    _check_data(config, data)
    kg, kd, kc = jax.random.split(key, 3)
    g_params = Generator(config).init(kg, jnp.zeros((config.latent_dim,)))
    x = jnp.zeros((2, config.steps, 7))
    d_params = {
        "d": Discriminator(config).init(kd, x),
        "dc": ContactDiscriminator(config).init(kc, jnp.zeros((2, 3))),
    }
    opt_g, opt_d = _optimizers(config)
    return TrainState(
        step=jnp.zeros((), jnp.int32),
        g_params=g_params,
        g_ema=g_params,
        d_params=d_params,
        g_opt=opt_g.init(g_params),
        d_opt=opt_d.init(d_params),
        norm=fit_normalizer(jnp.asarray(data, jnp.float32)),
    )


def _contact_norm(norm: Normalizer, x_norm: jax.Array) -> jax.Array:
    """`[B, 3]` normalised contact points of normalised trajectories `x_norm [B, steps, 7]`."""
    tau = norm.denormalize(x_norm)
    return (jax.vmap(contact_point)(tau) - norm.mean[:3]) / norm.std[:3]


def _fake(config: TrajGANConfig, g_params: dict, key: jax.Array, constrain=None) -> jax.Array:
    v = jax.random.normal(key, (config.batch_size, config.latent_dim))
    if constrain is not None:  # e.g. a sharding constraint of the batch axis
        v = constrain(v)
    return gripper_sigmoid(Generator(config).apply(g_params, v))


def train_step(
    config: TrajGANConfig, state: TrainState, batch: jax.Array, key: jax.Array, constrain=None
) -> tuple[TrainState, dict]:
    """One discriminator and one generator update.

    Args:
      config: static configuration (bind with `functools.partial` / jit static).
      state: current `TrainState`.
      batch: `[batch_size, steps, 7]` real trajectories (metres, radians, [0, 1]).
      key: PRNG key.
      constrain: optional `fn(x) -> x` applied to the generated latents `[batch_size, 8]`
        (`cia_jax.parallel.data_parallel` passes a sharding constraint of the batch axis, so
        the fake batch is split over devices like the real one); `None` leaves them alone.

    Returns:
      `(state, metrics)` with the losses `d_loss`, `g_loss`, `dc_loss`, `r1`, `r1_c`, the mean
      real/fake logits `d_real`, `d_fake`.
    """
    disc, cdisc = Discriminator(config), ContactDiscriminator(config)
    opt_g, opt_d = _optimizers(config)
    kd, kg = jax.random.split(key)
    real = state.norm.normalize(batch)
    real_c = _contact_norm(state.norm, real)

    def d_loss_fn(d_params):
        fake = jax.lax.stop_gradient(_fake(config, state.g_params, kd, constrain))
        fake_c = _contact_norm(state.norm, fake)
        d_real_fn = lambda x: disc.apply(d_params["d"], x)
        dc_real_fn = lambda p: cdisc.apply(d_params["dc"], p)
        with_sum = lambda f: lambda x: (jnp.sum(f(x)), f(x))
        (_, logits_r), grad_r = jax.value_and_grad(with_sum(d_real_fn), has_aux=True)(real)
        (_, logits_cr), grad_c = jax.value_and_grad(with_sum(dc_real_fn), has_aux=True)(real_c)
        logits_f = disc.apply(d_params["d"], fake)
        logits_cf = cdisc.apply(d_params["dc"], fake_c)
        r1 = jnp.mean(jnp.sum(grad_r**2, axis=(1, 2)))
        r1_c = jnp.mean(jnp.sum(grad_c**2, axis=1))
        d_adv = jnp.mean(jax.nn.softplus(logits_f) + jax.nn.softplus(-logits_r))
        dc_adv = jnp.mean(jax.nn.softplus(logits_cf) + jax.nn.softplus(-logits_cr))
        loss = d_adv + dc_adv + 0.5 * (config.r1_gamma * r1 + config.r1_gamma_c * r1_c)
        aux = dict(
            d_loss=d_adv,
            dc_loss=dc_adv,
            r1=r1,
            r1_c=r1_c,
            d_real=jnp.mean(logits_r),
            d_fake=jnp.mean(logits_f),
        )
        return loss, aux

    (_, d_metrics), d_grads = jax.value_and_grad(d_loss_fn, has_aux=True)(state.d_params)
    d_updates, d_opt = opt_d.update(d_grads, state.d_opt, state.d_params)
    d_params = optax.apply_updates(state.d_params, d_updates)

    def g_loss_fn(g_params):
        fake = _fake(config, g_params, kg, constrain)
        adv = jnp.mean(jax.nn.softplus(-disc.apply(d_params["d"], fake)))
        fake_c = _contact_norm(state.norm, fake)
        adv_c = jnp.mean(jax.nn.softplus(-cdisc.apply(d_params["dc"], fake_c)))
        return adv + config.contact_weight * adv_c, (adv, adv_c)

    (_, (g_adv, g_adv_c)), g_grads = jax.value_and_grad(g_loss_fn, has_aux=True)(state.g_params)
    g_updates, g_opt = opt_g.update(g_grads, state.g_opt, state.g_params)
    g_params = optax.apply_updates(state.g_params, g_updates)
    g_ema = optax.incremental_update(g_params, state.g_ema, 1.0 - config.ema_decay)
    state = state.replace(
        step=state.step + 1,
        g_params=g_params,
        g_ema=g_ema,
        d_params=d_params,
        g_opt=g_opt,
        d_opt=d_opt,
    )
    return state, {**d_metrics, "g_loss": g_adv, "g_loss_c": g_adv_c}


def train_chunk(
    config: TrajGANConfig, state: TrainState, data: jax.Array, key: jax.Array
) -> tuple[TrainState, dict]:
    """`config.chunk` training steps in one `lax.scan`; batches drawn uniformly from `data [N, steps, 7]`.

    Returns:
      `(state, metrics)`, metrics averaged over the chunk.
    """

    def body(s, k):
        kb, ks = jax.random.split(k)
        idx = jax.random.randint(kb, (config.batch_size,), 0, data.shape[0])
        return train_step(config, s, data[idx], ks)

    state, metrics = jax.lax.scan(body, state, jax.random.split(key, config.chunk))
    return state, jax.tree.map(jnp.mean, metrics)


_train_chunk_compiled = jax.jit(train_chunk, static_argnums=0)


def _train_chunk_jit(
    config: TrajGANConfig, state: TrainState, data: jax.Array, key: jax.Array
) -> tuple[TrainState, dict]:
    """`train_chunk`, jitted with the config as its static key less the fields the chunk's
    program does not read (`num_steps`, `checkpoint_every`: the host loop's): a run resumed
    with another `num_steps`, or a second run of another length, reuses the compiled chunk
    (compiling it takes 10-15 s on 2 CPU cores)."""
    key_config = dataclasses.replace(config, num_steps=config.chunk, checkpoint_every=1)
    return _train_chunk_compiled(key_config, state, data, key)


def to_params(config: TrajGANConfig, state: TrainState) -> TrajGANParams:
    """The generator part of a training state (the exponential moving average of G's weights)."""
    return TrajGANParams(generator=state.g_ema, norm=state.norm, config=config)


def _manager(workdir: str | Path) -> ocp.CheckpointManager:
    path = Path(workdir).resolve() / "checkpoints"
    return ocp.CheckpointManager(path, options=ocp.CheckpointManagerOptions(max_to_keep=2))


def train(
    config: TrajGANConfig,
    data: jax.Array,
    key: jax.Array,
    workdir: str | Path | None = None,
    log: bool = True,
    on_chunk=None,
) -> TrajGANParams:
    """Trains TrajGAN on `data [N, steps, 7]` for `config.num_steps` steps.

    Args:
      config: `TrajGANConfig`.
      data: real trajectories (anchor frame, metres / radians / gripper in [0, 1]).
      key: PRNG key; split into an init key and a training key whose `fold_in(., chunk)` keys
        drive the chunks, so a resumed run draws the same batches as an uninterrupted one.
      workdir: if given, an orbax checkpoint of the `TrainState` is written every
        `config.checkpoint_every` chunks and at the end, and an existing one is resumed (only
        `num_steps` may differ from the config that wrote it; anything else is refused).
      log: progress lines (step, losses, ETA) on stderr, once per chunk.
      on_chunk: optional host callback `(step, metrics, state)` after each chunk, with the
        chunk's mean losses as floats and the `TrainState` (for example to write training
        curves); it runs in this host loop, never inside the compiled chunk.

    Returns:
      The trained `TrajGANParams`.
    """
    data = jnp.asarray(data, jnp.float32)
    _check_data(config, data)
    if config.num_steps % config.chunk:
        raise ValueError(
            f"TrajGANConfig: num_steps {config.num_steps} not a multiple of chunk {config.chunk}"
        )
    key_init, key_train = jax.random.split(key)
    state = init_state(config, data, key_init)
    manager = _manager(workdir) if workdir is not None else None
    if manager is not None:
        Path(workdir).mkdir(parents=True, exist_ok=True)
        cfg_path = Path(workdir) / "config.json"
        if manager.latest_step() is not None and cfg_path.is_file():
            old = config_from_dict(json.loads(cfg_path.read_text()))
            if dataclasses.replace(old, num_steps=0) != dataclasses.replace(config, num_steps=0):
                raise ValueError(f"{workdir}: holds checkpoints of a different TrajGANConfig")
        tmp = cfg_path.with_name("config.json.tmp")  # replaced whole: a kill never halves it
        tmp.write_text(json.dumps(config_to_dict(config)))
        tmp.replace(cfg_path)
        state, _ = checkpoint.restore_newest(manager, state, "[trajgan]")
    n_chunks = config.num_steps // config.chunk
    start = int(state.step) // config.chunk
    t0 = time.perf_counter()
    for i in range(start, n_chunks):
        state, metrics = _train_chunk_jit(config, state, data, jax.random.fold_in(key_train, i))
        done = i + 1
        if on_chunk is not None:
            on_chunk(
                done * config.chunk,
                {k: float(v) for k, v in jax.device_get(metrics).items()},
                state,
            )
        if log:
            m = jax.device_get(metrics)
            rate = (time.perf_counter() - t0) / (done - start)
            print(
                f"trajgan step {done * config.chunk}/{config.num_steps} "
                f"d {m['d_loss']:.3f} g {m['g_loss']:.3f} dc {m['dc_loss']:.3f} "
                f"gc {m['g_loss_c']:.3f} r1 {m['r1']:.3f} eta {rate * (n_chunks - done):.0f}s",
                file=sys.stderr,
                flush=True,
            )
        fault.point("gan_chunk")
        if manager is not None and (done % config.checkpoint_every == 0 or done == n_chunks):
            manager.save(done * config.chunk, args=ocp.args.StandardSave(state))
    if manager is not None:
        manager.wait_until_finished()
        manager.close()
    return to_params(config, state)


def config_to_dict(config: TrajGANConfig) -> dict:
    """JSON-able dict of a config (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(config).items()}


def config_from_dict(d: dict) -> TrajGANConfig:
    """Inverse of `config_to_dict`."""
    return TrajGANConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def save_params(path: str | Path, params: TrajGANParams) -> Path:
    """Writes `params` to the directory `path` (orbax weights + `config.json`); overwrites."""
    path = Path(path).resolve()
    path.mkdir(parents=True, exist_ok=True)
    tree = {"generator": params.generator, "mean": params.norm.mean, "std": params.norm.std}
    with ocp.StandardCheckpointer() as ckpt:
        ckpt.save(path / "weights", tree, force=True)
    (path / "config.json").write_text(json.dumps(config_to_dict(params.config)))
    return path


def load_params(path: str | Path) -> TrajGANParams:
    """Reads params written by `save_params`; a missing or foreign directory raises one-line errors."""
    path = Path(path).resolve()
    if not (path / "config.json").is_file() or not (path / "weights").is_dir():
        raise FileNotFoundError(f"{path}: not a TrajGAN params directory (config.json, weights/)")
    config = config_from_dict(json.loads((path / "config.json").read_text()))
    g = Generator(config).init(jax.random.key(0), jnp.zeros((config.latent_dim,)))
    target = {"generator": g, "mean": jnp.zeros(7), "std": jnp.zeros(7)}
    with ocp.StandardCheckpointer() as ckpt:
        tree = ckpt.restore(path / "weights", target)
    return TrajGANParams(
        generator=tree["generator"], norm=Normalizer(tree["mean"], tree["std"]), config=config
    )


def generate(params: TrajGANParams, v: jax.Array) -> jax.Array:
    """`[steps, 7]` trajectory `G(v)` for one latent `v [8]` (metres, radians, gripper in [0, 1]).

    Pure; jit and vmap safe (the config is static in the params pytree).
    """
    x = Generator(params.config).apply(params.generator, v)
    return gripper_sigmoid(params.norm.denormalize(x))
