"""Peer alignment losses (Table II) and the IAAformer ablations (Table IV) as trainer methods.

Every method trains the same encoder (`cia_jax.align.model`) with the same data pipeline, so
that only the loss (and, for ablations, one config switch) differs, as in the paper's "for a
fair comparison, we modify the output feature dimensions ... to be the same":

- `tcc`: TCC alone (Eq. 3.6-3.8, `losses.tcc_loss`).
- `lav`: LAV (Haresh et al. 2021): soft-DTW (gamma 0.1) between the pair of embedding
  sequences on squared-L2 costs of L2-normalised embeddings, plus the contrastive
  inverse-difference-moment regulariser of each sequence (alpha 0.5, window sigma = 10
  frames, margin 2): frames within the window are pulled together, frames outside are pushed
  beyond the margin with weight `1 + (t_a - t_b)^2` (normalised times).
- `casa`: CASA-style (Kwon et al. 2022) with 3D pose inputs only: a sequence is matched with a
  temporally augmented copy of itself (another random frame subset plus wrist noise); the
  dual-softmax matching probabilities give a soft matched time that is regressed onto the
  correspondence known from the augmentation.
- `iaa`: the IAAformer total loss (Eq. total-loss) with hindsight augmentation.
- loss coefficients (Table III): `iaa_w631` (0.6, 0.3, 0.01), `iaa_w551` (0.5, 0.5, 0.01).
- ablations: `iaa_pose` (3D pose inputs only), `iaa_no_ha` (no hindsight augmentation: the
  HIC loss keeps only the in-pair negatives), `iaa_no_ml` (no monotonic loss), `iaa_no_attn`
  (no self-/cross-attention).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cia_jax.align import losses
from cia_jax.align.model import IAAConfig

_BIG = 1e10  # finite stand-in for +inf in the soft-DTW recursion (no NaN gradients)


@dataclasses.dataclass(frozen=True)
class Method:
    """How one row of Tables II / IV is trained.

    Attributes:
      name: method key.
      label: row label for the tables.
      input_type: "3D Pose+Obj" or "3D Pose" (the tables' input column).
      loss: "iaa", "tcc", "lav" or "casa".
      hindsight: whether the HIC loss sees the hindsight-augmented negatives.
      weights: `(gamma_tcc, gamma_hic, gamma_mon)` for the "iaa" loss.
      model: overrides of `IAAConfig` fields.
    """

    name: str
    label: str
    input_type: str
    loss: str
    hindsight: bool = True
    weights: tuple[float, float, float] = (0.3, 0.6, 0.01)
    model: tuple[tuple[str, object], ...] = ()

    def model_config(self, base: IAAConfig) -> IAAConfig:
        return dataclasses.replace(base, **dict(self.model))


POSE = (("inputs", "pose"),)
METHODS = {
    m.name: m
    for m in (
        Method("tcc", "TCC", "3D Pose+Obj", "tcc"),
        Method("lav", "LAV", "3D Pose+Obj", "lav"),
        Method("casa", "CASA", "3D Pose", "casa", model=POSE),
        Method("iaa", "IAA(ours)", "3D Pose+Obj", "iaa"),
        Method("iaa_w631", "IAA", "3D Pose+Obj", "iaa", weights=(0.6, 0.3, 0.01)),
        Method("iaa_w551", "IAA", "3D Pose+Obj", "iaa", weights=(0.5, 0.5, 0.01)),
        Method("iaa_pose", "IAA", "3D Pose", "iaa", model=POSE),
        Method("iaa_no_ha", "IAA w/o HA", "3D Pose+Obj", "iaa", hindsight=False),
        Method("iaa_no_ml", "IAA w/o ML", "3D Pose+Obj", "iaa", weights=(0.3, 0.6, 0.0)),
        Method("iaa_no_attn", "IAA w/o Atten", "3D Pose+Obj", "iaa", model=(("attention", False),)),
    )
}
TABLE_II = ("tcc", "lav", "casa", "iaa")
TABLE_IV = ("iaa_pose", "iaa_no_ha", "iaa_no_ml", "iaa_no_attn", "iaa")


def get_method(name: str) -> Method:
    """The method called `name`; a one-line ValueError lists the valid ones."""
    if name not in METHODS:
        raise ValueError(f"unknown alignment method '{name}'; valid: {', '.join(METHODS)}")
    return METHODS[name]


def iaa_loss_without_hindsight(
    z_i: jax.Array,
    z_j: jax.Array,
    temperature=0.1,
    weights=(0.3, 0.6, 0.01),
    mask_i: jax.Array | None = None,
    mask_j: jax.Array | None = None,
) -> tuple[jax.Array, dict]:
    """Total loss where the HIC denominator has no augmented negatives (Table IV "w/o HA")."""
    mask_i = jnp.ones(z_i.shape[0], bool) if mask_i is None else mask_i
    mask_j = jnp.ones(z_j.shape[0], bool) if mask_j is None else mask_j
    ps = losses.pair_sims(z_i, z_j, temperature, mask_j)
    none = jnp.zeros((0,), bool)
    parts = {
        "tcc": losses.tcc_from_sims(ps, temperature, mask_i),
        "hic": losses.hic_from_sims(ps, temperature, mask_i, mask_j, none, none),
        "mon": losses.monotonic_from_sims(ps, mask_i),
    }
    loss = weights[0] * parts["tcc"] + weights[1] * parts["hic"] + weights[2] * parts["mon"]
    return loss, {**parts, "total": loss}


def soft_dtw(cost: jax.Array, gamma: float = 0.1) -> jax.Array:
    """Soft-DTW value (Cuturi & Blondel 2017) of a cost matrix `[M, N]`, by anti-diagonals.

    `R[i, j] = cost[i, j] + softmin_gamma(R[i-1, j-1], R[i-1, j], R[i, j-1])`, `R[-1, -1] = 0`;
    returns `R[M-1, N-1]`. A `lax.scan` over the `M + N - 1` anti-diagonals, vectorised along
    each diagonal.
    """
    m, n = cost.shape
    rows = jnp.arange(m + 1)  # padded index i (0 = boundary row)

    def softmin(a, b, c):
        x = -jnp.stack([a, b, c]) / gamma
        return -gamma * jax.nn.logsumexp(x, axis=0)

    def diag(carry, d):
        prev2, prev1 = carry  # R on anti-diagonals d-2 and d-1, indexed by padded row
        j = d - rows  # padded column of each row on diagonal d
        inside = (rows >= 1) & (j >= 1) & (j <= n)
        c = cost[jnp.clip(rows - 1, 0, m - 1), jnp.clip(j - 1, 0, n - 1)]
        shift = lambda v: jnp.concatenate([jnp.full((1,), _BIG, v.dtype), v[:-1]])
        new = c + softmin(shift(prev2), shift(prev1), prev1)
        new = jnp.where(inside, new, _BIG)
        return (prev1, new), new[m]

    init2 = jnp.full((m + 1,), _BIG, cost.dtype).at[0].set(0.0)  # d = 0: R[-1, -1] = 0
    init1 = jnp.full((m + 1,), _BIG, cost.dtype)
    _, last = jax.lax.scan(diag, (init2, init1), jnp.arange(2, m + n + 1))
    return last[-1]


def idm_regulariser(
    z: jax.Array, times: jax.Array, length: jax.Array, sigma: float = 10.0, margin: float = 2.0
):
    """LAV's contrastive inverse-difference-moment term of one sequence `z: [K, D]`.

    Args:
      z: `[K, D]` L2-normalised embeddings of sampled frames.
      times: `[K]` their frame indices.
      length: number of frames of the video (normalises times and the window).
      sigma: window in frames; pairs closer than it are positives.
      margin: distance margin for negatives.
    """
    t = times / length
    dist = jnp.sum((z[:, None] - z[None, :]) ** 2, axis=-1)
    dt = jnp.abs(t[:, None] - t[None, :])
    neg = dt > sigma / length
    w_neg = 1.0 + dt**2
    return jnp.sum(jnp.where(neg, w_neg * jax.nn.relu(margin - dist), dist))


def lav_loss(
    z_i: jax.Array,
    z_j: jax.Array,
    t_i: jax.Array,
    t_j: jax.Array,
    len_i: jax.Array,
    len_j: jax.Array,
    gamma: float = 0.1,
    alpha: float = 0.5,
    sigma: float = 10.0,
) -> jax.Array:
    """LAV loss of one pair of sampled sequences `[K, D]` (frame times `t_*`, lengths `len_*`)."""
    a, b = losses.normalize(z_i), losses.normalize(z_j)
    cost = jnp.sum((a[:, None] - b[None, :]) ** 2, axis=-1)
    reg = idm_regulariser(a, t_i, len_i, sigma) + idm_regulariser(b, t_j, len_j, sigma)
    return (soft_dtw(cost, gamma) + alpha * reg) / z_i.shape[0]


def casa_loss(
    z: jax.Array,
    z_aug: jax.Array,
    t: jax.Array,
    t_aug: jax.Array,
    length: jax.Array,
    temperature=0.1,
) -> jax.Array:
    """CASA-style correspondence regression of `z_aug: [K, D]` onto `z: [K, D]`.

    Dual-softmax `P = softmax_rows(S / t) * softmax_cols(S / t)` of the cosine similarities,
    renormalised per augmented frame; the soft matched time `sum_k P[a, k] t[k]` is regressed
    (squared error, times normalised by the video length) onto the known time `t_aug[a]`.
    """
    s = losses.normalize(z_aug) @ losses.normalize(z).T / temperature
    log_p = jax.nn.log_softmax(s, axis=1) + jax.nn.log_softmax(s, axis=0)
    p = jax.nn.softmax(log_p, axis=1)
    pred = p @ (t / length)
    return jnp.mean((pred - t_aug / length) ** 2) * 100.0
