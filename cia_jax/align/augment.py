"""Hindsight augmentation (Sec. 3.2.2): failure-like copies of a successful demonstration.

- Action augmentation: Gaussian noise on the arm joints' rotations of the SMPL-X body pose
  (`body_pose`), passed through the kinematic chain (`cia_jax.priors.kinematics.retarget`)
  to new wrist positions and rotations. The noise is smooth in time (Gaussian values at a few
  knots, linearly interpolated, plus a small per-frame jitter), so the hand drifts off its
  path and misses the interaction instead of merely trembling. Without `body_pose` (e.g.
  robot priors) the same kind of noise is put on the wrist trajectory directly. The 2D wrist
  keypoint moves consistently: a weak-perspective map `kp ~ A pos + b` is fitted by ridge
  least squares on the video itself and the 3D displacement is projected through `A`. With
  probability `p_swap`, the action streams are instead taken from another video, resampled
  in time to this video's length.
- Object augmentation: the object stream (box, appearance features) is replaced by the first
  frame of another video's object stream, repeated over all frames (the object never moves);
  with probability `p_stall`, instead, the video's own object stream is stalled at a frame
  drawn within its contact span and held there (the interaction stopped part way: the door
  half open, the drawer not quite shut). The stalled copy is the video itself up to that
  frame, so its frames are negatives only where its box has come apart from the video's by
  more than `stall_change` of the video's whole box change (`object_negatives`' mask; the loss
  takes it as `mask_object`). A departure from the paper (README), off by default here
  (`p_stall = 0`, Tables II-IV); `experiments.run` trains with `p_stall = 0.5` (`align.stall`).

All functions work on one padded video `[T, ...]` (mask marks real frames) and are pure with
an explicit PRNG key; `jax.vmap` them over a batch. The contact stream is left unchanged
(the paper perturbs the body pose only).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cia_jax.kinematics import rotations
from cia_jax.priors import kinematics as kin
from cia_jax.priors.format import Priors

# body_pose rows (joint index - 1) of the right arm: collar, shoulder, elbow, wrist.
RIGHT_ARM_POSE_ROWS = tuple(j - 1 for j in (14, 17, 19, 21))


@dataclasses.dataclass(frozen=True)
class HindsightConfig:
    """Augmentation strengths.

    Attributes:
      sigma_pose: std of the smooth joint-rotation noise, radians (arm joints only).
      sigma_pos: std of the smooth wrist-position noise without a body pose, metres.
      sigma_rot: std of the smooth wrist-rotation noise without a body pose, radians.
      jitter: per-frame std as a fraction of the smooth std.
      knots: number of Gaussian knots of the smooth noise over the video.
      p_swap: probability of taking the action streams from the other video.
      ridge: relative regulariser of the weak-perspective fit.
      p_stall: probability that the object-augmented copy is the stalled own object stream
        rather than another video's first frame.
      stall_change: a stalled frame is a negative where its box differs (L1) from the video's
        by more than this fraction of the video's first-to-last box change.
    """

    sigma_pose: float = 0.25
    sigma_pos: float = 0.05
    sigma_rot: float = 0.25
    jitter: float = 0.1
    knots: int = 4
    p_swap: float = 0.3
    ridge: float = 1e-3
    p_stall: float = 0.0  # the paper's augmentation; experiments.run uses 0.5 (align.stall)
    stall_change: float = 0.25


def smooth_noise(key: jax.Array, mask: jax.Array, shape: tuple, knots: int, jitter: float):
    """`[T, *shape]` unit-std noise: knots spread over the real frames, linearly interpolated."""
    k1, k2 = jax.random.split(key)
    length = jnp.maximum(jnp.sum(mask), 1)
    t = jnp.arange(mask.shape[0]) / jnp.maximum(length - 1, 1) * (knots - 1)  # knot units
    vals = jax.random.normal(k1, (knots, *shape))
    lo = jnp.clip(jnp.floor(t).astype(int), 0, knots - 2)
    frac = jnp.clip(t - lo, 0.0, 1.0).reshape((-1,) + (1,) * len(shape))
    smooth = vals[lo] * (1 - frac) + vals[lo + 1] * frac
    return smooth + jitter * jax.random.normal(k2, (mask.shape[0], *shape))


def fit_weak_perspective(pos: jax.Array, kp: jax.Array, mask: jax.Array, ridge: float):
    """Ridge fit `kp ~ A (pos - mean) + mean_kp` over real frames; returns `A: [2, 3]`.

    The ridge is relative: `ridge * (trace(X^T X) / 3 + 1e-8)`, so it only matters for
    (near-)degenerate motions (e.g. a wrist moving along a line).
    """
    w = mask.astype(pos.dtype)[:, None]
    n = jnp.maximum(jnp.sum(w), 1.0)
    x = (pos - jnp.sum(pos * w, 0) / n) * w
    y = (kp - jnp.sum(kp * w, 0) / n) * w
    xtx = x.T @ x
    lam = ridge * (jnp.trace(xtx) / 3.0 + 1e-8)
    a_t = jnp.linalg.solve(xtx + lam * jnp.eye(3), x.T @ y)  # [3, 2]
    return a_t.T


def _shift_keypoint(priors: Priors, d_pos: jax.Array, ridge: float) -> jax.Array:
    a = fit_weak_perspective(priors.wrist_pos, priors.keypoints_2d[:, 0], priors.mask, ridge)
    kp0 = jnp.clip(priors.keypoints_2d[:, 0] + d_pos @ a.T, 0.0, 1.0)
    return priors.keypoints_2d.at[:, 0].set(kp0)


def _perturb_body(key: jax.Array, priors: Priors, cfg: HindsightConfig):
    noise = cfg.sigma_pose * smooth_noise(
        key, priors.mask, (len(RIGHT_ARM_POSE_ROWS), 3), cfg.knots, cfg.jitter
    )
    noisy = priors.body_pose.at[:, jnp.array(RIGHT_ARM_POSE_ROWS)].add(noise)
    offsets = kin.rest_offsets()
    fk = jax.vmap(kin.retarget, in_axes=(0, 0, None))
    go = priors.global_orient if priors.global_orient is not None else jnp.zeros_like(noisy[:, 0])
    p0, r0 = fk(go, priors.body_pose, offsets)
    p1, r1 = fk(go, noisy, offsets)
    # Apply the chain's change to the stored priors (keeps the subject's own proportions).
    d_rot = rotations.axis_angle_to_matrix(r1) @ jnp.swapaxes(
        rotations.axis_angle_to_matrix(r0), -1, -2
    )
    rot = rotations.matrix_to_axis_angle(d_rot @ rotations.axis_angle_to_matrix(priors.wrist_rot))
    return p1 - p0, rot, noisy


def _perturb_wrist(key: jax.Array, priors: Priors, cfg: HindsightConfig):
    k1, k2 = jax.random.split(key)
    d_pos = cfg.sigma_pos * smooth_noise(k1, priors.mask, (3,), cfg.knots, cfg.jitter)
    d_aa = cfg.sigma_rot * smooth_noise(k2, priors.mask, (3,), cfg.knots, cfg.jitter)
    rot = rotations.matrix_to_axis_angle(
        rotations.axis_angle_to_matrix(d_aa) @ rotations.axis_angle_to_matrix(priors.wrist_rot)
    )
    return d_pos, rot


def resample_to(other: Priors, mask: jax.Array) -> jax.Array:
    """`[T]` indices into `other` that stretch its real frames over the real frames of `mask`."""
    n_self = jnp.maximum(jnp.sum(mask), 1)
    n_other = jnp.maximum(jnp.sum(other.mask), 1)
    t = jnp.minimum(jnp.arange(mask.shape[0]), n_self - 1)
    return jnp.round(t * (n_other - 1) / jnp.maximum(n_self - 1, 1)).astype(int)


def swap_actions(priors: Priors, other: Priors) -> Priors:
    """Action streams (wrist, keypoints, contact, body pose) of `other`, time-resampled."""
    idx = resample_to(other, priors.mask)
    take = lambda x: None if x is None else x[idx]
    return priors.replace(
        wrist_pos=take(other.wrist_pos),
        wrist_rot=take(other.wrist_rot),
        keypoints_2d=take(other.keypoints_2d),
        contact=take(other.contact),
        body_pose=take(other.body_pose) if priors.body_pose is not None else None,
    )


def action_augment(
    key: jax.Array, priors: Priors, other: Priors, cfg: HindsightConfig = HindsightConfig()
) -> Priors:
    """Action-augmented copy of `priors` (same length and mask).

    Args:
      key: PRNG key.
      priors: one padded video `[T, ...]`.
      other: another video of the task `[T', ...]` (any length) for the swap branch; it must
        have the same optional fields and keypoint count as `priors`.
      cfg: strengths.
    """
    k_noise, k_swap = jax.random.split(key)
    if priors.body_pose is not None:
        d_pos, rot, noisy = _perturb_body(k_noise, priors, cfg)
    else:
        (d_pos, rot), noisy = _perturb_wrist(k_noise, priors, cfg), None
    d_pos = d_pos * priors.mask[:, None]
    noised = priors.replace(
        wrist_pos=priors.wrist_pos + d_pos,
        wrist_rot=jnp.where(priors.mask[:, None], rot, priors.wrist_rot),
        keypoints_2d=_shift_keypoint(priors, d_pos, cfg.ridge),
        body_pose=noisy,
    )
    swapped = swap_actions(priors, other)
    use_swap = jax.random.bernoulli(k_swap, cfg.p_swap)
    return jax.tree.map(lambda a, b: jnp.where(use_swap, a, b), swapped, noised)


def object_augment(priors: Priors, other: Priors) -> Priors:
    """`priors` with the object stream replaced by `other`'s first frame, repeated."""
    rep = lambda x: jnp.broadcast_to(x[:1], (priors.length,) + x.shape[1:])
    return priors.replace(
        object_box=rep(other.object_box),
        object_feat=None if priors.object_feat is None else rep(other.object_feat),
    )


def stall_object(
    key: jax.Array, priors: Priors, cfg: HindsightConfig = HindsightConfig()
) -> tuple[Priors, jax.Array]:
    """`(stalled, negative [T])`: `priors` with its object stream held from a frame `s` on, `s`
    uniform over the contact span (first to last frame with `contact > 0.5`; the whole video
    without contact), and the frames whose box then differs from the video's own by more than
    `cfg.stall_change` of the first-to-last box change (L1; real frames only)."""
    box, mask = priors.object_box, priors.mask
    t = jnp.arange(priors.length)
    n = jnp.maximum(jnp.sum(mask), 1)
    touch = (priors.contact > 0.5) & mask
    any_touch = jnp.any(touch)
    lo = jnp.where(any_touch, jnp.argmax(touch), 0)
    hi = jnp.where(any_touch, priors.length - 1 - jnp.argmax(touch[::-1]), n - 1)
    s = lo + jnp.floor(jax.random.uniform(key) * (hi - lo + 1)).astype(lo.dtype)
    held = jnp.minimum(t, s)
    stalled = priors.replace(
        object_box=box[held],
        object_feat=None if priors.object_feat is None else priors.object_feat[held],
    )
    whole = jnp.sum(jnp.abs(box[n - 1] - box[0]))
    apart = jnp.sum(jnp.abs(box[held] - box), axis=-1)
    return stalled, mask & (apart > cfg.stall_change * whole)


def object_negatives(
    key: jax.Array, priors: Priors, other: Priors, cfg: HindsightConfig = HindsightConfig()
) -> tuple[Priors, jax.Array]:
    """`(object_augmented, negative [T])`: with probability `cfg.p_stall` the stalled own object
    stream and its negative frames (`stall_object`), else `object_augment(priors, other)` with
    every real frame a negative."""
    k_use, k_at = jax.random.split(key)
    stalled, neg = stall_object(k_at, priors, cfg)
    use = jax.random.bernoulli(k_use, cfg.p_stall)
    copy = jax.tree.map(lambda a, b: jnp.where(use, a, b), stalled, object_augment(priors, other))
    return copy, jnp.where(use, neg, priors.mask)


def hindsight(
    key: jax.Array, priors: Priors, other: Priors, cfg: HindsightConfig = HindsightConfig()
) -> tuple[Priors, Priors, jax.Array]:
    """`(action_augmented, object_augmented, object_negative [T])` copies of `priors`, using
    `other` where needed (`action_augment`, `object_negatives`; the action copy draws with
    `key` itself, the object copy with `fold_in(key, 1)`, as `train.pair_loss` does)."""
    obj, neg = object_negatives(jax.random.fold_in(key, 1), priors, other, cfg)
    return action_augment(key, priors, other, cfg), obj, neg
