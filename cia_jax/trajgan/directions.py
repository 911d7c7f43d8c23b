"""Unsupervised semantic directions of the TrajGAN latent space (Sec. 3.4.2, Eq. 3.4.4-3.4.6).

The paper writes the fully connected stack as an affine map `G_fc(v) = A v + b` and edits a
latent by `v' = v + beta n`, which moves the features by `beta A n`. The directions that move
the features most, `argmax_{|n| = 1} |A n|^2`, are the eigenvectors of `A^T A` with the largest
eigenvalues (Eq. 3.4.6).

Which weights are `A`: our `G_fc` has leaky-ReLU activations between its four Dense layers
(four purely linear layers would collapse into one), so it is affine in `v` only up to its
first activation. `fc_matrix` therefore takes `A = W_0^T`, the kernel of the first Dense layer
`fc0` (`[C_y, 8]`, `C_y = fc_widths[0]`): the exact affine map from `v` to the first
pre-activation, and the only weights that act on `v` directly. This is the choice of
closed-form factorisation (SeFa, Shen & Zhou 2021), which factorises the first weights that
project the latent code.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def fc_matrix(params) -> jax.Array:
    """`A [C_y, 8]` of a trained generator: the transposed kernel of its first Dense layer `fc0`.

    Args:
      params: `TrajGANParams` (or anything with `.generator["params"]["fc0"]["kernel"]`).
    """
    return params.generator["params"]["fc0"]["kernel"].T


def semantic_directions(A: jax.Array, k: int) -> jax.Array:
    """`[k, D]` top-k eigenvectors of `A^T A` (Eq. 3.4.6), largest eigenvalue first.

    Sign convention: each direction is flipped so that its largest-magnitude component is
    positive (eigenvectors are defined up to sign; this makes the result deterministic).

    Args:
      A: `[C_y, D]` weight of the affine map `y = A v + b` (D = 8 for TrajGAN).
      k: number of directions (static), `1 <= k <= D`.

    Returns:
      `[k, D]` unit-norm, mutually orthogonal directions.
    """
    evals, evecs = jnp.linalg.eigh(A.T @ A)  # ascending eigenvalues, eigenvectors in columns
    top = evecs[:, ::-1][:, :k].T  # [k, D]
    idx = jnp.argmax(jnp.abs(top), axis=1)
    sign = jnp.sign(jnp.take_along_axis(top, idx[:, None], axis=1))
    return top * jnp.where(sign == 0, 1.0, sign)


def direction_strengths(A: jax.Array, k: int) -> jax.Array:
    """`[k]` eigenvalues of `A^T A` matching `semantic_directions(A, k)` (`|A n_k|^2`), descending."""
    return jnp.linalg.eigvalsh(A.T @ A)[::-1][:k]


def edit(v: jax.Array, direction: jax.Array, beta: jax.Array) -> jax.Array:
    """Edited latent `v + beta * direction` (`v [..., 8]`, `direction [8]`, `beta` scalar or `[...]`)."""
    return v + jnp.asarray(beta)[..., None] * direction
