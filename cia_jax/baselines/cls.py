"""The task classifier of the CLS reward (Sec. 4.2, "CQL-CLS", after Concept2Robot and R3M):
a small classifier of human videos (label 1) vs robot videos (label 0); the reward of a robot
execution is its log-odds of "human" (`logits`; `predict_proba` gives `p(human)`).

Fair-baseline design (the paper's CLS is meant to reward *task-like behaviour*, not to spot the
embodiment):

- Features both embodiments share (`video_features`). Absolute wrist/tcp poses, wrist
  rotations (a human wrist frame and the tool frame differ by a fixed rotation) and image
  coordinates (the robot's camera frames the scene differently from the human videos') tell
  the embodiment apart without saying anything about the task, and a classifier on them
  saturates (measured: p(human) 1.00 on every human video and 0.00 on every rollout). The
  features are therefore the *motion* of one video: the wrist/tcp displacement from its first
  frame `[3]` (metres, anchor frame), the object box centre's displacement from its first frame
  `[2]` (normalised image units) and the contact channel `[1]`, on the valid frames resampled
  to `frames` rows (6 channels), flattened.
- Regularisation (`fit`): label smoothing (`label_smoothing`: targets `1 - eps/2` and
  `eps/2`), an L2 penalty on the kernels, class weights that give each class half the total
  weight, and early stopping on a held-out split (`train_on_videos` keeps `holdout` of each
  class out and returns the parameters of the evaluation point with the lowest held-out loss,
  with its held-out accuracy). The held-out split also picks the stopping point, so its
  accuracy is mildly optimistic; it is reported as such.
- Reward: log-odds rather than probabilities, so that a confidently classified batch of
  robot rollouts still ranks (probabilities all round to 0 there).

The classifier is an MLP (`hidden=()` is logistic regression) on z-scored features, trained
full batch by Adam in one `lax.scan`.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import optax
from flax import struct

from cia_jax.baselines.policy import MLP
from cia_jax.priors.format import Priors
from cia_jax.trajgan.data import resample_array

CHANNELS = 6


@dataclasses.dataclass(frozen=True)
class ClassifierConfig:
    """Classifier hyperparameters (`hidden=()`: logistic regression)."""

    hidden: tuple[int, ...] = (32,)
    frames: int = 16
    lr: float = 3e-3
    steps: int = 1500
    l2: float = 1e-2
    label_smoothing: float = 0.1
    eval_every: int = 25  # early-stopping evaluation period (steps)
    holdout: float = 0.25  # fraction of each class held out by `train_on_videos`


@struct.dataclass
class ClassifierParams:
    net: dict
    mean: jax.Array
    std: jax.Array
    config: ClassifierConfig = struct.field(pytree_node=False)


def video_features(priors: Priors, frames: int) -> jax.Array:
    """`[frames * 6]` shared motion features of one (padded) video `Priors [T, ...]`."""
    box = priors.object_box
    centre = 0.5 * (box[:, :2] + box[:, 2:])
    x = jnp.concatenate(
        [priors.wrist_pos - priors.wrist_pos[0], centre - centre[0], priors.contact[:, None]],
        axis=-1,
    )
    return resample_array(x, priors.mask, frames).reshape(-1)


@functools.partial(jax.jit, static_argnames=("frames",))
def batch_features(priors: Priors, frames: int) -> jax.Array:
    """`[B, frames * 6]` features of a padded batch `Priors [B, T, ...]`."""
    return jax.vmap(lambda p: video_features(p, frames))(priors)


def _net(config: ClassifierConfig) -> MLP:
    return MLP((*config.hidden, 1), "relu")


def logits(params: ClassifierParams, x: jax.Array) -> jax.Array:
    """`[N]` log-odds of "human" for features `x [N, F]`."""
    return _net(params.config).apply(params.net, (x - params.mean) / params.std)[..., 0]


def predict_proba(params: ClassifierParams, x: jax.Array) -> jax.Array:
    """`[N]` `p(human)` for features `x [N, F]`."""
    return jax.nn.sigmoid(logits(params, x))


def _balanced(y: jax.Array) -> jax.Array:
    n_pos = jnp.maximum(y.sum(), 1.0)
    n_neg = jnp.maximum((1 - y).sum(), 1.0)
    return jnp.where(y > 0.5, 0.5 / n_pos, 0.5 / n_neg)  # each class carries half the weight


def _nll(z: jax.Array, target: jax.Array, w: jax.Array) -> jax.Array:
    return jnp.sum(w * (jax.nn.softplus(z) - target * z))


@functools.partial(jax.jit, static_argnames=("config",))
def fit(
    config: ClassifierConfig, x: jax.Array, y: jax.Array, key: jax.Array, x_val=None, y_val=None
) -> ClassifierParams | tuple:
    """Fits the classifier to features `x [N, F]` and labels `y [N]` (1 = human, 0 = robot).

    Loss: class-balanced logistic loss on label-smoothed targets plus `l2` times the squared
    kernels. With held-out `x_val [M, F]`, `y_val [M]`, the held-out class-balanced loss (hard
    labels) is evaluated every `eval_every` steps and the best parameters are kept.

    Returns:
      `ClassifierParams`; with held-out data `(params, {"val_loss", "val_accuracy",
      "best_step"})`, the accuracy being the class-balanced accuracy at threshold 0.5.
    """
    mean, std = x.mean(0), jnp.maximum(x.std(0), 1e-6)
    xn = (x - mean) / std
    y = y.astype(jnp.float32)
    eps = config.label_smoothing
    target = y * (1.0 - eps) + 0.5 * eps
    w = _balanced(y)
    net = _net(config)
    params = net.init(key, xn[:1])
    opt = optax.adam(config.lr)

    def loss(p):
        l2 = sum(
            jnp.sum(v**2) for k, v in jax.tree_util.tree_leaves_with_path(p) if "kernel" in str(k)
        )
        return _nll(net.apply(p, xn)[:, 0], target, w) + config.l2 * l2

    if x_val is None:

        def step(carry, _):
            p, s = carry
            u, s = opt.update(jax.grad(loss)(p), s, p)
            return (optax.apply_updates(p, u), s), None

        (params, _), _ = jax.lax.scan(step, (params, opt.init(params)), None, config.steps)
        return ClassifierParams(params, mean, std, config)

    xv = (x_val - mean) / std
    yv = y_val.astype(jnp.float32)
    wv = _balanced(yv)

    def val(p):
        z = net.apply(p, xv)[:, 0]
        return _nll(z, yv, wv), jnp.sum(wv * ((z > 0) == (yv > 0.5)))

    def step(carry, i):
        p, s, best_p, best = carry
        u, s = opt.update(jax.grad(loss)(p), s, p)
        p = optax.apply_updates(p, u)
        vl, va = val(p)
        better = ((i + 1) % config.eval_every == 0) & (vl < best[0])
        best_p = jax.tree.map(lambda a, b: jnp.where(better, a, b), p, best_p)
        best = jnp.where(better, jnp.stack([vl, va, i + 1.0]), best)
        return (p, s, best_p, best), None

    v0, a0 = val(params)
    init = (params, opt.init(params), params, jnp.stack([v0, a0, 0.0]))
    (_, _, best_p, best), _ = jax.lax.scan(step, init, jnp.arange(config.steps, dtype=jnp.float32))
    report = {"val_loss": best[0], "val_accuracy": best[1], "best_step": best[2]}
    return ClassifierParams(best_p, mean, std, config), report


def holdout_split(n_pos: int, n_neg: int, frac: float, key: jax.Array):
    """Boolean `[n_pos + n_neg]` held-out mask: `round(frac * n)` (at least 1) of each class."""
    import numpy as np

    k1, k2 = jax.random.split(key)
    mask = np.zeros(n_pos + n_neg, bool)
    for k, lo, n in ((k1, 0, n_pos), (k2, n_pos, n_neg)):
        m = min(max(1, int(round(frac * n))), n - 1)
        mask[lo + np.asarray(jax.random.permutation(k, n))[:m]] = True
    return mask


def train_on_videos(
    config: ClassifierConfig, human: Priors, robot: Priors, key
) -> tuple[ClassifierParams, dict]:
    """Classifier of padded batches `human [H, T, ...]` (label 1) vs `robot [R, T', ...]` (0),
    early-stopped on a held-out `config.holdout` of each class.

    Returns:
      `(params, report)`: report has `val_accuracy` (class-balanced, held-out), `val_loss`,
      `best_step`, `n_train`, `n_holdout`.
    """
    import numpy as np

    xh = batch_features(human, config.frames)
    xr = batch_features(robot, config.frames)
    x = np.asarray(jnp.concatenate([xh, xr]))
    y = np.concatenate([np.ones(xh.shape[0]), np.zeros(xr.shape[0])]).astype(np.float32)
    k_split, k_fit = jax.random.split(key)
    held = holdout_split(xh.shape[0], xr.shape[0], config.holdout, k_split)
    params, rep = fit(
        config,
        jnp.asarray(x[~held]),
        jnp.asarray(y[~held]),
        k_fit,
        jnp.asarray(x[held]),
        jnp.asarray(y[held]),
    )
    report = {k: float(v) for k, v in rep.items()}
    report.update(n_train=int((~held).sum()), n_holdout=int(held.sum()))
    return params, report


def p_human(params: ClassifierParams, robot: Priors) -> jax.Array:
    """`[B]` `p(human)` of a padded batch of videos."""
    return predict_proba(params, batch_features(robot, params.config.frames))


def log_odds(params: ClassifierParams, robot: Priors) -> jax.Array:
    """`[B]` CLS reward: log-odds of "human" of a padded batch of robot videos."""
    return logits(params, batch_features(robot, params.config.frames))


__all__ = [
    "CHANNELS",
    "ClassifierConfig",
    "ClassifierParams",
    "video_features",
    "batch_features",
    "fit",
    "predict_proba",
    "logits",
    "holdout_split",
    "train_on_videos",
    "p_human",
    "log_odds",
]
