"""Two-sample statistics for judging a generator against held-out human trajectories.

`mmd_rbf` is the (biased, V-statistic) maximum mean discrepancy with a Gaussian RBF kernel
(Gretton et al. 2012): `MMD^2 = mean k(x, x') + mean k(y, y') - 2 mean k(x, y)`, returned as
`sqrt(max(MMD^2, 0))`. The biased estimator is non-negative and, for equal sample sizes, has
the same small-sample bias for every pair of sets, so that `MMD(generated, held-out)` and
`MMD(half 1, half 2)` are comparable. Trajectories are flattened after per-channel
normalisation; the bandwidth is set by the median heuristic on a reference set.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _sqdist(x: jax.Array, y: jax.Array) -> jax.Array:
    return jnp.maximum(jnp.sum(x**2, 1)[:, None] + jnp.sum(y**2, 1)[None, :] - 2.0 * x @ y.T, 0.0)


def median_bandwidth(z: jax.Array) -> jax.Array:
    """Median heuristic: the median pairwise Euclidean distance between the rows of `z [N, D]`."""
    d2 = _sqdist(z, z)
    iu = jnp.triu_indices(z.shape[0], 1)
    return jnp.sqrt(jnp.median(d2[iu]))


def mmd_rbf(x: jax.Array, y: jax.Array, bandwidth: jax.Array) -> jax.Array:
    """Biased RBF-kernel MMD between samples `x [N, D]` and `y [M, D]`, kernel `exp(-d^2 / (2 h^2))`."""
    k = lambda a, b: jnp.exp(-_sqdist(a, b) / (2.0 * bandwidth**2))
    mmd2 = jnp.mean(k(x, x)) + jnp.mean(k(y, y)) - 2.0 * jnp.mean(k(x, y))
    return jnp.sqrt(jnp.maximum(mmd2, 0.0))


def trajectory_mmd_test(
    generated: jax.Array, held_out: jax.Array, mean: jax.Array, std: jax.Array
) -> dict:
    """Compares generated trajectories with held-out ones against the held-out split baseline.

    The held-out set is split into halves `H1`, `H2` of `n = N // 2` trajectories; the first
    `n` generated trajectories `G` are compared with each half. All trajectories are normalised
    per channel by `mean`, `std` `[7]` and flattened; the bandwidth is the median heuristic on
    the held-out set.

    Args:
      generated: `[M, steps, 7]`, `M >= N // 2`.
      held_out: `[N, steps, 7]` human trajectories not used for training.
      mean, std: `[7]` channel normalisation (e.g. `params.norm`).

    Returns:
      dict with `mmd_gen` (mean of `MMD(G, H1)` and `MMD(G, H2)`), `mmd_base` (`MMD(H1, H2)`),
      `ratio = mmd_gen / mmd_base` and `bandwidth`.
    """
    n = held_out.shape[0] // 2
    flat = lambda t: ((t - mean) / std).reshape(t.shape[0], -1)
    h1, h2, g = flat(held_out[:n]), flat(held_out[n : 2 * n]), flat(generated[:n])
    bw = median_bandwidth(jnp.concatenate([h1, h2]))
    base = mmd_rbf(h1, h2, bw)
    gen = 0.5 * (mmd_rbf(g, h1, bw) + mmd_rbf(g, h2, bw))
    return {"mmd_gen": gen, "mmd_base": base, "ratio": gen / base, "bandwidth": bw}
