"""The robot's two cameras: the fixed head camera and the per-scene recording camera.

- The *head camera* (a head-mounted RealSense D435-like view behind the arm) is the scene
  camera of the MJCF (`scene_cam`, used for renders); it films the arm from behind, a view no
  human video has. `head_camera()` is it as a `PinholeCamera`.
- The *recording camera* films the robot's executions the way the human videos are filmed:
  a third-person camera in front of the robot, drawn for each scene from the human camera
  distribution (`cia_jax.priors.camera.sample_camera`, looking between the robot origin and
  the layout's target). The rollout observer projects the tcp keypoint and the object box
  through it (`recording_camera(layout)`), unless a camera is passed. The controller reads
  neither camera.

The head camera pose is in the anchor frame (x forward, y left, z up, metres) with MuJoCo's camera
convention: it looks along its -z axis, x is image right, y is image up. `CAMERA_ROT` holds the
camera axes as columns. The same pose and vertical field of view are written into the MJCF as
camera `scene_cam`, so renders and `project(points)` (no camera given) agree.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics import rotations
from cia_jax.priors.camera import PinholeCamera, project_points, sample_camera

WIDTH, HEIGHT = 640, 480  # pixels
FOVY_DEG = 58.0  # D435 colour stream, vertical


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera rotation `[3, 3]` (columns: x right, y up, z backward, MuJoCo's convention)
    looking from eye to target: `rotations.look_at`'s rows with y and z negated, float64."""
    rows = rotations.look_at(
        np.asarray(eye, float), np.asarray(target, float), np.asarray(up, float), np
    )
    return np.stack([rows[0], -rows[1], -rows[2]], axis=1)


CAMERA_POS = np.array([-0.05, 0.05, 0.72])
CAMERA_ROT = look_at(CAMERA_POS, np.array([0.32, -0.22, -0.05]))
FOCAL_PX = 0.5 * HEIGHT / np.tan(0.5 * np.deg2rad(FOVY_DEG))


RECORDING_SEED = 17  # base seed of the per-scene recording cameras


def head_camera() -> PinholeCamera:
    """The fixed head camera as a `PinholeCamera` (MuJoCo's -z view axis and y up turned into
    the z forward, y down rows of `world_to_cam`)."""
    rows = np.stack([CAMERA_ROT[:, 0], -CAMERA_ROT[:, 1], -CAMERA_ROT[:, 2]])
    f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))
    return PinholeCamera(
        eye=f32(CAMERA_POS),
        world_to_cam=f32(rows),
        focal=f32([FOCAL_PX / WIDTH, FOCAL_PX / HEIGHT]),
        center=f32([0.5, 0.5]),
    )


def scene_key(layout) -> jax.Array:
    """A PRNG key that depends only on the layout's target (pure, traceable): the same scene
    gets the same recording camera in the host's rollouts and on the simulated robot."""
    bits = jax.lax.bitcast_convert_type(jnp.asarray(layout.target, jnp.float32), jnp.uint32)
    mixed = bits[0] ^ (bits[1] * jnp.uint32(0x9E3779B1)) ^ (bits[2] * jnp.uint32(0x85EBCA77))
    return jax.random.fold_in(jax.random.PRNGKey(RECORDING_SEED), mixed)


def recording_camera(layout) -> PinholeCamera:
    """The scene's recording camera: drawn from the human camera distribution with a key of
    the layout (`scene_key`), looking between the robot origin and `layout.target` as the
    human cameras look between the pelvis and the object. vmap it over a batch of layouts."""
    keys = jax.random.split(scene_key(layout), 5)
    return sample_camera(keys, jnp.asarray(layout.target, jnp.float32))


def project(points: jax.Array, cam: PinholeCamera | None = None) -> jax.Array:
    """Projects anchor-frame points to normalised image coordinates, clipped to [0, 1].

    Args:
      points: `[..., 3]` metres in the anchor frame.
      cam: the camera (`recording_camera(layout)`, a calibrated one); None: the head camera.

    Returns:
      `[..., 2]` (u right, v down), normalised by image width and height, clipped to [0, 1].
    """
    cam = head_camera() if cam is None else cam
    cam = jax.tree_util.tree_map(lambda x: jnp.asarray(x, points.dtype), cam)
    return jnp.clip(project_points(cam, points), 0.0, 1.0)


def box_of(points: jax.Array, cam: PinholeCamera | None = None) -> jax.Array:
    """Image box `[4]` (x1, y1, x2, y2 in [0, 1]) enclosing the projections of `points [N, 3]`."""
    uv = project(points, cam)
    return jnp.concatenate([uv.min(axis=0), uv.max(axis=0)])
