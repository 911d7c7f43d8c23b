"""The demonstration camera: projection against an independent numpy pinhole, the camera
distribution, the calibrated camera of the real arm."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.priors import camera


def _np_look_at(eye, look):
    """World-to-camera rows (x right, y down, z forward), written out independently."""
    fwd = (look - eye) / np.linalg.norm(look - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(fwd, right), fwd])


def test_sample_camera_matches_numpy_pinhole_and_its_ranges():
    target = np.array([0.45, -0.2, 0.05], np.float32)
    keys = jax.random.split(jax.random.PRNGKey(3), 5)
    cam = jax.jit(camera.sample_camera)(keys, jnp.asarray(target))
    eye, look = np.asarray(cam.eye, float), 0.5 * target + np.array([0.0, 0.0, 0.1])
    r = camera.CAMERA_RANGES
    off = eye - look
    dist, el = np.linalg.norm(off), np.arcsin(off[2] / np.linalg.norm(off))
    az = np.arctan2(off[1], off[0])
    assert (
        r["distance"][0] <= dist <= r["distance"][1]
        and r["elevation"][0] <= el <= r["elevation"][1]
    )
    assert r["azimuth"][0] <= az <= r["azimuth"][1] and eye[0] > target[0]  # in front of the anchor
    rot = _np_look_at(eye, look)
    np.testing.assert_allclose(np.asarray(cam.world_to_cam), rot, atol=1e-5)
    pts = np.array([[0.4, -0.2, 0.0], [0.2, 0.1, 0.3], [0.6, -0.35, -0.1]])
    pc = (pts - eye) @ rot.T
    ref = pc[:, :2] / pc[:, 2:3] * np.asarray(cam.focal) + np.asarray(cam.center)
    uv = np.asarray(jax.jit(camera.project_points)(cam, jnp.asarray(pts, jnp.float32)))
    np.testing.assert_allclose(uv, ref, atol=1e-5)
    assert np.all((uv > 0.0) & (uv < 1.0))  # the workspace is in view
    # the look-at point projects to the principal point
    np.testing.assert_allclose(
        camera.project_points(cam, jnp.asarray(look, jnp.float32)), cam.center, atol=1e-5
    )


def test_from_calibration_is_the_pixel_projection_normalised():
    eye = np.array([1.8, 0.3, 1.1])
    rot = _np_look_at(eye, np.array([0.3, -0.1, 0.1]))
    fx, fy, cx, cy, w, h = 610.0, 605.0, 318.0, 243.0, 640, 480
    cam = camera.from_calibration(eye, rot, fx, fy, cx, cy, w, h)
    pts = np.array([[0.4, -0.2, 0.0], [0.3, 0.05, 0.2]])
    pc = (pts - eye) @ rot.T
    px = np.stack([fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy], 1)
    uv = np.asarray(camera.project_points(cam, jnp.asarray(pts, jnp.float32)))
    np.testing.assert_allclose(uv * [w, h], px, atol=1e-2)  # pixels
    with pytest.raises(ValueError, match="not a rotation"):
        camera.from_calibration(eye, 2 * rot, fx, fy, cx, cy, w, h)
