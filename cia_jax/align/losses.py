"""The three self-supervised alignment losses of IAAformer (Sec. 3.2.2) and their weighted sum
(about 510 lines because each loss's reference form and the fused total that shares their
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
  frames of the action- and object-augmented sequences of video i (the object-augmented ones
  where `mask_object` marks them: a copy that is the video itself up to some frame is a
  negative only after it); the positive is not in the denominator. Mean over `m`.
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
    mask_object: jax.Array | None = None,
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
      mask_object: `[M]` the object-augmented frames that are negatives (within `mask_i`);
        None: all of `mask_i`.

    Returns:
      Scalar; it can be negative, since the positive is not in the denominator (as in the paper).
    """
    mask_i, mask_j = _masks(z_i, z_j, mask_i, mask_j)
    mask_o = mask_i if mask_object is None else mask_i & mask_object
    ps = pair_sims(z_i, z_j, temperature, mask_j, z_action_aug, z_object_aug)
    return hic_from_sims(ps, temperature, mask_i, mask_j, mask_i, mask_o)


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
        "AMD EPYC Zen 3 (AVX2), two quiet cores, 2026-12-20 03:07 / 03:09 UTC, B = 64, "
        "M = N = 64, fwd+bwd: fused 29.4 / 23.5 ms, autodiff 1.46x / 1.48x slower (M = 32: "
        "1.74-1.76x, M = 128: 1.25-1.31x, B = 1: 1.09-1.13x); AMD EPYC Zen 5 (AVX-512), two cores "
        "shared with other jobs, 2026-12-19: fused 16.3 ms, autodiff 23.9 ms (1.46x)",
    ),
    "gpu": (
        "fused",
        "NVIDIA H200, 2026-12-20 02:58 UTC, B = 4096, fwd+bwd: fp32 (precision highest) "
        "M = N = 64 fused 3.83 ms, autodiff 4.59 ms (1.20x); M = N = 128 12.99 vs 13.53 ms "
        "(1.04x); bf16 M = 64 1.68 vs 2.06 ms (1.23x), M = 128 4.55 vs 4.94 ms (1.09x)",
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
    mask_object: jax.Array | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Eq. total-loss: `g_tcc L_tcc + g_hic L_hic + g_mon L_mon`, sharing one similarity pass.

    The embeddings are normalised once and every similarity block is computed once and read
    by all three losses; `alpha` is computed once and gives both the soft nearest neighbours
    of TCC (`alpha @ z_j`) and the matching index of the monotonic loss (a fused reduction).

    Args:
      z_i, z_j, z_action_aug, z_object_aug, temperature, mask_i, mask_j: as in `hic_loss`
        (`z_action_aug` and `z_object_aug` are `[M, D]`, masked by `mask_i`).
      weights: `(gamma_tcc, gamma_hic, gamma_mon)`; the paper's 0.3 / 0.6 / 0.01.
      impl: how the gradient is computed; the values are the same. `"autodiff"`: JAX's
        reverse mode through the forward pass (`pair_sims` and the `*_from_sims` functions;
        also supports forward mode: `jvp`, `jacfwd`, Hessians; three forward products: one
        against the concatenated keys, `alpha @ z_j`, `z_hat @ z_i^T`). `"fused"`: a forward
        with one product of `z_i` per partner sequence and a hand-derived backward
        (`jax.custom_vjp`) that recomputes the softmaxes from the saved products and
        log-sum-exps, with the cycle of TCC taken back through the similarity matrix and
        the normalisation folded into the elementwise work around the products (6 + 9
        products per pair, listed above `_fused_fwd`); reverse mode only. `"auto"`: the one
        measured faster on the default backend, from the table `AUTO_IMPL` (`auto_impl`).
      mask_object: `[M]` the object-augmented frames that are HIC negatives (within
        `mask_i`; `hic_loss`); None: all of `mask_i`.

    Returns:
      `(loss, {"tcc": ..., "hic": ..., "mon": ..., "total": ...})`, all scalars.
    """
    mask_i, mask_j = _masks(z_i, z_j, mask_i, mask_j)
    mask_o = mask_i if mask_object is None else mask_i & mask_object
    if impl == "auto":
        impl = auto_impl()
    if impl == "fused":
        if z_action_aug.shape[0] != z_i.shape[0] or z_object_aug.shape[0] != z_i.shape[0]:
            raise ValueError(
                "total_loss: z_action_aug and z_object_aug must have z_i's length "
                f"{z_i.shape[0]}, got {z_action_aug.shape[0]} and {z_object_aug.shape[0]}"
            )
        t = jnp.asarray(temperature, z_i.dtype)
        tcc, hic, mon = _fused_parts(
            z_i, z_j, z_action_aug, z_object_aug, mask_i, mask_j, mask_o, t
        )
        parts = {"tcc": tcc, "hic": hic, "mon": mon}
    elif impl == "autodiff":
        ps = pair_sims(z_i, z_j, temperature, mask_j, z_action_aug, z_object_aug)
        parts = {
            "tcc": tcc_from_sims(ps, temperature, mask_i),
            "hic": hic_from_sims(ps, temperature, mask_i, mask_j, mask_i, mask_o),
            "mon": monotonic_from_sims(ps, mask_i),
        }
    else:
        raise ValueError(f"total_loss: impl must be 'auto', 'autodiff' or 'fused', got {impl!r}")
    g_tcc, g_hic, g_mon = weights
    loss = g_tcc * parts["tcc"] + g_hic * parts["hic"] + g_mon * parts["mon"]
    return loss, {**parts, "total": loss}


# --- the fused kernel: forward with shared products, hand-derived backward ----------------
#
# Per pair (partners X in {i, j, a, o} = z_i, z_j, z_action_aug, z_object_aug, r_X =
# rsqrt(|z_X|^2 + eps) per row, K = M + N + Ma + Mo), the products are, forward:
#   P_X = z_i @ z_X^T           [M, D] x [D, M|N]  one per partner, raw: s_X = P_X r_i r_X^T
#                                                  are the cosines read by TCC, HIC, monotonic
#   u   = alpha @ z_j           [M, N] x [N, D]    soft nearest neighbours (only for |u|)
#   W   = alpha @ P_ij^T        [M, N] x [N, M]    the cycle back, through the similarities
# and backward:
#   d_alpha  = d_W @ P_ij       [M, M] x [M, N]
#   d_P_ij  += d_W^T @ alpha    [M, M] x [M, N]
#   V        = u @ z_j^T        [M, D] x [D, N]    (through |u|)
#   d_z_j   += (cu alpha)^T @ u [N, M] x [M, D]    (through |u|)
#   d_z_i    = (d_P_ii + d_P_ii^T) @ z_i + sum_{X != i} d_P_X @ z_X   (z_i as the query; the
#              symmetric block's key side folded in)           [M, K] x [K, D] in four parts
#   d_z_X    = d_P_X^T @ z_i for X in {j, a, o}, one product    [K - M, M] x [M, D]
# The cycle back `z_hat @ n_i^T` needs no D-wide product: `u @ z_i^T = alpha @ P_ij^T`, and
# `sim(z_hat[m], z_i[k]) = |u_m|^-1 r_i[k] W[m, k]`. The unit vectors are never formed: the
# raw products are scaled inside the elementwise fusions that read them.
#
# What made it faster on a CPU is less memory traffic, not fewer flops (`benchmarks/README.md`):
# the inputs are never concatenated (the earlier kernel copied them into `[K, D]` twice a
# step), no `[M, K]` array but the products is written by the forward (the
# backward recomputes HIC's and TCC's softmaxes from the products and the saved
# log-sum-exps inside the fusions that consume them), masks are `where`s on iota comparisons
# fused into their consumers (no boolean arrays materialised), and the HIC denominator is
# assembled from the per-block sums: the `[M, N]` block shares alpha's `exp(l_ij - pos)`
# (`pos`, alpha's max, is HIC's positive), the others are shifted by their own maximum.
# Flop counts of this and the earlier variants: `benchmarks/README.md`, `benchmarks.gemm`.


def _nt(x: jax.Array, y: jax.Array) -> jax.Array:
    """`x @ y^T`, contracting the last (contiguous) axes of both: no transposed copy."""
    return jax.lax.dot_general(x, y, (((1,), (1,)), ((), ())))


def _tn(x: jax.Array, y: jax.Array) -> jax.Array:
    """`x^T @ y`, contracting the first axes of both."""
    return jax.lax.dot_general(x, y, (((0,), (0,)), ((), ())))


def _rnorm(z: jax.Array) -> jax.Array:
    """`[R, D]` -> `[R]` inverse norms `rsqrt(|z|^2 + eps)` (as `normalize` uses)."""
    return jax.lax.rsqrt(jnp.sum(z * z, axis=-1) + EPS)


def _lse_rows(x: jax.Array) -> jax.Array:
    """Row-wise log-sum-exp of finite logits (no gradient is taken through it)."""
    mx = jnp.max(x, axis=-1)
    return mx + jnp.log(jnp.sum(jnp.exp(x - mx[:, None]), axis=-1))


def _sims(P: jax.Array, r_i: jax.Array, r_x: jax.Array) -> jax.Array:
    """Cosine similarities from a raw product `P = z_i @ z_x^T` and the inverse norms."""
    return P * r_i[:, None] * r_x[None, :]


def _hic_logits(ps, rs, mask_i, mask_o, inv_t):
    """HIC's logits of the blocks other than `[M, N]`: `(ii, ia, io)`, `_NEG` where excluded
    (the frame itself in `ii`, padded frames everywhere, `io` outside `mask_o`)."""
    (P_ii, _, P_ia, P_io), (r_i, _, r_a, r_o) = ps, rs
    m = P_ii.shape[0]
    keep = mask_i[None, :]
    not_self = keep & (jnp.arange(m)[:, None] != jnp.arange(m)[None, :])
    q_ii = jnp.where(not_self, _sims(P_ii, r_i, r_i) * inv_t, _NEG)
    q_ia = jnp.where(keep, _sims(P_ia, r_i, r_a) * inv_t, _NEG)
    q_io = jnp.where(mask_o[None, :], _sims(P_io, r_i, r_o) * inv_t, _NEG)
    return q_ii, q_ia, q_io


def _tcc_logits(W, ru, r_i, mask_i, inv_t):
    """TCC's `[M, M]` logits `sim(z_hat[m], z_i[k]) / t` (masked) and the similarities."""
    rr = W * ru[:, None] * r_i[None, :]
    return jnp.where(mask_i[None, :], rr * inv_t, _NEG), rr


def _fused_fwd(z_i, z_j, z_a, z_o, mask_i, mask_j, mask_o, t):
    """The three losses of one pair and the residuals of `_fused_bwd` (same values as
    `pair_sims` and the `*_from_sims` functions)."""
    m, n = z_i.shape[0], z_j.shape[0]
    inv_t = 1.0 / t
    rs = (_rnorm(z_i), _rnorm(z_j), _rnorm(z_a), _rnorm(z_o))
    ps = (_nt(z_i, z_i), _nt(z_i, z_j), _nt(z_i, z_a), _nt(z_i, z_o))  # one per partner
    r_i, r_j = rs[0], rs[1]
    P_ij = ps[1]
    iota_n = jnp.arange(n)[None, :]
    l_ij = jnp.where(mask_j[None, :], _sims(P_ij, r_i, r_j) * inv_t, _NEG)
    pos = jnp.max(l_ij, axis=-1)  # HIC's positive logit and alpha's shift
    n_star = jnp.min(jnp.where(l_ij == pos[:, None], iota_n, n), axis=-1)  # first argmax
    e_ij = jnp.exp(l_ij - pos[:, None])
    alpha = e_ij / jnp.sum(e_ij, axis=-1)[:, None]  # Eq. 3.7; 0 on padded frames
    # HIC's denominator, block by block: the j-block's negatives share alpha's exponentials
    # (shift pos); the other blocks are shifted by their own maximum.
    zq_ij = jnp.sum(jnp.where(iota_n == n_star[:, None], 0.0, e_ij), axis=-1)
    q_ii, q_ia, q_io = _hic_logits(ps, rs, mask_i, mask_o, inv_t)
    c_r = jnp.maximum(jnp.maximum(jnp.max(q_ii, -1), jnp.max(q_ia, -1)), jnp.max(q_io, -1))
    z_rest = sum(jnp.sum(jnp.exp(q - c_r[:, None]), axis=-1) for q in (q_ii, q_ia, q_io))
    a1, a2 = pos + jnp.log(zq_ij), c_r + jnp.log(z_rest)  # a2 is finite: z_rest >= 1
    mx = jnp.maximum(a1, a2)
    lse_q = mx + jnp.log(jnp.exp(a1 - mx) + jnp.exp(a2 - mx))
    u = alpha @ z_j  # soft nearest neighbours (Eq. 3.6), unnormalised
    ru = jax.lax.rsqrt(jnp.sum(u * u, axis=-1) + EPS)
    W = _nt(alpha, P_ij)  # [M, M] = u @ z_i^T
    tl, _ = _tcc_logits(W, ru, r_i, mask_i, inv_t)
    lse_t = _lse_rows(tl)
    diag = jnp.sum(jnp.where(jnp.arange(m)[:, None] == jnp.arange(m)[None, :], tl, 0.0), -1)
    fi = mask_i.astype(z_i.dtype)
    cnt = jnp.sum(fi)
    c = 1.0 / jnp.maximum(cnt, 1.0)
    tcc = jnp.sum((lse_t - diag) * fi) * c
    hic = jnp.sum((lse_q - pos) * fi) * c
    # Monotonic: sum_{m>=2} (MI[m-1] - MI[m]) telescopes to MI[first] - MI[last], two rows.
    k = jnp.cumsum(mask_j.astype(z_j.dtype))
    first = jnp.argmax(mask_i)
    last = jnp.max(jnp.where(mask_i, jnp.arange(m), 0))
    den = jnp.maximum(cnt - 1.0, 1.0)
    x = (jnp.sum(alpha[first] * k) - jnp.sum(alpha[last] * k)) / den
    res = (z_i, z_j, z_a, z_o, rs, ps, alpha, u, ru, W, lse_t, lse_q, n_star, k, first, last)
    res = res + (den, x, c, fi, mask_i, mask_j, mask_o, t)
    return (tcc, hic, jax.nn.relu(x)), res


@jax.custom_vjp
def _fused_parts(z_i, z_j, z_a, z_o, mask_i, mask_j, mask_o, t):
    """`(tcc, hic, mon)` of one pair, with the hand-derived backward `_fused_bwd`."""
    return _fused_fwd(z_i, z_j, z_a, z_o, mask_i, mask_j, mask_o, t)[0]


def _fused_bwd(res, g):
    (z_i, z_j, z_a, z_o, rs, ps, alpha, u, ru, W, lse_t, lse_q, n_star, k, first, last) = res[:16]
    den, x, c, fi, mask_i, mask_j, mask_o, t = res[16:]
    g_tcc, g_hic, g_mon = g
    r_i, r_j, r_a, r_o = rs
    P_ii, P_ij, P_ia, P_io = ps
    m, n = P_ij.shape
    inv_t = 1.0 / t
    # TCC: d ce[m] / d tl[m, :] = softmax(tl[m]) - e_m, the softmax recomputed from W.
    tl, rr = _tcc_logits(W, ru, r_i, mask_i, inv_t)
    eye = (jnp.arange(m)[:, None] == jnp.arange(m)[None, :]).astype(W.dtype)
    dce = (g_tcc * c) * fi
    p_t = jnp.exp(tl - lse_t[:, None])
    g_r = jnp.where(mask_i[None, :], dce[:, None] * (p_t - eye), 0.0) * inv_t  # d rr
    d_W = g_r * ru[:, None] * r_i[None, :]
    d_ru = jnp.sum(g_r * W * r_i[None, :], axis=-1)  # [M]
    d_ri_tcc = jnp.sum(g_r * W * ru[:, None], axis=0)  # [M], r_i as the key's norm
    # W = alpha @ P_ij^T: both cotangents stay in [M, N].
    d_alpha = d_W @ P_ij
    d_Pij_cycle = _tn(d_W, alpha)
    # ru = rsqrt(|u|^2 + eps), u = alpha @ z_j: d u = cu u with cu = -ru^3 d_ru.
    cu = -(ru * ru * ru) * d_ru
    d_alpha = d_alpha + cu[:, None] * _nt(u, z_j)
    d_zj_u = _tn(cu[:, None] * alpha, u)  # alpha^T @ (cu u)
    # Monotonic: relu((MI[first] - MI[last]) / den), MI = alpha @ k.
    dx = g_mon * (x > 0).astype(x.dtype) / den
    d_mi = jnp.zeros((m,), x.dtype).at[first].add(dx).at[last].add(-dx)
    d_alpha = d_alpha + d_mi[:, None] * k[None, :]
    # Softmax alpha over the real frames of j; HIC's logsumexp minus its positive at n*.
    d_lij = alpha * (d_alpha - jnp.sum(alpha * d_alpha, axis=-1, keepdims=True))
    dl = (g_hic * c) * fi
    is_pos = jnp.arange(n)[None, :] == n_star[:, None]
    s_ij = _sims(P_ij, r_i, r_j)
    l_ij = jnp.where(mask_j[None, :], s_ij * inv_t, _NEG)
    p_ij = jnp.where(is_pos, 0.0, jnp.exp(l_ij - lse_q[:, None]))  # HIC's softmax, j-block
    d_sij = jnp.where(mask_j[None, :], dl[:, None] * (p_ij - is_pos) + d_lij, 0.0) * inv_t
    q_ii, q_ia, q_io = _hic_logits(ps, rs, mask_i, mask_o, inv_t)
    d_sii, d_sia, d_sio = (
        dl[:, None] * jnp.exp(q - lse_q[:, None]) * inv_t for q in (q_ii, q_ia, q_io)
    )
    # s_X = P_X r_i r_X^T, r = rsqrt(|z|^2 + eps): through r, d z_X[c] gets -r_X[c]^2 (the sum
    # of d_s * s over the products row c of z_X takes part in) z_X[c]: as a key (column sums)
    # and, for z_i, as the query (row sums) and as TCC's key (d_ri_tcc).
    e_ii = d_sii * _sims(P_ii, r_i, r_i)
    e_ij = d_sij * s_ij
    e_ia = d_sia * _sims(P_ia, r_i, r_a)
    e_io = d_sio * _sims(P_io, r_i, r_o)
    row = sum(jnp.sum(e, axis=-1) for e in (e_ii, e_ij, e_ia, e_io))
    coef_i = -(r_i * r_i) * (jnp.sum(e_ii, axis=0) + row) - (r_i * r_i * r_i) * d_ri_tcc
    # Every logit is (similarity) / t.
    d_t = -(jnp.sum(row) + jnp.sum(g_r * rr)) * inv_t
    d_Pii = _sims(d_sii, r_i, r_i)
    d_Pij = _sims(d_sij, r_i, r_j) + d_Pij_cycle
    d_Pia = _sims(d_sia, r_i, r_a)
    d_Pio = _sims(d_sio, r_i, r_o)
    d_zi = (d_Pii + d_Pii.T) @ z_i + d_Pij @ z_j + d_Pia @ z_a + d_Pio @ z_o
    d_zi = d_zi + coef_i[:, None] * z_i
    # The keys' cotangents in one product of the [M, N + 2M] cotangent (XLA:CPU copies the
    # three blocks into it, 3 MiB at B = 64; three separate products measured no faster).
    d_keys = _tn(jnp.concatenate([d_Pij, d_Pia, d_Pio], axis=1), z_i)  # [N + 2M, D]
    d_zj = d_keys[:n] + d_zj_u - ((r_j * r_j) * jnp.sum(e_ij, axis=0))[:, None] * z_j
    d_za = d_keys[n : n + m] - ((r_a * r_a) * jnp.sum(e_ia, axis=0))[:, None] * z_a
    d_zo = d_keys[n + m :] - ((r_o * r_o) * jnp.sum(e_io, axis=0))[:, None] * z_o
    return d_zi, d_zj, d_za, d_zo, None, None, None, d_t.astype(t.dtype)


_fused_parts.defvjp(_fused_fwd, _fused_bwd)
