"""Test fixture: a reach-close-lift trajectory family parameterised by a target point.

Written in numpy (float64) from a plain description of a grasp, independent of the library:
the wrist starts near the body, moves with a minimum-jerk profile to the target (approaching
from above), the contact state steps 0 -> 1 on arrival, then the wrist lifts. Positions are
in the anchor frame (metres); the rotation turns slowly; a small smooth perturbation on every channel.
"""

from __future__ import annotations

import numpy as np


def min_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def reach_close_lift(n: int, seed: int, lengths=(60, 120), target_box=None):
    """Returns `(videos, targets)`: a list of `[T, 7]` float64 arrays of varying T, `[n, 3]` targets."""
    rng = np.random.default_rng(seed)
    lo, hi = target_box if target_box is not None else ((0.30, -0.35, -0.10), (0.45, -0.12, 0.0))
    targets = rng.uniform(lo, hi, size=(n, 3))
    videos = []
    for p in targets:
        t_len = int(rng.integers(lengths[0], lengths[1] + 1))
        t = np.linspace(0.0, 1.0, t_len)
        t_c = rng.uniform(0.45, 0.6)
        start = np.array([0.10, -0.20, -0.25]) + rng.normal(0, 0.01, 3)
        above = p + np.array([0.0, 0.0, 0.05])
        lift = rng.uniform(0.10, 0.16)
        pos = np.zeros((t_len, 3))
        s1 = t / t_c
        # reach: horizontal min-jerk to the target, vertical to 5 cm above, then descend
        pos[:] = start + min_jerk(s1)[:, None] * (above - start)
        desc = min_jerk((t - 0.75 * t_c) / (0.25 * t_c))[:, None]
        pos = pos + desc * (p - above) * (t <= t_c)[:, None]
        after = t > t_c
        up = min_jerk((t - t_c) / (1.0 - t_c))[:, None] * np.array([0.0, 0.0, lift])
        pos[after] = p + up[after]
        rot = np.stack([np.full(t_len, 1.2), 0.3 * min_jerk(s1), -0.2 + 0.1 * t], axis=1)
        grip = (t >= t_c).astype(float)
        traj = np.concatenate([pos, rot, grip[:, None]], axis=1)
        # smooth (low-frequency) perturbation, as left by Savitzky-Golay smoothing of a pose track
        freq = rng.uniform(0.5, 2.0, (1, 6))
        phase = rng.uniform(0, 2 * np.pi, (1, 6))
        traj[:, :6] += 0.003 * np.sin(2 * np.pi * freq * t[:, None] + phase)
        videos.append(traj)
    return videos, targets


def resample_np(x: np.ndarray, steps: int) -> np.ndarray:
    """Reference linear resampling of `[T, D]` to `[steps, D]` with numpy.interp."""
    t_len = x.shape[0]
    src = np.arange(t_len, dtype=float)
    dst = np.linspace(0.0, t_len - 1.0, steps)
    return np.stack([np.interp(dst, src, x[:, d]) for d in range(x.shape[1])], axis=1)


def dataset(n: int, seed: int, steps: int = 64):
    """`[n, steps, 7]` float32 training set and `[n, 3]` targets."""
    videos, targets = reach_close_lift(n, seed)
    return np.stack([resample_np(v, steps) for v in videos]).astype(np.float32), targets
