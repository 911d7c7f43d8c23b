"""Safety checks: each unsafe class is named; the IK agrees with Realman's own kinematics."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.hardware import safety
from cia_jax.hardware.safety import SafetyConfig, check_trajectory
from cia_jax.kinematics import rm65, rotations
from cia_jax.tasks import LAYOUT_RANGES
from tests.hardware.hw_fixtures import STEPS, safe_traj, spin_traj

LIMIT = jnp.asarray(rm65.JOINT_LIMIT, jnp.float32)


def test_safe_trajectory_passes_and_joints_track(traj):
    rep = check_trajectory(traj)
    assert rep.ok, rep.reasons
    assert rep.joints.shape == (STEPS, 6) and np.all(np.isfinite(rep.joints))
    # The joints reproduce the trajectory through the forward kinematics (float32 FK).
    for q, target in zip(rep.joints, traj, strict=True):
        p, _ = rm65.tcp_pose_in_origin(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(np.asarray(p), target[:3], atol=1e-4)
    assert rep.info["ik_pos_err_max_m"] < 1e-4 and rep.info["ik_rot_err_max_rad"] < 1e-3


def _only(rep, word):
    assert not rep.ok
    assert any(word in r for r in rep.reasons), rep.reasons
    return rep


def test_nan_refused(traj):
    traj[3, 4] = np.nan
    rep = _only(check_trajectory(traj), "non-finite")
    assert rep.reasons == ["non-finite value (NaN or inf) at frame 3"]


def test_out_of_workspace_refused(traj):
    cfg = SafetyConfig()
    traj[5, 2] = cfg.workspace_high[2] + 0.01
    _only(check_trajectory(traj, cfg), "workspace")


def test_ik_infeasible_refused_inside_workspace(traj):
    cfg = SafetyConfig()
    far = np.array(
        [cfg.workspace_high[0] - 0.005, cfg.workspace_low[1] + 0.005, cfg.workspace_low[2] + 0.005]
    )
    traj[:, :3] = far  # inside the box, but ~0.9 m from the shoulder (reach ~0.71 m)
    rep = _only(check_trajectory(traj, cfg), "IK infeasible")
    assert not any("workspace" in r for r in rep.reasons)


def test_joint_speed_refused_but_step_ok():
    # Joint 6 turns 5 deg per 20 ms frame: 250 deg/s > 225 deg/s, step 5 deg < 10 deg.
    rep = _only(check_trajectory(spin_traj(5.0), SafetyConfig(dt=0.02)), "speed")
    assert not any("jumps" in r for r in rep.reasons), rep.reasons
    assert "joint 6" in rep.reasons[0]
    np.testing.assert_allclose(rep.info["joint_step_max_rad"], np.deg2rad(5.0), atol=1e-3)


def test_frame_jump_refused_but_speed_ok():
    # 12 deg per 100 ms frame: 120 deg/s is within the limit, the jump is not.
    rep = _only(check_trajectory(spin_traj(12.0), SafetyConfig(dt=0.1)), "jumps")
    assert not any("speed" in r for r in rep.reasons), rep.reasons


def test_gripper_out_of_range_refused(traj):
    traj[2, 6] = 1.5
    _only(check_trajectory(traj), "gripper")


def test_low_confidence_refused(traj):
    _only(check_trajectory(traj, confidence=0.5), "confidence")
    assert check_trajectory(traj, confidence=0.995).ok


def test_bad_shape_refused():
    _only(check_trajectory(np.zeros((5, 6))), "shape")


def test_default_workspace_holds_every_layout():
    low, high = np.asarray(safety.default_workspace()[0]), np.asarray(safety.default_workspace()[1])
    for r in LAYOUT_RANGES.values():
        for axis, names in enumerate(
            (
                ("object_x", "handle_x", "board_x"),
                ("object_y", "handle_y", "board_y"),
                ("table_z", "handle_z"),
            )
        ):
            for name in names:
                if name in r:
                    assert low[axis] <= r[name][0] and r[name][1] <= high[axis], name


def test_ik_matches_realman_algo_forward_kinematics():
    """Solve for poses of random joints; Realman's own FK of the solution gives the target."""
    sdk = pytest.importorskip("Robotic_Arm.rm_robot_interface")
    algo = sdk.Algo(sdk.rm_robot_arm_model_e.RM_MODEL_RM_65_E, sdk.rm_force_type_e.RM_MODEL_RM_B_E)
    rng = np.random.default_rng(0)
    q_true = np.asarray(safety.DEFAULT_START_Q) + rng.uniform(-0.4, 0.4, (STEPS, 6))
    q_true = np.sort(q_true, axis=0)  # a monotone joint path, so warm starts track it
    pos, rotvec = [], []
    for q in q_true:
        p, r = rm65.tcp_pose_in_origin(jnp.asarray(q, jnp.float32))
        pos.append(np.asarray(p))
        rotvec.append(rotations.matrix_to_axis_angle(np.asarray(r, float), np))
    q, pe, re = safety.trajectory_ik(
        jnp.asarray(np.array(pos), jnp.float32),
        jnp.asarray(np.array(rotvec), jnp.float32),
        jnp.asarray(q_true[0] + 0.05, jnp.float32),
        LIMIT,
        150,
        30,
        jnp.float32(0.03),
    )
    assert np.all(np.asarray(pe) < 1e-4) and np.all(np.asarray(re) < 1e-3)
    b, t = np.asarray(rm65.BASE_ROT_IN_ORIGIN), np.asarray(rm65.TCP_IN_FLANGE)
    for qi, p_target in zip(np.asarray(q, float), pos, strict=True):
        flange = np.asarray(algo.rm_algo_forward_kinematics(np.rad2deg(qi).tolist(), 1), float)
        tcp_base = flange[:3] + rotations.euler_xyz_to_matrix(flange[3:], np) @ t
        tcp_anchor = np.asarray(rm65.BASE_POS_IN_ORIGIN) + b @ tcp_base
        np.testing.assert_allclose(tcp_anchor, p_target, atol=2e-4)


def test_batch_matches_single_and_compiles_once(traj):
    cfg = SafetyConfig()
    trajs = np.stack([traj, safe_traj(dx=-0.01), safe_traj(dx=0.02)])
    args = (jnp.asarray(cfg.start_q, jnp.float32), LIMIT, 150, 12, jnp.float32(0.03))
    qb, peb, reb = safety.trajectory_ik_batch(
        jnp.asarray(trajs[..., :3], jnp.float32), jnp.asarray(trajs[..., 3:6], jnp.float32), *args
    )
    for i in range(3):
        q, pe, re = safety.trajectory_ik(
            jnp.asarray(trajs[i, :, :3], jnp.float32),
            jnp.asarray(trajs[i, :, 3:6], jnp.float32),
            *args,
        )
        np.testing.assert_allclose(np.asarray(qb[i]), np.asarray(q), atol=1e-4)
    n_single, n_batch = safety.trajectory_ik._cache_size(), safety.trajectory_ik_batch._cache_size()
    check_trajectory(safe_traj(dx=0.005), dataclasses.replace(cfg, dt=0.05))  # new values only
    jax.block_until_ready(
        safety.trajectory_ik_batch(
            jnp.asarray(trajs[..., :3] + 0.001, jnp.float32),
            jnp.asarray(trajs[..., 3:6], jnp.float32),
            *args,
        )
    )
    assert safety.trajectory_ik._cache_size() == n_single
    assert safety.trajectory_ik_batch._cache_size() == n_batch
