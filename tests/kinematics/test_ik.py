"""The one DLS IK: the controller and the safety checks are `ik.dls_step` with their own
parameters, and one step agrees with a float64 numpy step built on MuJoCo C's Jacobian."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cia_jax.hardware import safety
from cia_jax.kinematics import ik, rm65, rotations
from cia_jax.sim import control, scenes

F32 = jnp.float32


@pytest.fixture(scope="module")
def path():
    """A reachable `[12, 7]` tcp path (FK of a smooth joint path) and a seed near its start."""
    rng = np.random.default_rng(7)
    q0 = rng.uniform(-0.6, 0.6, 6) * rm65.JOINT_LIMIT[:6]
    qs = q0 + np.cumsum(rng.normal(0.0, 0.02, (12, 6)), axis=0)
    p, r = jax.vmap(rm65.tcp_pose_in_origin)(jnp.asarray(qs, F32))
    rv = Rotation.from_matrix(np.asarray(r, np.float64)).as_rotvec()
    traj = np.concatenate([np.asarray(p, np.float64), rv, np.zeros((12, 1))], axis=1)
    return traj, q0 + rng.normal(0.0, 0.15, 6)


def _targets(traj):
    return jnp.asarray(traj[:, :3], F32), jax.vmap(rotations.axis_angle_to_matrix)(
        jnp.asarray(traj[:, 3:6], F32)
    )


def test_controller_and_safety_agree_through_the_one_ik_given_the_same_parameters(path):
    traj, seed = path
    pos, rot = _targets(traj)
    seed = jnp.asarray(seed, F32)
    # The controller's static IK is `ik.dls_solve` with `control.DLS_PARAMS` ...
    q_ctrl = control.pose_ik(seed, jnp.asarray(traj[0, :6], F32), 60)
    q_path, pe, re = ik.dls_solve_path(pos, rot, seed, 60, 60, **control.DLS_PARAMS)
    np.testing.assert_array_equal(np.asarray(q_path[0]), np.asarray(q_ctrl))
    # ... and so is every later frame warm-started from the previous one.
    for t in range(1, 4):
        q_t = control.pose_ik(q_path[t - 1], jnp.asarray(traj[t, :6], F32), 60)
        np.testing.assert_array_equal(np.asarray(q_path[t]), np.asarray(q_t))
    # The safety checks' trajectory IK is the same solver with the safety parameters (both
    # jitted: XLA's fused float32 code differs from op-by-op dispatch in the last ulp) ...
    lim, damping = jnp.asarray(rm65.JOINT_LIMIT, F32), F32(0.03)
    got = safety.trajectory_ik(pos, jnp.asarray(traj[:, 3:6], F32), seed, lim, 60, 60, damping)
    params = dict(limit=lim, damping=damping, **safety.DLS_PARAMS)
    ref = jax.jit(
        lambda p, rv, q: ik.dls_solve_path(
            p, jax.vmap(rotations.axis_angle_to_matrix)(rv), q, 60, 60, **params
        )
    )(pos, jnp.asarray(traj[:, 3:6], F32), seed)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # ... and both reach the same joints on this reachable path (same branch, converged).
    assert float(np.max(pe)) < 1e-4 and float(np.max(got[1])) < 1e-4
    np.testing.assert_allclose(np.asarray(got[0]), np.asarray(q_path), atol=2e-3)


def test_one_dls_step_matches_numpy_on_mujoco_c_jacobian(path):
    """`dls_step` (controller weights, no clipping active) against the same formula in float64
    numpy on `mj_jacSite` and scipy's rotation vector."""
    traj, seed = path
    m = scenes.mj_model("grasp")
    d = mujoco.MjData(m)
    site = m.site("tcp").id
    dofs = [m.jnt_dofadr[m.joint(f"joint{i + 1}").id] for i in range(6)]
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    w, lam = control.ROT_WEIGHT, control.DAMPING
    for t in range(0, 12, 3):
        q = seed + 0.05 * t
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        jac = np.concatenate([jacp[:, dofs], w * jacr[:, dofs]])
        r_t = Rotation.from_rotvec(traj[t, 3:6]).as_matrix()
        r_err = Rotation.from_matrix(r_t @ d.site_xmat[site].reshape(3, 3).T).as_rotvec()
        err = np.concatenate([traj[t, :3] - d.site_xpos[site], w * r_err])
        dq_ref = jac.T @ np.linalg.solve(jac @ jac.T + lam**2 * np.eye(6), err)
        pos_t, rot_t = (x[t] for x in _targets(traj))
        q_new = ik.dls_step(jnp.asarray(q, F32), pos_t, rot_t, **control.DLS_PARAMS)
        np.testing.assert_allclose(np.asarray(q_new) - q, dq_ref, atol=5e-4, rtol=1e-3)


def test_step_bound_and_joint_limits_hold():
    target_q = jnp.asarray([1.4, 0.7, 1.6, -1.4, -1.4, -0.9], F32)
    pos_t, rot_t = rm65.tcp_pose_in_origin(target_q)
    lim = jnp.asarray(rm65.JOINT_LIMIT, F32) * 0.5
    q = jnp.zeros(6, F32)
    for _ in range(5):
        q_new = ik.dls_step(q, pos_t, rot_t, limit=lim, damping=0.03, max_step=0.1)
        assert float(jnp.max(jnp.abs(q_new - q))) <= 0.1 + 1e-6
        assert bool(jnp.all(jnp.abs(q_new) <= lim))
        q = q_new


def test_unknown_rotation_log_is_refused():
    with pytest.raises(ValueError, match="rot_log must be one of"):
        ik.dls_step(jnp.zeros(6), jnp.zeros(3), jnp.eye(3), limit=1.0, damping=0.03, rot_log="x")


def test_spd_solve_matches_numpy_on_dls_normal_matrices():
    """The unrolled Cholesky solve against numpy's float64 LU on the DLS normal matrices
    `J J^T + damping^2 I` of random joint configurations, batched under `vmap`."""
    from cia_jax.kinematics.ik import spd_solve
    from cia_jax.kinematics.rm65 import tcp_pose_and_jacobian

    rng = np.random.default_rng(0)
    qs = rng.uniform(-2.5, 2.5, size=(256, 6)).astype(np.float32)
    jac = np.asarray(jax.vmap(lambda q: tcp_pose_and_jacobian(q)[2])(jnp.asarray(qs)), np.float64)
    a = jac @ np.swapaxes(jac, 1, 2) + 0.03**2 * np.eye(6)
    b = rng.normal(size=(256, 6))
    got = np.asarray(
        jax.jit(jax.vmap(spd_solve))(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32))
    )
    want = np.linalg.solve(a, b[..., None])[..., 0]
    ref32 = jnp.linalg.solve(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)[..., None])
    rel = lambda x: np.linalg.norm(x - want, axis=1) / np.linalg.norm(want, axis=1)  # noqa: E731
    got_err, lu_err = rel(got), rel(np.asarray(ref32)[..., 0])
    # float32 against float64: within the backward-stable bound cond(a) x eps (cond 146-3,943
    # here), and as accurate as float32 LU (jnp.linalg.solve) in the median
    cond, eps = np.linalg.cond(a), float(np.finfo(np.float32).eps)
    assert np.all(got_err <= 2.0 * cond * eps)
    assert np.median(got_err) <= 1.5 * np.median(lu_err)
