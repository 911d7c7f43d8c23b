"""Layouts, layout application, domain randomisation, camera and success detectors (no physics)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from cia_jax.sim import camera, randomize, scenes, success
from cia_jax.tasks import LAYOUT_RANGES, TASKS, wipe


@pytest.mark.parametrize("task", TASKS)
def test_sample_layout_is_pure_vmappable_and_in_range(task):
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    lays = jax.jit(jax.vmap(lambda k: scenes.sample_layout(task, k)))(keys)
    again = jax.vmap(lambda k: scenes.sample_layout(task, k))(keys)
    np.testing.assert_allclose(lays.target, again.target, atol=1e-6)
    r = LAYOUT_RANGES[task]
    t = np.asarray(lays.target)
    assert np.all(np.isfinite(t))
    if task == "grasp":
        assert np.all((t[:, 0] >= r["object_x"][0]) & (t[:, 0] <= r["object_x"][1]))
        np.testing.assert_allclose(t[:, 2], np.asarray(lays.table_z + lays.half), atol=1e-6)
        assert set(np.asarray(lays.shape).tolist()) == {0, 1, 2}
    elif task in ("open_drawer", "close_drawer"):
        assert np.all((t[:, 1] >= r["handle_y"][0]) & (t[:, 1] <= r["handle_y"][1]))
        assert set(np.asarray(lays.size_id).tolist()) == {0, 1}
    elif task == "open_fridge":
        assert np.all((t[:, 0] >= r["handle_x"][0]) & (t[:, 0] <= r["handle_x"][1]))
    elif task == "close_fridge":  # handle of the opened door: closer to the robot
        assert np.all(t[:, 0] < r["handle_x"][0])
        closed = jax.vmap(lambda lay_: scenes.closed_handle_pos(task, lay_))(lays)
        assert np.all(
            (closed[:, 0] >= r["handle_x"][0] - 1e-6) & (closed[:, 0] <= r["handle_x"][1] + 1e-6)
        )
    else:
        m = np.asarray(lays.marks)
        assert np.all(np.abs(m[:, :, 1] - t[:, None, 1]) <= np.asarray(lays.stroke)[:, None] + 1e-6)


@pytest.mark.parametrize("task", TASKS)
def test_apply_layout_places_the_contact_target(task):
    lay = scenes.sample_layout(task, jax.random.PRNGKey(5))
    mx, qpos = jax.jit(lambda lay_: scenes.apply_layout(task, scenes.mjx_model(task), lay_))(lay)
    mj = scenes.to_mj_model(task, mx)
    d = mujoco.MjData(mj)
    d.qpos[:] = np.asarray(qpos)
    mujoco.mj_kinematics(mj, d)
    i = scenes.ids(task)
    gid = int(i.obj.geoms[int(lay.shape)]) if task == "grasp" else int(i.obj.geoms[0])
    pos = d.geom_xpos[gid]
    if task == "wipe":  # board centre top
        pos = pos + np.array([0.0, 0.0, wipe.BOARD_HALF[2]])
    np.testing.assert_allclose(pos, np.asarray(lay.target), atol=1e-5)


def test_randomize_is_pure_vmappable_and_bounded():
    m = scenes.mjx_model("grasp")
    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    ms = jax.jit(jax.vmap(randomize.randomize, in_axes=(None, 0)))(m, keys)
    ratio = np.asarray(ms.pair_friction[:, :, 0]) / np.asarray(m.pair_friction[None, :, 0])
    assert ratio.min() >= randomize.FRICTION_SCALE[0] - 1e-6
    assert ratio.max() <= randomize.FRICTION_SCALE[1] + 1e-6
    assert np.std(ratio) > 0.05
    mass = np.asarray(ms.body_mass[:, 1:]) / np.asarray(m.body_mass[None, 1:])
    assert mass.min() >= 0.8 - 1e-6 and mass.max() <= 1.2 + 1e-6
    kp = np.asarray(ms.actuator_gainprm[:, :, 0]) / np.asarray(m.actuator_gainprm[None, :, 0])
    np.testing.assert_allclose(
        np.asarray(ms.actuator_biasprm[:, :, 1]) / np.asarray(m.actuator_biasprm[None, :, 1]),
        kp,
        rtol=1e-5,
    )
    again = randomize.randomize(m, keys[0])
    np.testing.assert_array_equal(again.pair_friction, ms.pair_friction[0])


def test_camera_projection_matches_numpy_pinhole():
    pts = np.array([[0.4, -0.2, -0.05], [0.3, -0.1, 0.1], [0.45, -0.3, -0.1]])
    uv = np.asarray(camera.project(jnp.asarray(pts, jnp.float32)))
    pc = (pts - camera.CAMERA_POS) @ camera.CAMERA_ROT
    f = camera.HEIGHT / 2 / np.tan(np.deg2rad(camera.FOVY_DEG) / 2)
    ref = np.stack(
        [
            0.5 + f * pc[:, 0] / -pc[:, 2] / camera.WIDTH,
            0.5 - f * pc[:, 1] / -pc[:, 2] / camera.HEIGHT,
        ],
        1,
    )
    np.testing.assert_allclose(uv, ref, atol=1e-5)
    assert np.all((uv > 0.05) & (uv < 0.95))  # the workspace is in view
    # and it is the same camera MuJoCo renders: compare with mujoco's camera frame
    m = scenes.mj_model("grasp")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    cid = m.camera("scene_cam").id
    np.testing.assert_allclose(d.cam_xpos[cid], camera.CAMERA_POS, atol=1e-6)
    np.testing.assert_allclose(d.cam_xmat[cid].reshape(3, 3), camera.CAMERA_ROT, atol=1e-6)
    assert m.cam_fovy[cid] == pytest.approx(camera.FOVY_DEG)


def test_success_detectors_on_synthetic_progress():
    dt = 0.04
    lay = scenes.sample_layout("open_drawer", jax.random.PRNGKey(0))
    held = jnp.concatenate([jnp.zeros(20), jnp.full(26, 0.08), jnp.zeros(10)])
    short = jnp.concatenate([jnp.zeros(20), jnp.full(24, 0.08), jnp.zeros(10)])
    assert bool(success.success("grasp", held, lay, dt))
    assert not bool(success.success("grasp", short, lay, dt))
    assert not bool(success.success("grasp", jnp.full(60, 0.049), lay, dt))
    assert bool(success.success("open_drawer", jnp.full(5, 0.81 * lay.travel), lay, dt))
    assert not bool(success.success("open_drawer", jnp.full(5, 0.79 * lay.travel), lay, dt))
    assert bool(success.success("close_drawer", jnp.array([0.1, 0.009]), lay, dt))
    assert not bool(success.success("close_drawer", jnp.array([0.0, 0.011]), lay, dt))
    assert bool(success.success("open_fridge", jnp.array([0.0, np.deg2rad(61)]), lay, dt))
    assert not bool(success.success("open_fridge", jnp.array([1.2, np.deg2rad(59)]), lay, dt))
    assert bool(success.success("close_fridge", jnp.array([1.2, np.deg2rad(4)]), lay, dt))
    assert not bool(success.success("close_fridge", jnp.array([0.0, np.deg2rad(6)]), lay, dt))
    assert bool(success.success("wipe", jnp.array([0.5, 0.95]), lay, dt))
    assert not bool(success.success("wipe", jnp.array([1.0, 0.875]), lay, dt))


def test_erase_marks_needs_contact_within_radius():
    marks = jnp.array([[0.4, -0.2], [0.4, -0.1]])
    pos = jnp.array([[0.41, -0.2, 0.0], [0.4, -0.1, 0.0]])
    er = success.erase_marks("wipe", jnp.zeros(2, bool), marks, pos, jnp.array([True, False]))
    np.testing.assert_array_equal(er, [True, False])
    far = pos.at[0, 0].add(success.ERASE_RADIUS)
    er = success.erase_marks("wipe", jnp.zeros(2, bool), marks, far, jnp.array([True, True]))
    np.testing.assert_array_equal(er, [False, True])


@pytest.mark.parametrize("shape", [0, 1, 2])
def test_laid_out_geom_bounds_match_mujoco_compiler(shape):
    """MuJoCo C culls an explicit pair by `geom_rbound` before the narrow phase, so a geom the
    layout resizes must carry the bounding sphere / box MuJoCo's compiler gives that size (a
    stale one silently removed every hand contact with large spheres and capsules)."""
    lay = scenes.sample_layout("grasp", jax.random.PRNGKey(5)).replace(
        shape=jnp.int32(shape), half=jnp.float32(0.035)
    )
    mx, _ = scenes.apply_layout("grasp", scenes.mjx_model("grasp"), lay)
    mj = scenes.to_mj_model("grasp", mx)
    for gid in scenes.ids("grasp").obj.geoms:
        t, size = mujoco.mjtGeom(mj.geom_type[gid]).name[7:].lower(), mj.geom_size[gid]
        n = {"sphere": 1, "capsule": 2, "box": 3}[t]
        ref = mujoco.MjModel.from_xml_string(
            f'<mujoco><worldbody><geom type="{t}" size="{" ".join(map(str, size[:n]))}"/>'
            "</worldbody></mujoco>"
        )
        np.testing.assert_allclose(mj.geom_rbound[gid], ref.geom_rbound[0], rtol=1e-5)
        np.testing.assert_allclose(mj.geom_aabb[gid], ref.geom_aabb[0], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(np.asarray(mx.geom_rbound), mj.geom_rbound, rtol=1e-5)


def test_hand_synergy_thumb_swings_before_it_bends():
    from cia_jax.sim import hand

    np.testing.assert_allclose(hand.hand_targets(0.0), hand.OPEN_POSE, atol=1e-6)
    np.testing.assert_allclose(hand.hand_targets(1.0), hand.CLOSED_POSE, atol=1e-6)
    rot, bend = hand.ACTUATED.index("thumb_rot"), hand.ACTUATED.index("thumb_bend")
    half = np.asarray(hand.hand_targets(0.5))
    assert half[rot] == pytest.approx(hand.CLOSED_POSE[rot])  # in opposition at g = 0.5
    assert half[bend] < 0.2 * hand.CLOSED_POSE[bend]  # still nearly straight
    np.testing.assert_allclose(half[:4], 0.5 * hand.CLOSED_POSE[:4], atol=1e-6)  # fingers linear
    g = jnp.linspace(0.0, 1.0, 11)
    assert np.all(np.diff(np.asarray(jax.vmap(hand.hand_targets)(g)), axis=0) >= 0)  # monotone
