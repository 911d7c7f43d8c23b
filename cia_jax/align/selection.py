"""Alignment distance and video selection (Sec. 4.1.2, Eq. reward).

Alignment distance between a query sequence `z_r: [T, D]` (e.g. a robot execution) and a
reference `z_h: [T', D]` (a human demonstration), in the IAAformer embedding space:

    d(z_r, z_h) = mean_t || n(z_r[t]) - n(z_h[nn(t)]) ||_2^2,
    nn(t) = argmax_s cos(z_r[t], z_h[s]),

with `n(.)` L2 normalisation, over the real frames of both. It is the per-frame mean of the
paper's reward sum (Eq. reward: `sum_t ||z^r_t - z_hat^h_t||^2` with `z_hat^h_t` the nearest
neighbour), so it does not grow with the video length; on unit vectors it equals
`2 - 2 cos`, in [0, 4]. The adapt stage uses it as the (negated) reward.

`two_sided_distance` averages both directions (every demonstration phase covered);
`outcome_distance` averages both directions over the last `OUTCOME_FRACTION` of each video's
real frames only, each matched against the whole other video: the execution's end must look
like some demonstration frame, and the demonstration's end (the door shut, the drawer in) must
be reached by some execution frame. The rest and approach phases, matched by failures and
successes alike, otherwise outweigh it.

Video selection: every video of a task is compared with (up to) 50 other videos of the task;
videos whose mean alignment distance exceeds the threshold (0.5) are dropped.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.align.losses import normalize

N_REFERENCES = 50
THRESHOLD = 0.5
# Share of each video's real frames whose nearest neighbours `outcome_distance` averages: the last
# quarter (0.15 / 0.25 / 0.35 / 0.5 ranked the executions of six default runs about alike,
# 2026-12-24, a throwaway scan; README "Adapt").
OUTCOME_FRACTION = 0.25


def alignment_distance(
    z_r: jax.Array,
    z_h: jax.Array,
    mask_r: jax.Array | None = None,
    mask_h: jax.Array | None = None,
) -> jax.Array:
    """Mean squared L2 distance of normalised frames of `z_r: [T, D]` to their nearest
    neighbours (by cosine) in `z_h: [T', D]`; masks `[T]`, `[T']` mark real frames. Scalar."""
    mask_r = jnp.ones(z_r.shape[0], bool) if mask_r is None else mask_r.astype(bool)
    mask_h = jnp.ones(z_h.shape[0], bool) if mask_h is None else mask_h.astype(bool)
    a, b = normalize(z_r), normalize(z_h)
    cos = jnp.where(mask_h[None, :], a @ b.T, -jnp.inf)
    nn = jax.lax.stop_gradient(jnp.argmax(cos, axis=1))
    d = jnp.sum((a - b[nn]) ** 2, axis=-1)
    w = mask_r.astype(d.dtype)
    return jnp.sum(d * w) / jnp.maximum(jnp.sum(w), 1.0)


def two_sided_distance(
    z_r: jax.Array,
    z_h: jax.Array,
    mask_r: jax.Array | None = None,
    mask_h: jax.Array | None = None,
) -> jax.Array:
    """Symmetric alignment distance: the mean of `alignment_distance(z_r, z_h)` (every robot
    frame has a near human frame) and `alignment_distance(z_h, z_r)` (coverage: every human
    frame, each phase of the demonstration, has a near robot frame). Scalar in `[0, 4]`."""
    return 0.5 * (
        alignment_distance(z_r, z_h, mask_r, mask_h) + alignment_distance(z_h, z_r, mask_h, mask_r)
    )


def tail_mask(mask: jax.Array, fraction: float) -> jax.Array:
    """`[T]` the real frames of `mask [T]` from `floor((1 - fraction) * n)` on (`n` real
    frames, counted from the first real one); at least the last real frame."""
    mask = mask.astype(bool)
    n = jnp.sum(mask)
    rank = jnp.cumsum(mask) - 1  # index among the real frames
    start = jnp.minimum(jnp.floor((1.0 - fraction) * n).astype(rank.dtype), n - 1)
    return mask & (rank >= start)


def outcome_distance(
    z_r: jax.Array,
    z_h: jax.Array,
    mask_r: jax.Array | None = None,
    mask_h: jax.Array | None = None,
    fraction: float = OUTCOME_FRACTION,
) -> jax.Array:
    """Mean of `alignment_distance` over the last `fraction` of the real frames of `z_r: [T, D]`
    (`tail_mask`) against all real frames of `z_h: [T', D]`, and the same from `z_h`'s last
    `fraction` to all of `z_r`: the execution's end and the demonstration's end, each matched
    in the whole other video. Scalar in `[0, 4]`."""
    mask_r = jnp.ones(z_r.shape[0], bool) if mask_r is None else mask_r
    mask_h = jnp.ones(z_h.shape[0], bool) if mask_h is None else mask_h
    return 0.5 * (
        alignment_distance(z_r, z_h, tail_mask(mask_r, fraction), mask_h)
        + alignment_distance(z_h, z_r, tail_mask(mask_h, fraction), mask_r)
    )


@jax.jit
def pairwise_distances(z: jax.Array, mask: jax.Array) -> jax.Array:
    """`[V, V]` alignment distances `d(z[a], z[b])` of a padded batch `z: [V, T, D]`."""
    row = jax.vmap(alignment_distance, in_axes=(None, 0, None, 0))
    return jax.vmap(row, in_axes=(0, None, 0, None))(z, z, mask, mask)


def reference_sets(key: jax.Array, n: int, n_ref: int = N_REFERENCES) -> np.ndarray:
    """`[n, min(n_ref, n-1)]` indices of the other videos each video is compared with
    (all others when there are at most `n_ref`, else a random subset without replacement)."""
    k = min(n_ref, n - 1)
    scores = jax.random.uniform(key, (n, n)).at[jnp.arange(n), jnp.arange(n)].set(-1.0)
    return np.asarray(jax.lax.top_k(scores, k)[1])


def select_videos(
    embeddings: Sequence[np.ndarray] | Sequence[jax.Array],
    key: jax.Array,
    threshold: float = THRESHOLD,
    n_ref: int = N_REFERENCES,
) -> tuple[np.ndarray, np.ndarray]:
    """Sec. 4.1.2 video selection over per-video embeddings `[T_k, D]` of one task.

    Returns:
      `(keep [V] bool, mean_distance [V])`: keep is `mean_distance <= threshold`.
    """
    n = len(embeddings)
    if n < 2:
        raise ValueError(f"select_videos: need at least 2 videos, got {n}")
    length = max(int(e.shape[0]) for e in embeddings)
    # Padded on the host: jnp.pad / jnp.arange would compile once per video length.
    z = np.stack([np.pad(np.asarray(e), ((0, length - e.shape[0]), (0, 0))) for e in embeddings])
    mask = np.stack([np.arange(length) < e.shape[0] for e in embeddings])
    dist = np.asarray(pairwise_distances(z, mask))
    refs = reference_sets(key, n, n_ref)
    mean = dist[np.arange(n)[:, None], refs].mean(axis=1)
    return mean <= threshold, mean
