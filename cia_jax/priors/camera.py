"""The third-person camera that films a demonstration, and its pinhole projection.

One camera model for both embodiments: the synthetic generator films every human video with a
camera drawn here (`sample_camera`), and the robot's executions are filmed by a *recording
camera* drawn from the same distribution for each scene (`cia_jax.sim.camera.recording_camera`)
or, on the real arm, by a calibrated external camera (`from_calibration`). The controller
never reads this camera.

Conventions: anchor frame (x forward, y left, z up, metres); `world_to_cam` rows are the
camera axes x right, y down, z forward (`cia_jax.kinematics.rotations.look_at`); image
coordinates are normalised, u right and v down, `[0, 1]` inside the image
(`priors.kinematics.project`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from cia_jax.kinematics import rotations
from cia_jax.priors import kinematics as kin

# The human camera distribution (`synthetic._render`): azimuth about the anchor's +x (in front
# of the person), elevation above the horizon, distance from the look-at point (radians,
# radians, metres), focal length in image-size units, std of the principal-point offset.
CAMERA_RANGES = {
    "azimuth": (-1.0, 1.0),
    "elevation": (0.1, 0.6),
    "distance": (1.6, 2.4),
    "focal": (0.9, 1.2),
    "center_std": 0.01,
}


@struct.dataclass
class PinholeCamera:
    """A pinhole camera (or a batch of them, with leading axes).

    Attributes:
      eye: `[3]` optical centre, anchor frame, metres.
      world_to_cam: `[3, 3]` rows: camera x right, y down, z forward, in the anchor frame.
      focal: `[2]` focal lengths in normalised image units (pixels / image width, height).
      center: `[2]` principal point, normalised.
    """

    eye: jax.Array
    world_to_cam: jax.Array
    focal: jax.Array
    center: jax.Array


def look_point(target: jax.Array) -> jax.Array:
    """`[3]` where the camera looks: midway between the anchor and the target, 10 cm up."""
    return 0.5 * target + jnp.array([0.0, 0.0, 0.1], target.dtype)


def sample_camera(keys: jax.Array, target: jax.Array) -> PinholeCamera:
    """A camera in front of the anchor, looking between it and `target` (pure).

    Args:
      keys: `[5, 2]` PRNG keys (azimuth, elevation, distance, focal, principal point); the
        synthetic generator passes its own, so its videos stay as they were.
      target: `[3]` the object point the hand acts on, anchor frame.
    """
    r = CAMERA_RANGES
    u = lambda k, lo_hi: jax.random.uniform(k, (), minval=lo_hi[0], maxval=lo_hi[1])
    az, el, dist = u(keys[0], r["azimuth"]), u(keys[1], r["elevation"]), u(keys[2], r["distance"])
    look = look_point(target)
    eye = look + dist * jnp.array(
        [jnp.cos(el) * jnp.cos(az), jnp.cos(el) * jnp.sin(az), jnp.sin(el)]
    )
    focal = jnp.full(2, 1.0) * u(keys[3], r["focal"])
    center = 0.5 + jax.random.normal(keys[4], (2,)) * r["center_std"]
    return PinholeCamera(
        eye, rotations.look_at(eye, look, jnp.array([0.0, 0.0, 1.0])), focal, center
    )


def project_points(cam: PinholeCamera, points: jax.Array) -> jax.Array:
    """`[..., 2]` normalised image coordinates (unclipped) of anchor-frame `points [..., 3]`."""
    pc = (points - cam.eye) @ cam.world_to_cam.T
    return kin.project(pc, cam.focal, cam.center)


def from_calibration(eye, world_to_cam, fx, fy, cx, cy, width, height) -> PinholeCamera:
    """A `PinholeCamera` from a calibrated camera (host side, numpy inputs).

    Args:
      eye: `[3]` optical centre in the anchor frame, metres.
      world_to_cam: `[3, 3]` rotation, rows the camera's x right, y down, z forward (OpenCV
        convention) in the anchor frame; checked to be a rotation.
      fx, fy, cx, cy: intrinsics in pixels; width, height: image size in pixels.
    """
    rot = np.asarray(world_to_cam, np.float64).reshape(3, 3)
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) < 0:
        raise ValueError("camera calibration: world_to_cam is not a rotation matrix")
    f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))
    return PinholeCamera(
        eye=f32(np.asarray(eye, float).reshape(3)),
        world_to_cam=f32(rot),
        focal=f32([fx / width, fy / height]),
        center=f32([cx / width, cy / height]),
    )
