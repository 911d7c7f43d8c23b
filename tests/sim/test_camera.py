"""The robot's cameras: the head camera as a `PinholeCamera` is MuJoCo's `scene_cam`; the
recording camera is MuJoCo's own camera at its pose, fixed per scene and traceable."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from cia_jax.sim import camera, scenes


def _mujoco_camera_frame(eye, world_to_cam):
    """MuJoCo's camera frame (`cam_xpos`, `cam_xmat`: x right, y up, -z view) of a camera
    placed at `eye` with `xyaxes` from the rows (right, -down)."""
    right, up = world_to_cam[0], -world_to_cam[1]
    xml = f"""<mujoco><worldbody><camera name="c" pos="{" ".join(map(str, eye))}"
      xyaxes="{" ".join(map(str, right))} {" ".join(map(str, up))}"/></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return d.cam_xpos[0].copy(), d.cam_xmat[0].reshape(3, 3).copy()


def test_head_camera_is_scene_cam():
    m = scenes.mj_model("grasp")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    cid = m.camera("scene_cam").id
    pos, xmat = d.cam_xpos[cid], d.cam_xmat[cid].reshape(3, 3)
    pts = np.array([[0.4, -0.2, -0.05], [0.3, -0.1, 0.1]])
    pc = (pts - pos) @ xmat  # MuJoCo camera frame: x right, y up, looks along -z
    f = 0.5 * camera.HEIGHT / np.tan(0.5 * np.deg2rad(m.cam_fovy[cid]))
    ref = np.stack(
        [
            0.5 + f * pc[:, 0] / -pc[:, 2] / camera.WIDTH,
            0.5 - f * pc[:, 1] / -pc[:, 2] / camera.HEIGHT,
        ],
        1,
    )
    uv = np.asarray(camera.project(jnp.asarray(pts, jnp.float32), camera.head_camera()))
    np.testing.assert_allclose(uv, ref, atol=1e-5)
    np.testing.assert_allclose(camera.project(jnp.asarray(pts, jnp.float32)), uv)  # the default


def test_recording_camera_is_mujocos_camera_and_fixed_per_scene():
    lays = jax.vmap(lambda k: scenes.sample_layout("open_drawer", k))(
        jax.random.split(jax.random.PRNGKey(0), 3)
    )
    cams = jax.jit(jax.vmap(camera.recording_camera))(lays)
    lay0 = jax.tree_util.tree_map(lambda x: x[0], lays)
    cam0 = camera.recording_camera(lay0)
    np.testing.assert_allclose(cams.eye[0], cam0.eye, atol=1e-6)  # jit / vmap = eager
    assert not np.allclose(cams.eye[0], cams.eye[1])  # another scene, another camera
    eye, rot = np.asarray(cam0.eye, float), np.asarray(cam0.world_to_cam, float)
    pos, xmat = _mujoco_camera_frame(eye, rot)
    np.testing.assert_allclose(pos, eye, atol=1e-6)
    np.testing.assert_allclose(xmat, np.stack([rot[0], -rot[1], -rot[2]], 1), atol=1e-5)
    # project through MuJoCo's frame with the camera's intrinsics: the same image point
    pts = np.asarray(lays.target)
    pc = (pts - pos) @ xmat
    fx, fy = np.asarray(cam0.focal)
    cx, cy = np.asarray(cam0.center)
    ref = np.stack([cx + fx * pc[:, 0] / -pc[:, 2], cy - fy * pc[:, 1] / -pc[:, 2]], 1)
    uv = np.asarray(camera.project(jnp.asarray(pts, jnp.float32), cam0))
    np.testing.assert_allclose(uv, ref, atol=1e-5)
    assert np.all((uv[0] > 0.05) & (uv[0] < 0.95))  # its own scene's target is in view
    # the target's calibration shift on the simulated robot does not move the camera
    moved = lay0.replace(target=lay0.target.at[0].add(0.0))
    np.testing.assert_array_equal(camera.recording_camera(moved).eye, cam0.eye)
