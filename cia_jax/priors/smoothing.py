"""Savitzky-Golay smoothing in JAX (Sec. 3.1), equal to `scipy.signal.savgol_filter(mode="interp")`.

The filter is linear, so it is written as one small hat matrix built once in numpy from
`(window_length, polyorder)`: inside, each sample is the central least-squares row applied to
its centred window, and each edge sample (the first and last `window_length // 2`) is the value
of the polynomial fitted to the first / last `window_length` samples, as scipy's "interp" mode
does. `savgol_smooth_padded` does this for the first `length` samples of a padded array,
`length` possibly traced (one window gathered per sample at a clipped start), so videos of any
length share one compiled function; `savgol_smooth` is it with `length` the whole axis.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np


@functools.lru_cache(maxsize=64)
def _projection(window_length: int, polyorder: int) -> np.ndarray:
    """`[W, W]` hat matrix: row r gives the fitted polynomial's value at sample r of a window."""
    t = np.arange(window_length, dtype=np.float64) - (window_length - 1) / 2.0
    vander = np.vander(t / max(1.0, (window_length - 1) / 2.0), polyorder + 1, increasing=True)
    return vander @ np.linalg.pinv(vander)


def savgol_smooth(x: jax.Array, window_length: int, polyorder: int, axis: int = 0) -> jax.Array:
    """Savitzky-Golay filter along `axis`; equals scipy's `savgol_filter(..., mode="interp")`.

    Args:
      x: array of any shape; the filtered axis needs at least `window_length` samples.
      window_length: odd window length (static).
      polyorder: polynomial order, `< window_length` (static).
      axis: axis to filter (static).

    Returns:
      The smoothed array, same shape and dtype as `x`.
    """
    _check(window_length, polyorder)
    n = x.shape[axis]
    if n < window_length:
        raise ValueError(
            f"savgol_smooth: axis {axis} has {n} samples, fewer than window_length {window_length}"
        )
    y = savgol_smooth_padded(jnp.moveaxis(x, axis, 0), n, window_length, polyorder)
    return jnp.moveaxis(y, 0, axis)


def _check(window_length: int, polyorder: int) -> None:
    if window_length % 2 != 1 or window_length < 1:
        raise ValueError(
            f"savgol_smooth: window_length must be a positive odd int, got {window_length}"
        )
    if not 0 <= polyorder < window_length:
        raise ValueError(
            f"savgol_smooth: polyorder must be in [0, window_length), got {polyorder} for {window_length}"
        )


def savgol_smooth_padded(
    x: jax.Array, length: jax.Array, window_length: int, polyorder: int
) -> jax.Array:
    """`savgol_smooth(x[:length], ...)` along axis 0 of a padded `x [T, ...]`, `length` traced.

    Samples at and after `length` come back as they were. `length` must be at least
    `window_length` (the caller's guarantee: under `jit` it cannot be checked); `T` too.

    Args:
      x: `[T, ...]` samples, the first `length` of them valid.
      length: number of valid samples (int scalar, may be traced).
      window_length: odd window length (static).
      polyorder: polynomial order, `< window_length` (static).
    """
    _check(window_length, polyorder)
    n = x.shape[0]
    if n < window_length:
        raise ValueError(
            f"savgol_smooth_padded: axis 0 has {n} samples, fewer than window_length {window_length}"
        )
    hat = jnp.asarray(_projection(window_length, polyorder), x.dtype)
    half = window_length // 2
    i = jnp.arange(n)
    # Window start of every output sample: centred inside, clamped at both ends of the valid
    # part; the hat row is the sample's place in its window (half inside, 0..half-1 at the
    # head, half+1.. at the tail), as in scipy's "interp" mode.
    start = jnp.clip(i - half, 0, jnp.maximum(length - window_length, 0))
    rows = hat[jnp.clip(i - start, 0, window_length - 1)]  # [T, W]
    windows = x[start[:, None] + jnp.arange(window_length)[None, :]]  # [T, W, ...]
    y = jnp.einsum("tw,tw...->t...", rows, windows)
    keep = (i < length).reshape((n,) + (1,) * (x.ndim - 1))
    return jnp.where(keep, y, x)


@functools.partial(jax.jit, static_argnames=("window_length", "polyorder"))
def smooth_priors_arrays(
    arrays: dict, window_length: int = 9, polyorder: int = 2, length: jax.Array | None = None
) -> dict:
    """Smooths the per-frame prior streams of one video along time (Sec. 3.1).

    Smooths `wrist_pos`, `wrist_rot`, `keypoints_2d`, `contact` and `object_box`; `contact`
    is clipped back to [0, 1] and the box re-ordered so that x1 <= x2, y1 <= y2 and clipped to
    [0, 1] (smoothing a step can overshoot; these are properties of the filter's output, not
    of the input data, which is validated before and after). With `length` (traced) the
    arrays are padded along time and only their first `length` frames are filtered
    (`savgol_smooth_padded`): one compilation for every video length.
    """
    out = dict(arrays)
    for key in ("wrist_pos", "wrist_rot", "keypoints_2d", "object_box", "contact"):
        if key in arrays:
            if length is None:
                out[key] = savgol_smooth(arrays[key], window_length, polyorder, axis=0)
            else:
                out[key] = savgol_smooth_padded(arrays[key], length, window_length, polyorder)
    if "contact" in out:
        out["contact"] = jnp.clip(out["contact"], 0.0, 1.0)
    if "keypoints_2d" in out:
        out["keypoints_2d"] = jnp.clip(out["keypoints_2d"], 0.0, 1.0)
    if "object_box" in out:
        b = jnp.clip(out["object_box"], 0.0, 1.0)
        lo = jnp.minimum(b[:, :2], b[:, 2:])
        hi = jnp.maximum(b[:, :2], b[:, 2:])
        out["object_box"] = jnp.concatenate([lo, hi], axis=1)
    return out
