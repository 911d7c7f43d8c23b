"""The generated MJCF against Realman's own SDK (`Algo`), its masses, limits and couplings, and the
Cartesian controller's step (the DH chain itself: tests/kinematics/test_rm65.py)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cia_jax.kinematics import rm65, rotations
from cia_jax.sim import control, hand, model, scenes

Algo = pytest.importorskip("Robotic_Arm.rm_robot_interface")

N_CONFIGS = 200
TOL_POS = 1e-3  # m
TOL_ROT = np.deg2rad(0.1)  # rad


@pytest.fixture(scope="module")
def configs():
    rng = np.random.default_rng(0)  # tests may use numpy randomness; library code may not
    return rng.uniform(-rm65.JOINT_LIMIT, rm65.JOINT_LIMIT, size=(N_CONFIGS, 6))


@pytest.fixture(scope="module")
def sdk_poses(configs):
    algo = Algo.Algo(
        Algo.rm_robot_arm_model_e.RM_MODEL_RM_65_E, Algo.rm_force_type_e.RM_MODEL_RM_B_E
    )
    out = []
    for q in configs:
        pose = algo.rm_algo_forward_kinematics(list(np.rad2deg(q)), flag=1)
        r = np.asarray(
            rotations.euler_xyz_to_matrix(jnp.asarray(pose[3:6], jnp.float32)), np.float64
        )
        out.append((np.asarray(pose[:3]), r))
    return out


def _rot_angle(a, b):
    return np.linalg.norm(Rotation.from_matrix(a @ b.T).as_rotvec())


def test_mjcf_flange_site_matches_sdk(configs, sdk_poses):
    m = model.arm_model()
    d = mujoco.MjData(m)
    site, base = m.site("flange").id, m.body("base_link").id
    errs_p, errs_r = [], []
    for q, (p_ref, r_ref) in zip(configs, sdk_poses, strict=True):
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        rb = d.xmat[base].reshape(3, 3)
        p = rb.T @ (d.site_xpos[site] - d.xpos[base])
        r = rb.T @ d.site_xmat[site].reshape(3, 3)
        errs_p.append(np.linalg.norm(p - p_ref))
        errs_r.append(_rot_angle(r, r_ref))
    assert max(errs_p) < TOL_POS and max(errs_r) < TOL_ROT, (max(errs_p), max(errs_r))


def test_model_masses_limits_and_coupling():
    m = model.arm_model()
    for name, mass in zip(
        ["base_link"] + [f"link{i}" for i in range(1, 7)], model.LINK_MASS, strict=True
    ):
        assert m.body(name).mass[0] == pytest.approx(mass)
    for i in range(6):
        np.testing.assert_allclose(
            m.joint(f"joint{i + 1}").range, np.array([-1.0, 1.0]) * rm65.JOINT_LIMIT[i]
        )
    ratios = {
        (m.joint(int(a)).name, m.joint(int(b)).name): c[1]
        for a, b, c in zip(m.eq_obj1id, m.eq_obj2id, m.eq_data, strict=True)
    }
    assert ratios[("index_dist", "index_prox")] == pytest.approx(1.13)
    assert ratios[("ring_dist", "ring_prox")] == pytest.approx(1.08)
    assert ratios[("pinky_dist", "pinky_prox")] == pytest.approx(1.15)
    assert ratios[("thumb_mid", "thumb_bend")] == pytest.approx(1.0)
    assert ratios[("thumb_dist", "thumb_bend")] == pytest.approx(1.13)
    # every geom collides only through explicit pairs
    assert not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)
    allowed = {
        mujoco.mjtGeom.mjGEOM_PLANE,
        mujoco.mjtGeom.mjGEOM_BOX,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        mujoco.mjtGeom.mjGEOM_SPHERE,
    }
    assert {int(t) for t in m.geom_type} <= {int(t) for t in allowed}


def test_coupled_fingers_follow_ratios_in_mujoco_c():
    m = scenes.mj_model("grasp")
    d = mujoco.MjData(m)
    d.qpos[:6] = model.HOME_Q
    d.ctrl[:6] = model.HOME_Q
    d.ctrl[6:] = np.asarray(hand.hand_targets(jnp.float32(1.0)))
    for _ in range(400):
        mujoco.mj_step(m, d)
    qp = lambda n: d.qpos[m.jnt_qposadr[m.joint(n).id]]
    for n, *_, ratio in hand.FINGERS:
        assert qp(f"{n}_prox") > 1.2
        assert qp(f"{n}_dist") == pytest.approx(ratio * qp(f"{n}_prox"), abs=0.02)


def test_ik_step_tracks_pose_within_speed_and_position_limits():
    target = control.tcp_pose7(jnp.asarray([1.4, 0.7, 1.6, -1.4, -1.4, -0.9], jnp.float32))
    q = jnp.asarray(model.HOME_Q, jnp.float32)
    step = jax.jit(lambda q, t: control.ik_step(q, t, 0.04))
    lim = rm65.JOINT_LIMIT - control.LIMIT_MARGIN
    for _ in range(60):
        q_next = step(q, target)
        assert np.all(np.abs(np.asarray(q_next - q)) <= rm65.JOINT_SPEED_MAX * 0.04 + 1e-6)
        assert np.all(np.abs(np.asarray(q_next)) <= lim + 1e-6)
        q = q_next
    err = np.asarray(control.pose_error(q, target))
    assert np.linalg.norm(err[:3]) < 1e-3 and np.linalg.norm(err[3:]) < 1e-2
    assert step._cache_size() == 1


def test_asset_file_is_current_and_loads():
    import os

    path = os.path.join(os.path.dirname(model.__file__), model.ASSET)
    with open(path) as f:
        text = f.read()
    assert text == model.mjcf(), "regenerate with `python -m cia_jax.sim.model`"
    m = mujoco.MjModel.from_xml_path(path)
    assert m.nu == 12 and m.body("base_link") is not None and m.site("tcp") is not None
