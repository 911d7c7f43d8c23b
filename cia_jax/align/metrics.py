"""Alignment evaluation (Sec. 4.1.3): Kendall's tau, phase classification, phase progression.

The protocol follows the temporal-alignment literature the paper cites (TCC, LAV, CASA): the
encoder is frozen, per-frame embeddings of the training videos fit the probes, held-out videos
score them.

- Kendall's tau (`kendalls_tau`, jit-able JAX): every (strided) frame of `z_i` is matched to its
  nearest neighbour by cosine similarity in `z_j`; tau-b between the frame order and the matched
  order. `mean_kendalls_tau` averages it over all ordered pairs `(i, j), i != j`.
- Phase classification (`phase_classification`): an SVM (`sklearn.svm.SVC`, RBF kernel,
  one-vs-one) trained on the frames of the first 10 %, 50 % and 100 % of the training videos;
  per-frame accuracy on the held-out frames.
- Phase progression (`phase_progression`): for each phase transition `c -> c+1`, the target of
  frame `t` of a video of length `T` is `(t - t_c) / T`, where `t_c` is the last frame of
  phase `c` (TCC's "event completion" targets); one `LinearRegression` per transition, the
  score is the mean R^2 over transitions on the held-out frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from sklearn.linear_model import LinearRegression
from sklearn.svm import SVC

from cia_jax.align.losses import normalize

FRACTIONS = (0.1, 0.5, 1.0)


@partial(jax.jit, static_argnames=("stride",))
def kendalls_tau(
    z_i: jax.Array,
    z_j: jax.Array,
    stride: int = 1,
    mask_i: jax.Array | None = None,
    mask_j: jax.Array | None = None,
) -> jax.Array:
    """Kendall's tau-b of the nearest-neighbour matching of `z_i: [M, D]` into `z_j: [N, D]`.

    Both sequences are subsampled with `stride` (as in TCC's evaluation). Padded frames
    (`mask_* == False`) are neither queries nor candidates. Equals
    `scipy.stats.kendalltau(arange(M'), nn_index)` on the real frames; like scipy it is NaN
    when every frame matches the same frame (no order information).

    Returns:
      Scalar in [-1, 1] (or NaN as above).
    """
    mask_i = jnp.ones(z_i.shape[0], bool) if mask_i is None else mask_i.astype(bool)
    mask_j = jnp.ones(z_j.shape[0], bool) if mask_j is None else mask_j.astype(bool)
    zi, zj = normalize(z_i[::stride]), normalize(z_j[::stride])
    mi, mj = mask_i[::stride], mask_j[::stride]
    sim = jnp.where(mj[None, :], zi @ zj.T, -jnp.inf)
    nn = jnp.argmax(sim, axis=1)  # [M'] matched index; frame order is arange(M')
    # Pairs (a < b) of real query frames: x increases strictly, so concordance = sign(y_b - y_a).
    idx = jnp.arange(nn.shape[0])
    pair = (idx[:, None] < idx[None, :]) & mi[:, None] & mi[None, :]
    dy = nn[None, :] - nn[:, None]
    s = jnp.sum(jnp.where(pair, jnp.sign(dy), 0)).astype(jnp.float32)
    n0 = jnp.sum(pair).astype(jnp.float32)
    ties_y = jnp.sum(pair & (dy == 0)).astype(jnp.float32)
    return s / jnp.sqrt(n0 * (n0 - ties_y))


def mean_kendalls_tau(embs: Sequence[np.ndarray], stride: int = 1) -> float:
    """Mean Kendall's tau over all ordered pairs of distinct videos (embeddings `[T_k, D]`).

    Pairs whose matching collapses onto one frame (tau undefined, NaN) count as 0.
    """
    length = max(e.shape[0] for e in embs)
    padded = np.stack([np.pad(e, ((0, length - e.shape[0]), (0, 0))) for e in embs])
    masks = np.stack([np.arange(length) < e.shape[0] for e in embs])
    n = len(embs)
    ii, jj = np.array([(i, j) for i in range(n) for j in range(n) if i != j]).T
    taus = jax.vmap(lambda a, b, ma, mb: kendalls_tau(a, b, stride, ma, mb))(
        padded[ii], padded[jj], masks[ii], masks[jj]
    )
    return float(np.mean(np.nan_to_num(np.asarray(taus), nan=0.0)))


def phase_classification(
    train_embs: Sequence[np.ndarray],
    train_phases: Sequence[np.ndarray],
    val_embs: Sequence[np.ndarray],
    val_phases: Sequence[np.ndarray],
    fractions: Sequence[float] = FRACTIONS,
) -> dict[float, float]:
    """Per-frame phase accuracy of an SVM fitted on a fraction of the training videos.

    Args:
      train_embs, val_embs: per video `[T_k, D]` frame embeddings.
      train_phases, val_phases: per video `[T_k]` integer phase labels.
      fractions: fractions of the training videos (the first `max(1, int(f * n))` videos).

    Returns:
      `{fraction: accuracy in [0, 1]}`.
    """
    x_val, y_val = np.concatenate(val_embs), np.concatenate(val_phases)
    out = {}
    for frac in fractions:
        k = max(1, int(frac * len(train_embs)))
        x, y = np.concatenate(train_embs[:k]), np.concatenate(train_phases[:k])
        if len(np.unique(y)) < 2:
            out[frac] = float(np.mean(y_val == y[0]))
            continue
        svm = SVC(decision_function_shape="ovo").fit(x, y)
        out[frac] = float(svm.score(x_val, y_val))
    return out


def progression_targets(phases: np.ndarray, num_phases: int) -> np.ndarray:
    """`[T, num_phases - 1]` progression targets of one video from its ordered phase labels.

    Column `c` is `(t - t_c) / T` with `t_c` the last frame labelled `c` (TCC's event completion).

    Raises:
      ValueError: if a phase is missing from the video.
    """
    phases = np.asarray(phases)
    length = len(phases)
    cols = []
    for c in range(num_phases - 1):
        where = np.flatnonzero(phases == c)
        if where.size == 0:
            raise ValueError(f"progression_targets: phase {c} missing from a video")
        cols.append((np.arange(length, dtype=np.float64) - where[-1]) / length)
    return np.stack(cols, axis=1)


def phase_progression(
    train_embs: Sequence[np.ndarray],
    train_phases: Sequence[np.ndarray],
    val_embs: Sequence[np.ndarray],
    val_phases: Sequence[np.ndarray],
) -> float:
    """Mean R^2 over phase transitions of one linear regressor per transition (held-out frames)."""
    num = int(max(np.max(p) for p in list(train_phases) + list(val_phases))) + 1
    x = np.concatenate(train_embs)
    y = np.concatenate([progression_targets(p, num) for p in train_phases])
    xv = np.concatenate(val_embs)
    yv = np.concatenate([progression_targets(p, num) for p in val_phases])
    scores = [LinearRegression().fit(x, y[:, c]).score(xv, yv[:, c]) for c in range(num - 1)]
    return float(np.mean(scores))


def evaluate(
    train_embs: Sequence[np.ndarray],
    train_phases: Sequence[np.ndarray],
    val_embs: Sequence[np.ndarray],
    val_phases: Sequence[np.ndarray],
    stride: int = 1,
) -> dict[str, float]:
    """All three metrics of Tables II-IV: classification (%) at each fraction, progression, tau."""
    cls = phase_classification(train_embs, train_phases, val_embs, val_phases)
    out = {f"phase_class_{f:g}": 100.0 * a for f, a in cls.items()}
    out["phase_class"] = out["phase_class_1"]
    out["phase_progression"] = phase_progression(train_embs, train_phases, val_embs, val_phases)
    out["kendalls_tau"] = mean_kendalls_tau(val_embs, stride)
    return out
