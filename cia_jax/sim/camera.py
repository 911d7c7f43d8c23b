"""The fixed scene camera (a head-mounted RealSense D435-like view) and its pinhole projection.

The camera pose is in the anchor frame (x forward, y left, z up, metres) with MuJoCo's camera
convention: it looks along its -z axis, x is image right, y is image up. `CAMERA_ROT` holds the
camera axes as columns. The same pose and vertical field of view are written into the MJCF as
camera `scene_cam`, so renders and projected priors agree.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

WIDTH, HEIGHT = 640, 480  # pixels
FOVY_DEG = 58.0  # D435 colour stream, vertical


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera rotation `[3, 3]` (columns: x right, y up, z backward) looking from eye to target."""
    back = np.asarray(eye, float) - np.asarray(target, float)
    back /= np.linalg.norm(back)
    right = np.cross(np.asarray(up, float), back)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(back, right), back], axis=1)


CAMERA_POS = np.array([-0.05, 0.05, 0.72])
CAMERA_ROT = look_at(CAMERA_POS, np.array([0.32, -0.22, -0.05]))
FOCAL_PX = 0.5 * HEIGHT / np.tan(0.5 * np.deg2rad(FOVY_DEG))


def project(
    points: jax.Array,
    cam_pos: jax.Array | None = None,
    cam_rot: jax.Array | None = None,
) -> jax.Array:
    """Projects anchor-frame points to normalised image coordinates, clipped to [0, 1].

    Args:
      points: `[..., 3]` metres in the anchor frame.
      cam_pos: optional `[3]` camera position (defaults to `CAMERA_POS`; the simulated robot
        passes a perturbed one to model calibration error).
      cam_rot: optional `[3, 3]` camera rotation (defaults to `CAMERA_ROT`).

    Returns:
      `[..., 2]` (u right, v down), normalised by image width and height, clipped to [0, 1].
    """
    pos = jnp.asarray(CAMERA_POS if cam_pos is None else cam_pos, points.dtype)
    rot = jnp.asarray(CAMERA_ROT if cam_rot is None else cam_rot, points.dtype)
    pc = (points - pos) @ rot  # camera-frame coordinates
    depth = jnp.maximum(-pc[..., 2], 1e-3)
    u = 0.5 + FOCAL_PX * pc[..., 0] / depth / WIDTH
    v = 0.5 - FOCAL_PX * pc[..., 1] / depth / HEIGHT
    return jnp.clip(jnp.stack([u, v], axis=-1), 0.0, 1.0)


def box_of(points: jax.Array, cam_pos=None, cam_rot=None) -> jax.Array:
    """Image box `[4]` (x1, y1, x2, y2 in [0, 1]) enclosing the projections of `points [N, 3]`."""
    uv = project(points, cam_pos, cam_rot)
    return jnp.concatenate([uv.min(axis=0), uv.max(axis=0)])
