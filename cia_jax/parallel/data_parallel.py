"""Data-parallel training steps of the IAAformer and of TrajGAN over a one-axis mesh.

Parameters and optimiser states are replicated; the batch is split over the data axis; the
gradients are averaged over devices before the (replicated, identical) optimiser update, so
a step equals the single-device step up to floating-point summation order.

- IAAformer (`make_align_step`, `make_align_epoch_fn`): the `cfg.pairs` pairs of a step
  (`cia_jax.align.train.sample_pairs`, drawn from the replicated key exactly as one device
  draws them) are split over devices; inside `shard_map` each device evaluates
  `cia_jax.align.train.batch_loss` and its gradient on its `pairs / n` pairs and
  `lax.pmean` all-reduces loss, metrics and gradients (equal shares, so the mean of the
  device means is the mean over all pairs); `apply_gradients` then takes the AdamW step.
  The training videos (`[V, T, ...]`, small) are replicated: a pair reads three of them.
- TrajGAN (`make_trajgan_step`, `make_trajgan_chunk_fn`): `jax.jit` with shardings, no
  `shard_map`. The discriminator's minibatch-stddev feature is a statistic over the whole
  batch, so a per-device `shard_map` would change the model; with the real batch and the
  generated latents constrained to the data axis (the `constrain` hook of
  `cia_jax.trajgan.train.train_step`), XLA's partitioner splits every per-example op over
  devices and inserts the all-reduces for the batch statistics and for the gradients, and
  the step keeps the single-device semantics.

Both reuse the single-device code (`cia_jax.align.train`, `cia_jax.trajgan.train`); the
refactor there only split `align.train.train_step` into `sample_pairs`, `batch_loss` and
`apply_gradients` and added the `constrain` argument to `trajgan.train.train_step`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optax
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from cia_jax.align import train as align_train
from cia_jax.parallel.mesh import batch_sharding, check_divisible, mesh_axis, replicated
from cia_jax.trajgan.model import TrajGANConfig
from cia_jax.trajgan.train import train_step as gan_train_step


def _align_step_impl(cfg: align_train.TrainConfig, mesh: Mesh, state, data, key):
    axis = mesh_axis(mesh)
    idx, keys = align_train.sample_pairs(key, data.mask.shape[0], cfg)

    def local(params, data, idx, keys):
        # Differentiate w.r.t. a per-device ("varying") copy of the replicated parameters:
        # the gradient of an unvarying shard_map input would come back already psum-ed over
        # devices (the transpose of the implicit pvary), i.e. n times the mean.
        params = jax.lax.pcast(params, axis, to="varying")
        (loss, parts), grads = jax.value_and_grad(align_train.batch_loss, has_aux=True)(
            params, data, idx, keys, cfg
        )
        return jax.lax.pmean((loss, parts, grads), axis)

    loss, parts, grads = jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(P(), P(), P(axis), P(axis)),
        out_specs=(P(), P(), P()),
    )(state.params, data, idx, keys)
    out = {**parts, "loss": loss, "grad_norm": optax.global_norm(grads)}
    return align_train.apply_gradients(state, grads, cfg), out


@functools.cache
def make_align_step(cfg: align_train.TrainConfig, mesh: Mesh):
    """Jitted data-parallel `(state, data, key) -> (state, metrics)` of the IAAformer.

    The same contract as `cia_jax.align.train.train_step(state, data, key, cfg)`: `data` is
    the padded training set `[V, T, ...]`, `cfg.pairs` pairs are drawn from `key`; they are
    split over the `mesh.size` devices. State, data and metrics are replicated.

    Raises:
      ValueError: `cfg.pairs` is not divisible by the number of devices.
    """
    check_divisible(cfg.pairs, mesh, "make_align_step cfg.pairs")
    rep = replicated(mesh)
    return jax.jit(
        functools.partial(_align_step_impl, cfg, mesh),
        in_shardings=(rep, rep, rep),
        out_shardings=(rep, rep),
    )


@functools.cache
def make_align_epoch_fn(cfg: align_train.TrainConfig, mesh: Mesh):
    """Data-parallel `make_epoch_fn`: one epoch of `cfg.steps_per_epoch` steps in `lax.scan`.

    `(state, data, key) -> (state, mean metrics)`, keys split as in
    `cia_jax.align.train.make_epoch_fn`, so it trains the same parameters (within float
    tolerance) as the single-device epoch. The input state is donated.
    """
    check_divisible(cfg.pairs, mesh, "make_align_epoch_fn cfg.pairs")
    rep = replicated(mesh)

    def epoch(state, data, key):
        keys = jax.random.split(key, cfg.steps_per_epoch)
        step = lambda s, k: _align_step_impl(cfg, mesh, s, data, k)
        state, ms = jax.lax.scan(step, state, keys)
        return state, jax.tree.map(jnp.mean, ms)

    return jax.jit(epoch, in_shardings=(rep, rep, rep), out_shardings=(rep, rep), donate_argnums=0)


def _constrain(mesh: Mesh):
    sharding = batch_sharding(mesh)
    return lambda x: jax.lax.with_sharding_constraint(x, sharding)


@functools.cache
def make_trajgan_step(config: TrajGANConfig, mesh: Mesh):
    """Jitted data-parallel `(state, batch, key) -> (state, metrics)` of TrajGAN.

    The contract of `cia_jax.trajgan.train.train_step(config, state, batch, key)`: `batch` is
    `[batch_size, steps, 7]`, split over the devices (pass it replicated or already sharded);
    the `batch_size` generated latents are split likewise. State and metrics replicated.

    Raises:
      ValueError: `config.batch_size` is not divisible by the number of devices.
    """
    check_divisible(config.batch_size, mesh, "make_trajgan_step batch_size")
    rep = replicated(mesh)
    step = functools.partial(gan_train_step, config, constrain=_constrain(mesh))
    return jax.jit(
        lambda s, b, k: step(s, b, k),
        in_shardings=(rep, batch_sharding(mesh), rep),
        out_shardings=(rep, rep),
    )


@functools.cache
def make_trajgan_chunk_fn(config: TrajGANConfig, mesh: Mesh):
    """Data-parallel `cia_jax.trajgan.train.train_chunk`: `(state, data, key) -> (state,
    mean metrics)`, `config.chunk` steps in `lax.scan` with batches drawn from the replicated
    data set `[N, steps, 7]` exactly as `train_chunk` draws them, then split over devices.
    """
    check_divisible(config.batch_size, mesh, "make_trajgan_chunk_fn batch_size")
    rep = replicated(mesh)
    constrain = _constrain(mesh)

    def chunk(state, data, key):
        def body(s, k):  # the body of `train_chunk`, with the batch constrained
            kb, ks = jax.random.split(k)
            idx = jax.random.randint(kb, (config.batch_size,), 0, data.shape[0])
            return gan_train_step(config, s, constrain(data[idx]), ks, constrain)

        state, metrics = jax.lax.scan(body, state, jax.random.split(key, config.chunk))
        return state, jax.tree.map(jnp.mean, metrics)

    return jax.jit(chunk, in_shardings=(rep, rep, rep), out_shardings=(rep, rep))
