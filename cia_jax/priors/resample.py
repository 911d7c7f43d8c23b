"""Priors resampled from one frame rate to another, so both embodiments are embedded alike.

The IAAformer reads per-frame quantities whose meaning depends on the frame rate: the wrist
velocity is a displacement per frame, and a receptive field of `window` frames spans
`window / fps` seconds. Human videos run at 30 fps (`priors.synthetic.FPS`); a robot execution
is one row per plan step (12.5 Hz with the default 20 substeps of 4 ms). Embedded as they are,
the same motion gives a robot velocity 2.4 times the human one. `resample_rate` puts one video
on the other's clock (linear interpolation; pure, jit- and vmap-able; the output length is
static).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.priors.format import Priors


def resampled_length(length: int, src_hz: float, dst_hz: float) -> int:
    """Frames of a `length`-frame video at `src_hz` resampled to `dst_hz` (same duration)."""
    return int(np.floor((length - 1) * dst_hz / src_hz + 1e-6)) + 1


def resample_rate(priors: Priors, src_hz: float, dst_hz: float) -> Priors:
    """One video `[T, ...]` (padded or not) at `src_hz` resampled to `dst_hz`.

    Frame `j` of the output is at time `j / dst_hz`, linearly interpolated between the two
    source frames around it (axis-angle rotations too: the priors' rotations are unwrapped in
    time, so neighbouring frames are close and the chord is the arc to first order); `phase`
    takes the nearer frame. Frames past the last real source frame are padding (mask False,
    the last real frame repeated, as `format.pad_priors` pads).

    Args:
      priors: one video, `[T, ...]` fields; `mask` marks its real frames (a prefix).
      src_hz, dst_hz: its frame rate and the wanted one (Python floats, static).

    Returns:
      `Priors` of `resampled_length(T, src_hz, dst_hz)` frames.
    """
    n = resampled_length(priors.length, src_hz, dst_hz)
    last = jnp.sum(priors.mask.astype(jnp.int32)) - 1
    t = jnp.arange(n, dtype=jnp.float32) * jnp.float32(src_hz / dst_hz)
    mask = t <= last.astype(jnp.float32) + 1e-3
    t = jnp.minimum(t, last.astype(jnp.float32))
    i0 = jnp.clip(jnp.floor(t).astype(jnp.int32), 0, jnp.maximum(last, 0))
    i1 = jnp.minimum(i0 + 1, jnp.maximum(last, 0))
    w = t - i0.astype(jnp.float32)

    def lerp(x):
        if x is None:
            return None
        ww = w.reshape((n,) + (1,) * (x.ndim - 1)).astype(x.dtype)
        return x[i0] * (1 - ww) + x[i1] * ww

    phase = None
    if priors.phase is not None:
        phase = jnp.where(w < 0.5, priors.phase[i0], priors.phase[i1])
        phase = jnp.where(mask, phase, -1)
    return Priors(
        wrist_pos=lerp(priors.wrist_pos),
        wrist_rot=lerp(priors.wrist_rot),
        keypoints_2d=lerp(priors.keypoints_2d),
        contact=lerp(priors.contact),
        object_box=lerp(priors.object_box),
        mask=mask,
        object_feat=lerp(priors.object_feat),
        body_pose=lerp(priors.body_pose),
        global_orient=lerp(priors.global_orient),
        phase=phase,
    )


def resample_batch(priors: Priors, src_hz: float, dst_hz: float) -> Priors:
    """`resample_rate` over a padded batch `[B, T, ...]`."""
    return jax.vmap(lambda p: resample_rate(p, src_hz, dst_hz))(priors)
