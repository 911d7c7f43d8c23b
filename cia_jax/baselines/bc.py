"""Behaviour cloning baseline (Sec. 4.2, "BC"): three fully connected layers from the object's
contact point and the end-effector position to the 7-d action, trained on the action priors.

Data: the human action priors resampled to `steps` rows (`cia_jax.trajgan.data.
trajectories_from_priors`, robot origin = pelvis anchor, Sec. 3.1). The contact point of each
demonstration is where its gripper (contact) channel closes (`cia_jax.trajgan.contact.
contact_point`), the same quantity GAN inversion matches to the scene's target, so at test time
the scene's `contact_tcp(task, layout)` is fed in. Each row gives one `(obs, action)` pair
(`cia_jax.baselines.policy.transitions`, features "bc"); the regression is the mean squared
error on z-scored inputs and outputs, Adam, minibatches drawn on device inside one `lax.scan`.

The policy is rolled out autoregressively from the medoid start row of the demonstrations
(`policy.medoid_start`, `BCParams.start`) to a `[steps, 7]` trajectory (`rollout`); actions
are position and rotation increments (`cia_jax.baselines.policy`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import optax
from flax import struct

from cia_jax.baselines import policy as pol
from cia_jax.trajgan.contact import contact_point


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """BC hyperparameters. `hidden` + the 7-d output are the three fully connected layers."""

    hidden: tuple[int, ...] = (128, 128)
    activation: str = "relu"  # "identity" makes the network linear (used by the unit test)
    lr: float = 1e-3
    steps: int = 3000
    batch: int = 256
    out_dim: int = pol.ACT_DIM


@struct.dataclass
class BCParams:
    """A fitted regressor: network weights, z-score statistics, and the rollout start pose."""

    net: dict
    x_mean: jax.Array
    x_std: jax.Array
    y_mean: jax.Array
    y_std: jax.Array
    start: jax.Array  # [7] commanded start pose (medoid start row of the demonstrations)
    config: BCConfig = struct.field(pytree_node=False)


def _net(config: BCConfig) -> pol.MLP:
    return pol.MLP((*config.hidden, config.out_dim), config.activation)


def predict(params: BCParams, x: jax.Array) -> jax.Array:
    """Actions `[..., out]` (physical units) for inputs `x [..., in]`."""
    xn = (x - params.x_mean) / params.x_std
    return _net(params.config).apply(params.net, xn) * params.y_std + params.y_mean


@functools.partial(jax.jit, static_argnames=("config",))
def fit(config: BCConfig, x: jax.Array, y: jax.Array, key: jax.Array, start=None) -> BCParams:
    """Least-squares regression of `y [N, out]` on `x [N, in]` by Adam on minibatches.

    Returns:
      `BCParams` (`start` defaults to zeros when not given).
    """
    x_mean, x_std = x.mean(0), jnp.maximum(x.std(0), 1e-6)
    y_mean, y_std = y.mean(0), jnp.maximum(y.std(0), 1e-6)
    xn, yn = (x - x_mean) / x_std, (y - y_mean) / y_std
    k_init, k_batch = jax.random.split(key)
    net = _net(config)
    w = net.init(k_init, xn[:1])
    opt = optax.adam(config.lr)

    def loss(w, idx):
        return jnp.mean((net.apply(w, xn[idx]) - yn[idx]) ** 2)

    def step(carry, k):
        w, s = carry
        idx = jax.random.randint(k, (min(config.batch, x.shape[0]),), 0, x.shape[0])
        val, g = jax.value_and_grad(loss)(w, idx)
        upd, s = opt.update(g, s, w)
        return (optax.apply_updates(w, upd), s), val

    (w, _), _ = jax.lax.scan(step, (w, opt.init(w)), jax.random.split(k_batch, config.steps))
    start = jnp.zeros(pol.ACT_DIM) if start is None else start
    return BCParams(w, x_mean, x_std, y_mean, y_std, start, config)


def dataset(trajs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`(obs [N*(T-1), 6], act [N*(T-1), 7])` of demonstrations `trajs [N, T, 7]`."""
    contacts = jax.vmap(contact_point)(trajs)
    obs, act, _ = jax.vmap(lambda tr, c: pol.transitions("bc", tr, c))(trajs, contacts)
    return obs.reshape(-1, obs.shape[-1]), act.reshape(-1, act.shape[-1])


def train(config: BCConfig, trajs: jax.Array, key: jax.Array) -> BCParams:
    """BC on demonstrations `trajs [N, T, 7]` (e.g. `trajectories_from_priors(priors, T)`)."""
    x, y = dataset(jnp.asarray(trajs, jnp.float32))
    return fit(config, x, y, key, start=pol.medoid_start(trajs))


@functools.partial(jax.jit, static_argnames=("steps",))
def rollout(params: BCParams, contact: jax.Array, steps: int) -> jax.Array:
    """`[steps, 7]` trajectory for a scene whose contact point is `contact [3]` (anchor frame)."""
    return pol.rollout(lambda o: predict(params, o), "bc", contact, params.start, steps)


def train_from_priors(config: BCConfig, priors: Sequence, steps: int, key: jax.Array) -> BCParams:
    """BC on the action priors of human videos (`Priors`, unpadded) resampled to `steps` rows."""
    from cia_jax.trajgan.data import trajectories_from_priors

    return train(config, trajectories_from_priors(list(priors), steps), key)


__all__ = [
    "BCConfig",
    "BCParams",
    "fit",
    "predict",
    "dataset",
    "train",
    "rollout",
    "train_from_priors",
]
