"""GAN inversion for trajectory initialisation and success confidence (Sec. 3.4.1).

For a target `VE [3]` (the object / handle / board contact point in the anchor frame, metres)
`invert` finds a latent `v` whose trajectory `G(v)` closes the gripper at `VE`, by minimising
`L_inv(v) = |VE - C(G(v))|_2` (Eq. 3.4.3) with Adam (optax), and stops a target when
`L_inv <= eta` (0.02 m) or after `max_steps` (1000) gradient steps.

Restarts. Each target gets `restarts` starting latents: a bank of `bank_size` latents is drawn
from the prior N(0, I), their contact points are computed once (one batched forward pass),
and every target starts from the `restarts` bank latents whose contact points lie nearest to
it. A target is finished as soon as one restart reaches `eta`; the best restart (lowest
`L_inv`) is returned. A target whose nearest bank latent is already within `eta` needs no
gradient step (`steps = 0`).

Work pool. All `B * restarts` problems share one `lax.while_loop` over a fixed pool of `pool`
slots, each running one problem with its own Adam state. When a problem finishes (target
reached, `max_steps`, or a fall of less than `min_delta` = 1 mm in `patience` = 50 steps) its slot
is refilled from the queue (the restarts of one target next to each other, so that they run
side by side and a hard target costs one wave of `patience` steps, not `restarts` waves), and
queued restarts of a finished target are skipped. The compute is proportional to the
gradient steps actually needed, not to `B * restarts * max_steps`. Adam is elementwise, so a
per-slot state makes every problem an independent Adam run. The stall rule (`patience`) is an
addition to the paper's two stopping rules: it only ends runs that have stopped improving
(e.g. targets outside the reachable set), and `patience >= max_steps` disables it.

Staying in distribution. After every step the latent is projected onto the ball
`|v| <= max_norm` (default 4.48, the 99% radius of an 8-d standard Gaussian): the generator
is only trusted where it was trained, and a target that no latent in the ball reaches keeps a
large `L_inv`, a low confidence, and is rejected; without the projection the optimiser could
extrapolate the generator to trajectories unlike any demonstration. The projection leaves
`L_inv` itself unchanged (no prior term biases the contact point).

Confidence (Eq. confidence): `theta = 2 / (1 + exp(L_inv))`; a target is rejected when
`theta < 0.99`, i.e. `L_inv > ln(2 / 0.99 - 1) = 0.0201` m.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from cia_jax.trajgan.contact import contact_point
from cia_jax.trajgan.train import TrajGANParams, generate

MAX_NORM = 4.48  # sqrt of the 0.99 quantile of chi^2 with 8 degrees of freedom (20.09)


class InversionResult(NamedTuple):
    """Per-target inversion results.

    Attributes:
      v: `[B, 8]` best latent.
      loss: `[B]` its `L_inv = |VE - C(G(v))|_2`, metres.
      confidence: `[B]` `success_confidence(loss)`.
      steps: `[B]` gradient steps the best restart took (0: the bank start was within eta).
    """

    v: jax.Array
    loss: jax.Array
    confidence: jax.Array
    steps: jax.Array


def success_confidence(l_inv: jax.Array) -> jax.Array:
    """Success confidence `2 / (1 + exp(l_inv))` (Eq. confidence); 1 at `l_inv = 0`."""
    return 2.0 / (1.0 + jnp.exp(l_inv))


def accepted(confidence: jax.Array, threshold: float = 0.99) -> jax.Array:
    """True where a target is accepted (`confidence >= threshold`); rejected below it."""
    return confidence >= threshold


def inversion_loss(params: TrajGANParams, v: jax.Array, target: jax.Array) -> jax.Array:
    """`L_inv = |target - C(G(v))|_2` for one latent `v [8]` and target `[3]` (metres)."""
    d = target - contact_point(generate(params, v))
    return jnp.sqrt(jnp.sum(d * d) + 1e-12)


def _project(v: jax.Array, max_norm: jax.Array) -> jax.Array:
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v * jnp.minimum(1.0, max_norm / jnp.maximum(n, 1e-12))


class _Pool(NamedTuple):
    it: jax.Array
    next_q: jax.Array
    slot_p: jax.Array  # [W] problem id, P = empty
    v: jax.Array  # [W, 8]
    opt: optax.OptState  # per slot
    best: jax.Array  # [W]
    best_v: jax.Array  # [W, 8]
    ref: jax.Array  # [W] loss at the last improvement by more than min_delta
    since: jax.Array  # [W] steps since then
    t: jax.Array  # [W] gradient steps taken
    res_loss: jax.Array  # [P]
    res_v: jax.Array  # [P, 8]
    res_steps: jax.Array  # [P]
    tgt_done: jax.Array  # [B]


@functools.partial(jax.jit, static_argnames=("restarts", "bank_size", "pool"))
def _invert(
    params,
    targets,
    key,
    eta,
    max_steps,
    lr,
    max_norm,
    patience,
    min_delta,
    *,
    restarts,
    bank_size,
    pool,
):
    b = targets.shape[0]
    r = min(restarts, bank_size)
    p_count = b * r
    w = min(pool, p_count)
    latent = params.config.latent_dim
    opt = optax.adam(lr)

    # Bank of prior latents and their contact points; nearest `r` per target.
    bank = _project(jax.random.normal(key, (bank_size, latent)), max_norm)
    bank_c = jax.vmap(lambda v: contact_point(generate(params, v)))(bank)
    d = jnp.linalg.norm(targets[:, None, :] - bank_c[None, :, :], axis=-1)  # [B, K]
    neg, idx = jax.lax.top_k(-d, r)  # [B, r], nearest first
    start = bank[idx.T].reshape(p_count, latent)  # restart-major: p = j * B + i
    init_loss = (-neg).T.reshape(p_count)
    target_of = jnp.tile(jnp.arange(b), r)
    done0 = jnp.min(-neg, axis=1) <= eta
    pending = ~done0[target_of]
    order = jnp.arange(p_count) % b * r + jnp.arange(p_count) // b  # target-major position
    queue = jnp.argsort(jnp.where(pending, 0, 1) * p_count + order)
    q_len = jnp.sum(pending)

    target_ext = jnp.concatenate([target_of, jnp.array([b])])  # sentinel problem -> target b
    targets_ext = jnp.concatenate([targets, jnp.zeros((1, 3), targets.dtype)])
    start_ext = jnp.concatenate([start, jnp.zeros((1, latent), start.dtype)])
    loss_ext = jnp.concatenate([init_loss, jnp.array([jnp.inf])])
    grad_fn = jax.vmap(jax.value_and_grad(lambda v, tg: inversion_loss(params, v, tg)))
    where_slot = lambda m, new, old: jax.tree.map(
        lambda n, o: jnp.where(m.reshape(m.shape + (1,) * (n.ndim - 1)), n, o), new, old
    )

    def body(s: _Pool) -> _Pool:
        done_ext = jnp.concatenate([s.tgt_done, jnp.array([True])])
        # 1. refill empty slots from the queue, skipping restarts of finished targets
        empty = s.slot_p == p_count
        qpos = s.next_q + jnp.cumsum(empty) - 1
        new_p = jnp.where(empty & (qpos < q_len), queue[jnp.clip(qpos, 0, p_count - 1)], p_count)
        new_p = jnp.where(done_ext[target_ext[new_p]], p_count, new_p)
        fresh = empty & (new_p < p_count)
        next_q = jnp.minimum(s.next_q + jnp.sum(empty), q_len)
        slot_p = jnp.where(empty, new_p, s.slot_p)
        v0 = start_ext[new_p]
        v = jnp.where(fresh[:, None], v0, s.v)
        opt_state = where_slot(fresh, jax.vmap(opt.init)(v0), s.opt)
        best = jnp.where(fresh, loss_ext[new_p], s.best)
        best_v = jnp.where(fresh[:, None], v0, s.best_v)
        since = jnp.where(fresh, 0, s.since)
        ref = jnp.where(fresh, best, s.ref)
        t = jnp.where(fresh, 0, s.t)
        # 2. one Adam step on every occupied slot of an unfinished target
        tgt = target_ext[slot_p]
        active = (slot_p < p_count) & ~done_ext[tgt]
        loss, g = grad_fn(v, targets_ext[tgt])
        better = active & (loss < best)
        progress = active & (loss < ref - min_delta)
        since = jnp.where(progress, 0, since + 1)
        ref = jnp.where(progress, loss, ref)
        best_v = jnp.where(better[:, None], v, best_v)
        best = jnp.where(better, loss, best)
        tgt_done = s.tgt_done.at[tgt].max(active & (loss <= eta), mode="drop")
        updates, new_opt = jax.vmap(opt.update)(g, opt_state, v)
        step = active & (loss > eta)
        v = jnp.where(step[:, None], _project(v + updates, max_norm), v)
        opt_state = where_slot(step, new_opt, opt_state)
        t = t + step
        # 3. record, and free finished slots
        res_loss = s.res_loss.at[slot_p].set(best, mode="drop")
        res_v = s.res_v.at[slot_p].set(best_v, mode="drop")
        res_steps = s.res_steps.at[slot_p].set(t, mode="drop")
        done_ext = jnp.concatenate([tgt_done, jnp.array([True])])
        finished = done_ext[tgt] | (t >= max_steps) | (since >= patience)
        slot_p = jnp.where(finished, p_count, slot_p)
        return _Pool(
            s.it + 1,
            next_q,
            slot_p,
            v,
            opt_state,
            best,
            best_v,
            ref,
            since,
            t,
            res_loss,
            res_v,
            res_steps,
            tgt_done,
        )

    def cond(s: _Pool) -> jax.Array:
        busy = jnp.any(s.slot_p < p_count) | (s.next_q < q_len)
        return busy & (s.it < max_steps * (p_count // w + 1) + p_count + 1)

    zeros_w = jnp.zeros((w,), jnp.int32)
    init = _Pool(
        it=jnp.zeros((), jnp.int32),
        next_q=jnp.zeros((), jnp.int32),
        slot_p=jnp.full((w,), p_count),
        v=jnp.zeros((w, latent)),
        opt=jax.vmap(opt.init)(jnp.zeros((w, latent))),
        best=jnp.full((w,), jnp.inf),
        best_v=jnp.zeros((w, latent)),
        ref=jnp.full((w,), jnp.inf),
        since=zeros_w,
        t=zeros_w,
        res_loss=init_loss,
        res_v=start,
        res_steps=jnp.zeros((p_count,), jnp.int32),
        tgt_done=done0,
    )
    s = jax.lax.while_loop(cond, body, init)
    res_loss = s.res_loss.reshape(r, b)
    j = jnp.argmin(res_loss, axis=0)
    pick = lambda x: jnp.take_along_axis(
        x.reshape((r, b) + x.shape[1:]), j.reshape((1, b) + (1,) * (x.ndim - 1)), 0
    )[0]  # noqa: E501
    loss = pick(s.res_loss)
    return InversionResult(pick(s.res_v), loss, success_confidence(loss), pick(s.res_steps))


def invert(
    params: TrajGANParams,
    targets: jax.Array,
    key: jax.Array,
    restarts: int = 8,
    eta: float = 0.02,
    max_steps: int = 1000,
    *,
    lr: float = 0.05,
    max_norm: float = MAX_NORM,
    bank_size: int = 4096,
    pool: int = 256,
    patience: int = 50,
    min_delta: float = 1e-3,
) -> InversionResult:
    """Inverts TrajGAN for a batch of contact targets (Sec. 3.4.1); see the module docstring.

    Args:
      params: trained `TrajGANParams`.
      targets: `[B, 3]` environment variables VE (anchor frame, metres).
      key: PRNG key (draws the bank of starting latents).
      restarts: starting latents per target (static).
      eta: success distance, metres; a target stops once `L_inv <= eta`.
      max_steps: gradient steps per restart at most.
      lr: Adam learning rate (latent units).
      max_norm: radius of the latent ball the iterates are projected onto.
      bank_size: prior latents screened for starting points (static).
      pool: concurrent optimisation slots (static; compute per iteration).
      patience: a restart stops after `patience` steps in which its loss did not fall by more
        than `min_delta` (metres) below its value at the last such improvement.

    Returns:
      `InversionResult` with `v [B, 8]`, `loss [B]`, `confidence [B]`, `steps [B]`.
    """
    targets = jnp.asarray(targets, jnp.float32)
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"invert: targets shape {list(targets.shape)}, expected [B,3]")
    f = lambda x, dt=jnp.float32: jnp.asarray(x, dt)
    return _invert(
        params,
        targets,
        key,
        f(eta),
        f(max_steps, jnp.int32),
        f(lr),
        f(max_norm),
        f(patience, jnp.int32),
        f(min_delta),
        restarts=restarts,
        bank_size=bank_size,
        pool=pool,
    )
