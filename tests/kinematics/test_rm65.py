"""RM65 forward kinematics and Jacobian against Realman's own SDK (`Algo`), MuJoCo C on the
generated MJCF, and finite differences."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cia_jax.kinematics import rm65, rotations
from cia_jax.sim import scenes

N_CONFIGS = 200
TOL_POS = 1e-3  # m
TOL_ROT = np.deg2rad(0.1)  # rad


@pytest.fixture(scope="module")
def configs():
    rng = np.random.default_rng(0)  # tests may use numpy randomness; library code may not
    return rng.uniform(-rm65.JOINT_LIMIT, rm65.JOINT_LIMIT, size=(N_CONFIGS, 6))


@pytest.fixture(scope="module")
def grasp_model():
    return scenes.mj_model("grasp")


def _rot_angle(a, b):
    return np.linalg.norm(Rotation.from_matrix(a @ b.T).as_rotvec())


def test_flange_pose_matches_sdk(configs):
    algo_mod = pytest.importorskip("Robotic_Arm.rm_robot_interface")
    algo = algo_mod.Algo(
        algo_mod.rm_robot_arm_model_e.RM_MODEL_RM_65_E, algo_mod.rm_force_type_e.RM_MODEL_RM_B_E
    )
    fk = jax.jit(rm65.flange_pose)
    for q in configs:
        pose = algo.rm_algo_forward_kinematics(list(np.rad2deg(q)), flag=1)
        r_ref = rotations.euler_xyz_to_matrix(np.asarray(pose[3:6], float), np)
        p, r = fk(jnp.asarray(q, jnp.float32))
        assert np.linalg.norm(np.asarray(p) - np.asarray(pose[:3])) < TOL_POS
        assert _rot_angle(np.asarray(r, np.float64), r_ref) < TOL_ROT


def test_tcp_site_matches_anchor_frame_fk(configs, grasp_model):
    m = grasp_model
    d = mujoco.MjData(m)
    tcp = jax.jit(rm65.tcp_pose_and_jacobian)
    for q in configs[:50]:
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        p, r = rm65.tcp_pose_in_origin(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(d.site_xpos[m.site("tcp").id], p, atol=1e-5)
        np.testing.assert_allclose(d.site_xmat[m.site("tcp").id].reshape(3, 3), r, atol=1e-5)
        p2, r2, _ = tcp(jnp.asarray(q, jnp.float32))
        np.testing.assert_array_equal(np.asarray(p2), np.asarray(p))
        np.testing.assert_array_equal(np.asarray(r2), np.asarray(r))


def test_jacobian_matches_mujoco_c(configs, grasp_model):
    """Linear and angular rows against `mj_jacSite` of the tcp site on the generated model."""
    m = grasp_model
    d = mujoco.MjData(m)
    site = m.site("tcp").id
    dofs = [m.jnt_dofadr[m.joint(f"joint{i + 1}").id] for i in range(6)]
    jac_fn = jax.jit(lambda q: rm65.tcp_pose_and_jacobian(q)[2])
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for q in configs[:50]:
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        ref = np.concatenate([jacp[:, dofs], jacr[:, dofs]])
        np.testing.assert_allclose(np.asarray(jac_fn(jnp.asarray(q, jnp.float32))), ref, atol=2e-5)


def test_jacobian_matches_finite_differences(configs):
    """Position rows against `jacfwd` of the position; angular rows against the rotation
    vector of `R(q + h e_j) R(q - h e_j)^T / 2h` (exactly joint j's axis times 2h for a
    revolute joint; h well above float32 noise)."""
    fk = jax.jit(rm65.tcp_pose_in_origin)
    for q in configs[:10]:
        q = jnp.asarray(q, jnp.float32)
        _, _, jac = rm65.tcp_pose_and_jacobian(q)
        jp = jax.jacfwd(lambda x: rm65.tcp_pose_and_jacobian(x)[0])(q)
        np.testing.assert_allclose(jac[:3], jp, atol=1e-5)
        h = 1e-2
        for j in range(6):
            e = jnp.zeros(6).at[j].set(h)
            r_plus, r_minus = (np.asarray(fk(q + s * e)[1], np.float64) for s in (1, -1))
            w = Rotation.from_matrix(r_plus @ r_minus.T).as_rotvec() / (2 * h)
            np.testing.assert_allclose(np.asarray(jac[3:, j]), w, atol=1e-4)


def test_reach_geometry_matches_mujoco_c(configs, grasp_model):
    """The shoulder is joint 2's anchor, the wrist centre (from the tcp pose alone) joint 5's,
    and their distance `wrist_reach(|q3|)`, on the generated model; at q3 = 0 (the straight
    elbow, the greatest reach) MuJoCo C's tcp Jacobian loses a rank."""
    m = grasp_model
    d = mujoco.MjData(m)
    for q in configs[:50]:
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        shoulder = d.xanchor[m.joint("joint2").id]
        wrist = d.xanchor[m.joint("joint5").id]
        np.testing.assert_allclose(shoulder, rm65.SHOULDER_IN_ORIGIN, atol=1e-6)
        p, r = rm65.tcp_pose_in_origin(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(np.asarray(rm65.wrist_centre_in_origin(p, r)), wrist, atol=2e-6)
        assert abs(np.linalg.norm(wrist - shoulder) - rm65.wrist_reach(abs(q[2]))) < 2e-6
    site, dofs = m.site("tcp").id, [m.jnt_dofadr[m.joint(f"joint{i + 1}").id] for i in range(6)]
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    least = []
    for q3 in (0.0, np.deg2rad(20.0)):
        d.qpos[:6] = np.array([0.3, 0.4, q3, -1.0, 0.8, 0.5])
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        least.append(np.linalg.svd(np.concatenate([jacp[:, dofs], jacr[:, dofs]]))[1][-1])
    assert least[0] < 1e-6 < 0.02 < least[1]
    assert rm65.wrist_reach(0.0) == pytest.approx(float(rm65.DH_A[2] + rm65.DH_D[3]))
