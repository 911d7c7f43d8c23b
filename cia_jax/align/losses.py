"""The three self-supervised alignment losses of IAAformer (Sec. 3.2.2) and their weighted sum
(about 430 lines because each loss's reference form and the fused total that shares their
products stay side by side, where the oracle tests hold one against the other).

Every function takes ONE pair of embedding sequences, `z_i: [M, D]` and `z_j: [N, D]`, and
returns a scalar; batch with `jax.vmap`. Padded frames are described by boolean masks
`mask_i: [M]`, `mask_j: [N]` (True = real frame). A masked frame contributes no term and never
appears in a softmax or a denominator, so that the result on a padded pair equals the result
on the truncated pair. Semantics (docs/design.md, "Alignment losses"):

- `sim(u, v)` is cosine similarity; `alpha[m] = softmax_n(sim(z_i[m], z_j[n]) / t)` (Eq. 3.7).
- TCC (Eq. 3.6, 3.7, loss1): soft nearest neighbour `z_hat[m] = sum_n alpha[m, n] z_j[n]`,
  logits `sim(z_hat[m], z_i[k]) / t` over `k`, cross-entropy against `k = m`, mean over `m`.
- HIC (Eq. loss2): positive `z_j[n*]`, `n* = argmax_n sim(z_i[m], z_j[n])` (no gradient through
  the index); denominator over all frames of `z_i` except `m`, of `z_j` except `n*`, and all
  frames of the action- and object-augmented sequences of video i; the positive is not in
  the denominator. Mean over `m`.
- Monotonic (Eq. index, loss3): `MI[m] = sum_k k alpha[m, k]`,
  `L = relu(mean_{m >= 2} (MI[m-1] - MI[m]))`.

All logits are handled in log-space (log-sum-exp); vectors are normalised with an epsilon so
that all-zero embeddings give finite values and gradients.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

EPS = 1e-12  # added to squared norms before the reciprocal square root
_NEG = -1e9  # logit for excluded entries: finite, so fully masked rows never give NaN


class PairSims(NamedTuple):
    """Quantities shared by the three losses of one pair (computed once by `pair_sims`).

    Attributes:
      s_ii: `[M, M]` cosine similarities of `z_i` with itself.
      s_ij: `[M, N]` cosine similarities of `z_i` with `z_j`.
      s_ia: `[M, Ma]` with the action-augmented sequence (`Ma = 0` when absent).
      s_io: `[M, Mo]` with the object-augmented sequence (`Mo = 0` when absent).
      log_alpha: `[M, N]` log of the soft matching `alpha` (Eq. 3.7), masked over `n`.
      zi_n: `[M, D]` normalised `z_i`.
      soft_nn: `[M, D]` `alpha @ z_j`: the (unnormalised) soft nearest neighbour `z_hat`
        (Eq. 3.6).
      match_index: `[M]` the matching index `MI[m] = sum_k k alpha[m, k]` (Eq. index), a fused
        reduction rather than an extra product column (a `D + 1`-wide product is a misaligned
        GEMM on GPUs).
      s_all: `[M, M + N + Ma + Mo]` the single similarity product the blocks are views of.
    """

    s_ii: jax.Array
    s_ij: jax.Array
    s_ia: jax.Array
    s_io: jax.Array
    log_alpha: jax.Array
    zi_n: jax.Array
    soft_nn: jax.Array
    match_index: jax.Array
    s_all: jax.Array


def normalize(z: jax.Array) -> jax.Array:
    """`[..., D]` -> unit vectors along the last axis; zero vectors stay (finite) zero."""
    return z * jax.lax.rsqrt(jnp.sum(z * z, axis=-1, keepdims=True) + EPS)


def _ones(n: int) -> jax.Array:
    return jnp.ones((n,), bool)


def _masks(z_i, z_j, mask_i, mask_j):
    mask_i = _ones(z_i.shape[0]) if mask_i is None else mask_i.astype(bool)
    mask_j = _ones(z_j.shape[0]) if mask_j is None else mask_j.astype(bool)
    return mask_i, mask_j


def pair_sims(
    z_i: jax.Array,
    z_j: jax.Array,
    temperature: float | jax.Array = 0.1,
    mask_j: jax.Array | None = None,
    z_action_aug: jax.Array | None = None,
    z_object_aug: jax.Array | None = None,
) -> PairSims:
    """Normalises once and computes every similarity block with one matrix product.

    Args:
      z_i: `[M, D]` embeddings of video i.
      z_j: `[N, D]` embeddings of video j.
      temperature: softmax temperature `lambda_temp`.
      mask_j: `[N]` bool, real frames of video j.
      z_action_aug: optional `[Ma, D]` action-augmented embeddings of video i.
      z_object_aug: optional `[Mo, D]` object-augmented embeddings of video i.
    """
    m, d = z_i.shape
    n = z_j.shape[0]
    empty = jnp.zeros((0, d), z_i.dtype)
    za = empty if z_action_aug is None else z_action_aug
    zo = empty if z_object_aug is None else z_object_aug
    zi_n = normalize(z_i)
    keys = normalize(jnp.concatenate([z_i, z_j, za, zo], axis=0))
    s = zi_n @ keys.T  # [M, M + N + Ma + Mo]
    s_ii, s_ij = s[:, :m], s[:, m : m + n]
    s_ia, s_io = s[:, m + n : m + n + za.shape[0]], s[:, m + n + za.shape[0] :]
    mask_j = _ones(n) if mask_j is None else mask_j.astype(bool)
    logits = jnp.where(mask_j[None, :], s_ij / temperature, _NEG)
    log_alpha = jax.nn.log_softmax(logits, axis=-1)
    # Frame index k counts real frames from 1 (so holes in the mask equal truncation).
    k = jnp.cumsum(mask_j.astype(z_j.dtype))
    alpha = jnp.exp(log_alpha)  # 0 on padded frames
    soft_nn = alpha @ z_j
    match_index = jnp.sum(alpha * k[None, :], axis=-1)
    return PairSims(s_ii, s_ij, s_ia, s_io, log_alpha, zi_n, soft_nn, match_index, s)


def _masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    w = mask.astype(x.dtype)
    return jnp.sum(x * w) / jnp.maximum(jnp.sum(w), 1.0)


def tcc_from_sims(ps: PairSims, temperature, mask_i: jax.Array) -> jax.Array:
    """TCC from precomputed `pair_sims` (see `tcc_loss`)."""
    z_hat = normalize(ps.soft_nn)  # [M, D], Eq. 3.6
    logits = jnp.where(mask_i[None, :], (z_hat @ ps.zi_n.T) / temperature, _NEG)  # [M, M]
    ce = -jnp.diagonal(jax.nn.log_softmax(logits, axis=-1))
    return _masked_mean(ce, mask_i)


def hic_from_sims(ps: PairSims, temperature, mask_i, mask_j, mask_a, mask_o) -> jax.Array:
    """HIC from precomputed `pair_sims`; `mask_a: [Ma]`, `mask_o: [Mo]` mask the augmented
    negatives (zero-length masks: no hindsight negatives)."""
    m, n = ps.s_ij.shape
    logits_ij = jnp.where(mask_j[None, :], ps.s_ij / temperature, _NEG)
    n_star = jax.lax.stop_gradient(jnp.argmax(logits_ij, axis=-1))  # [M]
    pos = jnp.take_along_axis(logits_ij, n_star[:, None], axis=-1)[:, 0]
    # One mask over the whole similarity product (its column blocks are i, j, action-aug,
    # object-aug): no per-block copies are concatenated back together.
    ma, mo = mask_a.shape[0], mask_o.shape[0]
    not_self = ~jnp.eye(m, dtype=bool) & mask_i[None, :]
    not_pos = (jnp.arange(n)[None, :] != n_star[:, None]) & mask_j[None, :]
    keep = jnp.concatenate(
        [
            not_self,
            not_pos,
            jnp.broadcast_to(mask_a[None, :], (m, ma)),
            jnp.broadcast_to(mask_o[None, :], (m, mo)),
        ],
        axis=-1,
    )
    s_all = ps.s_all[:, : m + n + ma + mo]
    neg = jnp.where(keep, s_all / temperature, _NEG)
    loss = jax.nn.logsumexp(neg, axis=-1) - pos
    return _masked_mean(loss, mask_i)


def monotonic_from_sims(ps: PairSims, mask_i: jax.Array) -> jax.Array:
    """Monotonic loss from precomputed `pair_sims` (see `monotonic_loss`)."""
    mi = ps.match_index  # [M], Eq. index
    # sum_{m>=2} (MI[m-1] - MI[m]) over the real frames telescopes to MI[first] - MI[last].
    idx = jnp.arange(mask_i.shape[0])
    first = jnp.argmax(mask_i)
    last = jnp.max(jnp.where(mask_i, idx, 0))
    count = jnp.sum(mask_i.astype(mi.dtype))
    return jax.nn.relu((mi[first] - mi[last]) / jnp.maximum(count - 1.0, 1.0))


def tcc_loss(
    z_i: jax.Array,
    z_j: jax.Array,
    temperature: float | jax.Array = 0.1,
    mask_i: jax.Array | None = None,
    mask_j: jax.Array | None = None,
) -> jax.Array:
    """Temporal cycle-consistency loss (Eq. 3.6, 3.7, loss1) of `z_i: [M, D]` against `z_j: [N, D]`.

    Returns:
      Scalar: mean over real frames `m` of `-log softmax_k(sim(z_hat[m], z_i[k]) / t)[m]`.
    """
    mask_i, mask_j = _masks(z_i, z_j, mask_i, mask_j)
    ps = pair_sims(z_i, z_j, temperature, mask_j)
    return tcc_from_sims(ps, temperature, mask_i)


def hic_loss(
    z_i: jax.Array,
    z_j: jax.Array,
    z_action_aug: jax.Array,
    z_object_aug: jax.Array,
    temperature: float | jax.Array = 0.1,
    mask_i: jax.Array | None = None,
    mask_j: jax.Array | None = None,
) -> jax.Array:
    """Hindsight interaction contrastive loss (Eq. loss2).

    Args:
      z_i: `[M, D]` embeddings of video i.
      z_j: `[N, D]` embeddings of video j.
      z_action_aug: `[M, D]` embeddings of video i after action augmentation.
      z_object_aug: `[M, D]` embeddings of video i after object augmentation.
      temperature: `lambda_temp`.
      mask_i: `[M]` real frames of video i; also masks both augmented sequences (they are
        frame-aligned copies of video i).
      mask_j: `[N]` real frames of video j.

    Returns:
      Scalar; it can be negative, since the positive is not in the denominator (as in the paper).
    """
    mask_i, mask_j = _masks(z_i, z_j, mask_i, mask_j)
    ps = pair_sims(z_i, z_j, temperature, mask_j, z_action_aug, z_object_aug)
    return hic_from_sims(ps, temperature, mask_i, mask_j, mask_i, mask_i)


def monotonic_loss(
    z_i: jax.Array,
    z_j: jax.Array,
    temperature: float | jax.Array = 0.1,
    mask_i: jax.Array | None = None,
    mask_j: jax.Array | None = None,
) -> jax.Array:
    """Temporal monotonic loss (Eq. index, loss3): relu of the mean decrease of the soft index.

    The matching index `MI[m] = sum_k k alpha[m, k]` counts frames from 1; the loss is
    `relu(1/(M-1) sum_{m=2}^{M} (MI[m-1] - MI[m]))` over the real frames of video i.
    """
    mask_i, mask_j = _masks(z_i, z_j, mask_i, mask_j)
    ps = pair_sims(z_i, z_j, temperature, mask_j)
    return monotonic_from_sims(ps, mask_i)


# `impl="auto"` per backend, by measurement (`python -m benchmarks.losses --short --rounds 9`,
# total_loss forward+backward, B = 64 pairs on the CPU, 4096 on a GPU, M = N = 64, D = 128;
# medians of one interleaved run, `benchmarks/README.md`). A backend not listed, or one whose
# entry is unmeasured, gets "autodiff", the reference path.
AUTO_IMPL = {
    # backend: (impl, the measurement behind the choice)
    "cpu": (
        "fused",
        "AMD EPYC, AVX2, two quiet cores, 2026-12-17 05:31 UTC, B = 64, "
        "M = N = 64, fwd+bwd: fused 31.1 ms, autodiff 36.0 ms (1.16x; M = 32: 1.15x, "
        "M = 128: 0.94x, B = 1: 1.16x); one core under load: 78.4 vs 85.1 ms (1.08x)",
    ),
    "gpu": (
        "autodiff",
        "unmeasured for the current fused kernel: the last GPU measurement "
        "(H100, 2026-12-13, autodiff of the previous kernel) predates it",
    ),
}


def auto_impl(backend: str | None = None) -> str:
    """The `total_loss` implementation `impl="auto"` selects on `backend` (default: JAX's)."""
    return AUTO_IMPL.get(backend or jax.default_backend(), ("autodiff", ""))[0]


def total_loss(
    z_i: jax.Array,
    z_j: jax.Array,
    z_action_aug: jax.Array,
    z_object_aug: jax.Array,
    temperature: float | jax.Array = 0.1,
    weights: tuple[float, float, float] = (0.3, 0.6, 0.01),
    mask_i: jax.Array | None = None,
    mask_j: jax.Array | None = None,
    impl: str = "auto",
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Eq. total-loss: `g_tcc L_tcc + g_hic L_hic + g_mon L_mon`, sharing one similarity pass.

    The embeddings are normalised once and all similarity blocks come from a single matrix
    product (`pair_sims`); `alpha` is computed once and gives both the soft nearest neighbours
    of TCC (`alpha @ z_j`) and the matching index of the monotonic loss (a fused reduction), so
    the forward pass takes three matrix products.

    Args:
      z_i, z_j, z_action_aug, z_object_aug, temperature, mask_i, mask_j: as in `hic_loss`
        (`z_action_aug` and `z_object_aug` are `[M, D]`, masked by `mask_i`).
      weights: `(gamma_tcc, gamma_hic, gamma_mon)`; the paper's 0.3 / 0.6 / 0.01.
      impl: how the gradient is computed; the values are the same. `"autodiff"`: JAX's
        reverse mode through the forward pass (`pair_sims` and the `*_from_sims` functions;
        also supports forward mode: `jvp`, `jacfwd`, Hessians). `"fused"`: one forward that
        saves its softmaxes and a hand-derived backward (`jax.custom_vjp`), with the cycle
        of TCC taken back through the similarity matrix and the normalisation folded into
        the similarity product (nine products per pair, listed above `_fused_fwd`); reverse
        mode only. `"auto"`: the one measured faster on the default backend, from the table
        `AUTO_IMPL` (`auto_impl`).

    Returns:
      `(loss, {"tcc": ..., "hic": ..., "mon": ..., "total": ...})`, all scalars.
    """
    mask_i, mask_j = _masks(z_i, z_j, mask_i, mask_j)
    if impl == "auto":
        impl = auto_impl()
    if impl == "fused":
        if z_action_aug.shape[0] != z_i.shape[0] or z_object_aug.shape[0] != z_i.shape[0]:
            raise ValueError(
                "total_loss: z_action_aug and z_object_aug must have z_i's length "
                f"{z_i.shape[0]}, got {z_action_aug.shape[0]} and {z_object_aug.shape[0]}"
            )
        t = jnp.asarray(temperature, z_i.dtype)
        tcc, hic, mon = _fused_parts(z_i, z_j, z_action_aug, z_object_aug, mask_i, mask_j, t)
        parts = {"tcc": tcc, "hic": hic, "mon": mon}
    elif impl == "autodiff":
        ps = pair_sims(z_i, z_j, temperature, mask_j, z_action_aug, z_object_aug)
        parts = {
            "tcc": tcc_from_sims(ps, temperature, mask_i),
            "hic": hic_from_sims(ps, temperature, mask_i, mask_j, mask_i, mask_i),
            "mon": monotonic_from_sims(ps, mask_i),
        }
    else:
        raise ValueError(f"total_loss: impl must be 'auto', 'autodiff' or 'fused', got {impl!r}")
    g_tcc, g_hic, g_mon = weights
    loss = g_tcc * parts["tcc"] + g_hic * parts["hic"] + g_mon * parts["mon"]
    return loss, {**parts, "total": loss}


# --- the fused kernel: forward with saved softmaxes, hand-derived backward -------------------
#
# Per pair (K = M + N + Ma + Mo keys, zall = [z_i; z_j; z_a; z_o], r = rsqrt(|zall|^2 + eps)),
# the products are, forward:
#   s = (z_i @ zall^T) r_i r^T  [M, D] x [D, K]   every similarity block (TCC, HIC, monotonic)
#   u = alpha @ z_j             [M, N] x [N, D]   soft nearest neighbours (only for |u|)
#   w = (alpha |z_j|) @ s_ij^T  [M, N] x [N, M]   the cycle back, through the similarities
# and backward:
#   d_a  = d_w @ s_ij           [M, M] x [M, N]
#   d_s_ij += d_w^T @ a         [M, M] x [M, N]
#   v    = u @ z_j^T            [M, D] x [D, N]   (through |u|)
#   d_zj += alpha^T @ d_u       [N, M] x [M, D]   (through |u|)
#   d z_i = d_raw @ zall        [M, K] x [K, D]   (z_i as the query)
#   d zall += d_raw^T @ z_i     [K, M] x [M, D]   (every row as a key, z_i's own included)
# The cycle back `z_hat @ n_i^T` needs no D-wide product: `z_j = n_j |z_j|`, so
# `u @ n_i^T = (alpha * |z_j|) @ (n_j @ n_i^T) = (alpha * |z_j|) @ s_ij^T`, an `N`-deep product
# of matrices the similarity pass already holds, and its backward stays in `[M, N]` space.
# The unit vectors are never formed: the product takes the raw embeddings and its `[M, K]`
# result is scaled by `r_i r^T`; the norms' backward is a `[K]` coefficient per row of zall.
# Flop counts of this and the earlier variants: `benchmarks/README.md`, `benchmarks.gemm`.


def _fused_fwd(z_i, z_j, z_a, z_o, mask_i, mask_j, t):
    """The three losses of one pair and the residuals of `_fused_bwd` (same values as
    `pair_sims` and the `*_from_sims` functions)."""
    m, n = z_i.shape[0], z_j.shape[0]
    zall = jnp.concatenate([z_i, z_j, z_a, z_o], axis=0)  # keys: i, j, action-aug, object-aug
    r = jax.lax.rsqrt(jnp.sum(zall * zall, axis=-1) + EPS)  # [K]
    # The product of the raw embeddings, scaled afterwards: the unit keys are never formed.
    s = (z_i @ zall.T) * (r[:m, None] * r[None, :])  # [M, K] cosine similarities
    s_ij = s[:, m : m + n]
    l_ij = jnp.where(mask_j[None, :], s_ij / t, _NEG)
    alpha = jnp.exp(l_ij - jax.nn.logsumexp(l_ij, axis=-1)[:, None])  # 0 on padded frames
    nrm_j = 1.0 / r[m : m + n]  # |z_j| (with the epsilon): z_j = n_j * nrm_j
    u = alpha @ z_j  # soft nearest neighbours (Eq. 3.6), unnormalised
    ru = jax.lax.rsqrt(jnp.sum(u * u, axis=-1) + EPS)  # [M]
    a = alpha * nrm_j[None, :]
    w = a @ s_ij.T  # [M, M] = u @ n_i^T
    rr = ru[:, None] * w  # sim(z_hat[m], z_i[k])
    tl = jnp.where(mask_i[None, :], rr / t, _NEG)
    lse_t = jax.nn.logsumexp(tl, axis=-1)
    p_t = jnp.exp(tl - lse_t[:, None])  # TCC's softmax, reused by the backward
    fi = mask_i.astype(z_i.dtype)
    c = 1.0 / jnp.maximum(jnp.sum(fi), 1.0)
    tcc = jnp.sum((lse_t - jnp.diagonal(tl)) * fi) * c
    n_star = jnp.argmax(l_ij, axis=-1)
    pos = jnp.take_along_axis(l_ij, n_star[:, None], axis=-1)[:, 0]
    keep = jnp.concatenate(
        [
            ~jnp.eye(m, dtype=bool) & mask_i[None, :],
            (jnp.arange(n)[None, :] != n_star[:, None]) & mask_j[None, :],
            jnp.broadcast_to(jnp.concatenate([mask_i, mask_i])[None, :], (m, 2 * m)),
        ],
        axis=-1,
    )
    q = jnp.where(keep, s / t, _NEG)
    lse_q = jax.nn.logsumexp(q, axis=-1)
    p_q = jnp.exp(q - lse_q[:, None])  # HIC's softmax over the negatives (0 elsewhere)
    hic = jnp.sum((lse_q - pos) * fi) * c
    k = jnp.cumsum(mask_j.astype(z_j.dtype))
    mi = jnp.sum(alpha * k[None, :], axis=-1)
    first = jnp.argmax(mask_i)
    last = jnp.max(jnp.where(mask_i, jnp.arange(m), 0))
    den = jnp.maximum(jnp.sum(fi) - 1.0, 1.0)
    x = (mi[first] - mi[last]) / den
    res = (
        zall,
        r,
        s,
        alpha,
        a,
        u,
        ru,
        w,
        rr,
        p_t,
        p_q,
        n_star,
        k,
        first,
        last,
        den,
        x,
        c,
        fi,
        mask_i,
        mask_j,
        t,
    )
    return (tcc, hic, jax.nn.relu(x)), res


@jax.custom_vjp
def _fused_parts(z_i, z_j, z_a, z_o, mask_i, mask_j, t):
    """`(tcc, hic, mon)` of one pair, with the hand-derived backward `_fused_bwd`."""
    return _fused_fwd(z_i, z_j, z_a, z_o, mask_i, mask_j, t)[0]


def _fused_bwd(res, g):
    (
        zall,
        r,
        s,
        alpha,
        a,
        u,
        ru,
        w,
        rr,
        p_t,
        p_q,
        n_star,
        k,
        first,
        last,
        den,
        x,
        c,
        fi,
        mask_i,
        mask_j,
        t,
    ) = res
    g_tcc, g_hic, g_mon = g
    m, n = p_t.shape[0], alpha.shape[1]
    z_i, z_j = zall[:m], zall[m : m + n]
    s_ij = s[:, m : m + n]
    # TCC: d ce[m] / d tl[m, :] = softmax(tl[m]) - e_m; masked columns carry nothing.
    dce = (g_tcc * c) * fi
    d_tl = dce[:, None] * (p_t - jnp.eye(m, dtype=p_t.dtype))
    g_r = jnp.where(mask_i[None, :], d_tl, 0.0) / t  # cotangent of rr = ru * w
    d_w = ru[:, None] * g_r
    d_ru = jnp.sum(g_r * w, axis=-1)  # [M]
    # w = a @ s_ij^T with a = alpha * |z_j|: both cotangents stay in [M, N].
    d_a = d_w @ s_ij
    d_sij_cycle = d_w.T @ a
    r_j = r[m : m + n]
    d_alpha = d_a / r_j[None, :]
    d_nrm_j = jnp.sum(d_a * alpha, axis=0)  # [N], cotangent of |z_j|
    # ru = rsqrt(|u|^2 + eps), u = alpha @ z_j: d u = -ru^3 d_ru u.
    cu = -(ru * ru * ru) * d_ru
    d_alpha = d_alpha + cu[:, None] * (u @ z_j.T)
    d_zj_direct = alpha.T @ (cu[:, None] * u)  # (and d_nrm_j, folded in below)
    # Monotonic: relu((MI[first] - MI[last]) / den), MI = alpha @ k.
    dx = g_mon * (x > 0).astype(x.dtype) / den
    d_mi = jnp.zeros((m,), x.dtype).at[first].add(dx).at[last].add(-dx)
    d_alpha = d_alpha + d_mi[:, None] * k[None, :]
    # Softmax alpha over the real frames of j.
    d_lij = alpha * (d_alpha - jnp.sum(alpha * d_alpha, axis=-1, keepdims=True))
    d_lij = jnp.where(mask_j[None, :], d_lij, 0.0)
    # HIC: logsumexp over the kept negatives minus the positive logit at n*.
    dl = (g_hic * c) * fi
    is_pos = (jnp.arange(n)[None, :] == n_star[:, None]) & mask_j[None, :]
    d_lij = d_lij - jnp.where(is_pos, dl[:, None], 0.0)
    d_q = dl[:, None] * p_q
    # Every logit is (product) / t.
    d_t = -((jnp.sum(d_q * s) + jnp.sum(d_lij * s_ij)) / t + jnp.sum(g_r * rr)) / t
    d_s = (
        jnp.concatenate(
            [d_q[:, :m], d_q[:, m : m + n] + d_lij + t * d_sij_cycle, d_q[:, m + n :]], axis=1
        )
        / t
    )
    # s = (z_i @ zall^T) * r_i r^T, r = rsqrt(|z|^2 + eps), z_i = zall[:m]: the raw product's
    # cotangent is d_s scaled; through r, d z[k] gets -r[k]^2 (sum of d_s * s over the products
    # z[k] takes part in) z[k]: as a key (column sums) and, for frames of i, as a query (rows).
    ds_s = d_s * s
    e = jnp.sum(ds_s, axis=0).at[:m].add(jnp.sum(ds_s, axis=1))  # [K]
    coef = -(r * r) * e  # [K]
    coef = coef.at[m : m + n].add(d_nrm_j * r_j)  # |z_j| = 1 / r_j in the cycle back
    d_raw = d_s * (r[:m, None] * r[None, :])
    d_key = d_raw.T @ z_i  # [K, D], every key's cotangent, the rows of i included
    d_zi = d_raw @ zall + d_key[:m] + coef[:m, None] * z_i
    d_rest = d_key[m:] + coef[m:, None] * zall[m:]
    d_zj = d_rest[:n] + d_zj_direct
    d_za, d_zo = d_rest[n : n + m], d_rest[n + m :]
    return d_zi, d_zj, d_za, d_zo, None, None, d_t.astype(t.dtype)


_fused_parts.defvjp(_fused_fwd, _fused_bwd)
