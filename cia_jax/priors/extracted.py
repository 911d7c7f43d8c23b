"""Loader for real extracted priors: SMPL-X parameters, boxes and contact -> priors file keys.

The input is what an extraction pipeline (OSX / Grounding DINO / a hand-contact detector,
Sec. 3.1) writes per video, one `.npz` holding:

| key | shape | meaning |
| --- | --- | --- |
| `global_orient` | `[T,3]` | SMPL-X root rotation in the camera frame, axis-angle |
| `body_pose` | `[T,21,3]` | SMPL-X body pose, axis-angle |
| `transl` | `[T,3]`, optional | root translation in the camera frame, metres |
| `object_box` | `[T,4]` | object box x1,y1,x2,y2 normalised |
| `contact` | `[T]` | hand-object contact in [0,1] |
| `focal`, `center` | `[2]`, optional | pinhole intrinsics, normalised (default 1.0 and 0.5) |
| `height` | scalar, optional | body height in metres (default 1.7) |
| `object_feat`, `phase`, `task`, `source`, `fps` | optional | passed through |

The derived keys (`wrist_pos`, `wrist_rot`, `keypoints_2d`) come from the kinematic chain:
retargeting with the root rotation zeroed (Sec. 3.1) and pinhole projection of the joints.
Without `transl`, 2D keypoints are projected with the pelvis at 2.5 m in front of the camera.
The derived streams are Savitzky-Golay smoothed as in Sec. 3.1.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics import rotations
from cia_jax.priors import kinematics as kin
from cia_jax.priors.format import META, Priors, PriorsError, priors_from_arrays, read_npz
from cia_jax.priors.smoothing import smooth_priors_arrays

_KEYPOINT_ORDER = np.array([21] + [j for j in range(22) if j != 21])


@jax.jit
def _derive(global_orient, body_pose, transl, offsets, focal, center):
    wrist_pos, wrist_rot = jax.vmap(kin.retarget, in_axes=(0, 0, None))(
        global_orient, body_pose, offsets
    )
    joints = jax.vmap(lambda go, bp, tr: kin.forward_kinematics(go, bp, offsets, tr)[0])(
        global_orient, body_pose, transl
    )
    kp = kin.project(joints, focal, center)[:, _KEYPOINT_ORDER]
    return wrist_pos, rotations.unwrap_axis_angle(wrist_rot), kp


def _check(arrays: dict, where: str, key: str, shape: tuple) -> np.ndarray:
    if key not in arrays:
        raise PriorsError(f"{where}: key '{key}': missing")
    a = np.asarray(arrays[key])
    if not np.issubdtype(a.dtype, np.floating):
        raise PriorsError(f"{where}: key '{key}': dtype {a.dtype}, expected a float dtype")
    if a.shape[1:] != shape[1:] or a.ndim != len(shape):
        raise PriorsError(f"{where}: key '{key}': shape {list(a.shape)}, expected {list(shape)}")
    if a.shape and a.shape[0] == 0:
        raise PriorsError(f"{where}: key '{key}': empty sequence (T = 0)")
    if not np.all(np.isfinite(a)):
        raise PriorsError(f"{where}: key '{key}': non-finite value (NaN or inf)")
    return a.astype(np.float32)


def load_extracted(
    path: str | os.PathLike, window_length: int = 9, polyorder: int = 2
) -> tuple[Priors, dict]:
    """Loads one extracted-SMPL-X file and returns validated `(Priors, meta)`.

    Raises:
      PriorsError: one line naming the file and key, for any contract violation.
    """
    where = str(Path(path))
    arrays = read_npz(path)
    go = _check(arrays, where, "global_orient", ("T", 3))
    t = go.shape[0]
    bp = _check(arrays, where, "body_pose", (t, 21, 3))
    if bp.shape[0] != t:
        raise PriorsError(
            f"{where}: key 'body_pose': length {bp.shape[0]} differs from global_orient length {t}"
        )
    if "transl" in arrays:
        tr = _check(arrays, where, "transl", (t, 3))
        if tr.shape[0] != t:
            raise PriorsError(
                f"{where}: key 'transl': length {tr.shape[0]} differs from global_orient length {t}"
            )
    else:
        tr = np.tile(np.array([0.0, 0.0, 2.5], np.float32), (t, 1))
    focal = _check(arrays, where, "focal", (2,)) if "focal" in arrays else np.ones(2, np.float32)
    center = (
        _check(arrays, where, "center", (2,)) if "center" in arrays else np.full(2, 0.5, np.float32)
    )
    height = float(arrays["height"]) if "height" in arrays else 1.7
    if not 1.0 <= height <= 2.3:
        raise PriorsError(
            f"{where}: key 'height': {height} m is not a plausible body height (1.0-2.3)"
        )
    if t < window_length:
        raise PriorsError(
            f"{where}: key 'global_orient': {t} frames, fewer than the smoothing window {window_length}"
        )
    wp, wr, kp = _derive(
        jnp.asarray(go), jnp.asarray(bp), jnp.asarray(tr), kin.rest_offsets(height), focal, center
    )
    derived = {"wrist_pos": wp, "wrist_rot": wr, "keypoints_2d": jnp.clip(kp, 0.0, 1.0)}
    for key in ("object_box", "contact"):
        if key not in arrays:
            raise PriorsError(f"{where}: key '{key}': missing")
        derived[key] = arrays[key]
    out = {k: np.asarray(v) for k, v in derived.items()}
    # Validate the raw detector streams before smoothing so that bad input is refused, not smoothed away.
    from cia_jax.priors.format import validate_arrays

    validate_arrays(
        {**out, **{k: arrays[k] for k in ("object_feat", "phase") if k in arrays}}, where
    )
    out = {
        k: np.asarray(v)
        for k, v in smooth_priors_arrays(
            {k: jnp.asarray(v, jnp.float32) for k, v in out.items()}, window_length, polyorder
        ).items()
    }
    out["body_pose"], out["global_orient"] = bp, go
    for key in ("object_feat", "phase"):
        if key in arrays:
            out[key] = arrays[key]
    meta = {k: arrays[k].item() for k in META if k in arrays}
    return priors_from_arrays(out, where), meta
