"""Feasible plans: within the joint speed limits by construction, equal to a feasible input,
within the reach of a bent elbow.

The reference is independent of the plan's own code: joint speeds are checked by finite
differences against `rm65.JOINT_SPEED_MAX`, reachability by the shared safety checks (their
own DLS solver on `rm65.tcp_pose_in_origin`), and closeness by plain position error.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from cia_jax.adapt import feasible
from cia_jax.hardware.sim_robot import SimRobot
from cia_jax.kinematics import rm65
from cia_jax.sim import control, model, reference, rollout, scenes

STEPS = 64  # the recorded grasp plans of test_start_joints / test_realman have 64 rows too
SUBSTEPS = 20
DT = SUBSTEPS * model.TIMESTEP  # 0.08 s a row


def _reference(task="open_drawer", seed=3):
    lay = scenes.sample_layout(task, jax.random.PRNGKey(seed))
    return np.asarray(reference.reference_trajectory(task, lay, STEPS))


def test_plan_of_a_slow_trajectory_is_the_trajectory():
    traj = _reference()
    # Twice as slow: the first half of the motion over the STEPS rows (the plans' one shape in
    # this file, so one compile of `feasible_plans`).
    slow = np.repeat(traj, 4, axis=0)[::2][:STEPS]
    plan = np.asarray(feasible.feasible_plans(jnp.asarray(slow[None]), DT)[0])
    err = np.linalg.norm(plan[:, :3] - slow[:, :3], axis=1)
    assert err[1:].max() < 0.01, err.max()  # tracked within a centimetre after the first row
    np.testing.assert_array_equal(plan[:, 6], slow[:, 6])  # gripper untouched


def test_fast_trajectory_is_refused_but_its_plan_passes():
    traj = _reference()
    fast = np.repeat(traj[:1], STEPS, axis=0)
    fast[STEPS // 3 :, :3] += np.array([-0.055, 0.068, 0.045])  # a 10 cm jump in one 80 ms row
    robot = SimRobot("open_drawer", substeps=SUBSTEPS, perturb=False)
    assert not robot.validate(fast).ok
    plan = np.asarray(feasible.feasible_plans(jnp.asarray(fast[None]), DT)[0])
    rep = robot.validate(plan)
    assert rep.ok, rep.reasons
    assert rep.info["joint_speed_ratio_max"] <= 1.0
    # Joint speeds of the plan's own joints, by finite differences.
    qs = np.asarray(feasible.plan_joints(jnp.asarray(fast), DT))
    speed = np.abs(np.diff(qs, axis=0)) / DT
    assert np.all(speed <= feasible.SPEED_SCALE * np.asarray(rm65.JOINT_SPEED_MAX) + 1e-4)


def test_plans_compile_once():
    traj = jnp.asarray(_reference()[None])
    feasible.feasible_plans(traj, DT)
    before = feasible.feasible_plans._cache_size()
    feasible.feasible_plans(traj + 0.001, DT)
    assert feasible.feasible_plans._cache_size() == before
    assert dataclasses.is_dataclass(SimRobot)


def _overreaching(task="open_drawer", seed=3, amount=0.3):
    """The reference's first pose held, its tcp pushed `amount` metres out from the shoulder
    over rows 8-32 (past the arm's reach) and brought back by row 60."""
    traj = _reference(task, seed)
    out = np.repeat(traj[:1], STEPS, axis=0)
    out_dir = out[0, :3] - rm65.SHOULDER_IN_ORIGIN
    out_dir /= np.linalg.norm(out_dir)
    rows = np.arange(STEPS)
    s = np.clip((rows - 8) / 24, 0, 1) - np.clip((rows - 40) / 20, 0, 1)
    out[:, :3] += amount * s[:, None] * out_dir
    return out


def test_within_reach_moves_only_rows_out_of_reach_onto_the_reach_sphere():
    """Without the turn (`max_tilt=0`) the tcp of a row out of reach moves along the
    shoulder-wrist line onto the sphere, the rotation kept."""
    traj = _overreaching()
    got = np.asarray(feasible.within_reach(jnp.asarray(traj), max_tilt=0.0))
    rot = Rotation.from_rotvec(traj[:, 3:6]).as_matrix()  # scipy: an independent rotation
    wrist = traj[:, :3] - rot[:, :, 2] * rm65.WRIST_TO_TCP
    dist = np.linalg.norm(wrist - rm65.SHOULDER_IN_ORIGIN, axis=1)
    reach = rm65.wrist_reach(feasible.ELBOW_MARGIN)
    inside, outside = dist <= reach, dist > reach + 1e-4
    assert inside.sum() >= 16 and outside.sum() >= 16
    np.testing.assert_allclose(got[inside], traj[inside], atol=1e-6)
    np.testing.assert_array_equal(got[:, 3:], traj[:, 3:].astype(np.float32))  # rotation, grip
    got_wrist = got[:, :3] - rot[:, :, 2] * rm65.WRIST_TO_TCP
    rel, rel0 = got_wrist - rm65.SHOULDER_IN_ORIGIN, wrist - rm65.SHOULDER_IN_ORIGIN
    np.testing.assert_allclose(np.linalg.norm(rel[outside], axis=1), reach, atol=1e-5)
    cos = np.sum(rel * rel0, axis=1) / np.linalg.norm(rel, axis=1) / dist
    np.testing.assert_allclose(cos[outside], 1.0, atol=1e-6)  # pulled toward the shoulder


def _wrist_dist(pos, rotvec):
    rot = Rotation.from_rotvec(rotvec).as_matrix()  # scipy: an independent rotation
    return np.linalg.norm(pos - rot[..., 2] * rm65.WRIST_TO_TCP - rm65.SHOULDER_IN_ORIGIN, axis=-1)


def test_within_reach_turns_the_hand_about_the_tcp_by_the_least_angle_first():
    """A row out of reach keeps its tcp and has its tool axis turned, in the plane of the tool
    axis and the shoulder-to-tcp line, by the least angle that brings the wrist centre onto the
    reach sphere (found by bisection on the scipy-rotated axis); beyond `MAX_TILT` the turn
    stops there and the tcp moves for the rest."""
    traj = _overreaching()
    got = np.asarray(feasible.within_reach(jnp.asarray(traj)))
    reach = rm65.wrist_reach(feasible.ELBOW_MARGIN)
    dist = _wrist_dist(traj[:, :3], traj[:, 3:6])
    inside, outside = dist <= reach, dist > reach + 1e-4
    np.testing.assert_allclose(got[inside], traj[inside], atol=1e-6)
    np.testing.assert_array_equal(got[:, 6], traj[:, 6].astype(np.float32))
    np.testing.assert_allclose(_wrist_dist(got[outside, :3], got[outside, 3:6]), reach, atol=1e-5)
    z0 = Rotation.from_rotvec(traj[:, 3:6]).as_matrix()[:, :, 2]
    z1 = Rotation.from_rotvec(got[:, 3:6]).as_matrix()[:, :, 2]
    turned = np.degrees(np.arccos(np.clip(np.sum(z0 * z1, axis=1), -1, 1)))
    kept = np.linalg.norm(got[:, :3] - traj[:, :3], axis=1) < 1e-6
    assert kept[outside].sum() >= 4 and (~kept[outside]).sum() >= 4  # both cases are tested
    np.testing.assert_allclose(turned[outside & ~kept], np.degrees(feasible.MAX_TILT), atol=0.05)
    for i in np.flatnonzero(outside & kept):
        u = traj[i, :3] - rm65.SHOULDER_IN_ORIGIN
        axis = np.cross(z0[i], u / np.linalg.norm(u))
        axis /= np.linalg.norm(axis)
        r0 = Rotation.from_rotvec(traj[i, 3:6])
        lo, hi = 0.0, feasible.MAX_TILT  # the wrist distance falls as the axis turns to u
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            d = _wrist_dist(traj[i, :3], (Rotation.from_rotvec(axis * mid) * r0).as_rotvec())
            lo, hi = (mid, hi) if d > reach else (lo, mid)
        assert abs(turned[i] - np.degrees(hi)) < 0.05, (i, turned[i], np.degrees(hi))
        want = (Rotation.from_rotvec(axis * hi) * r0).as_matrix()
        got_m = Rotation.from_rotvec(got[i, 3:6]).as_matrix()
        np.testing.assert_allclose(got_m, want, atol=2e-4)


def test_plan_of_an_overreaching_trajectory_keeps_the_elbow_bent_and_streams():
    """Tracked as it is, the overreaching path stretches the elbow straight (q3 = 0, where the
    tcp Jacobian loses a rank) and the streamed path is refused (joint 3 over its speed); the
    plan keeps the elbow bent by `ELBOW_MARGIN` and passes the streaming checks, whose own IK
    finds the elbow bent all along the 20 ms stream. 20 cm out: past the farthest a generated
    `G(v_init)` of the default runs asked (16 cm, close_fridge); at 30 cm the hand's turn
    (`MAX_TILT`) changes so fast between rows that the stream's IK between them is refused."""
    traj = jnp.asarray(_overreaching(amount=0.2))
    robot = SimRobot("open_drawer", substeps=SUBSTEPS, perturb=False)

    @jax.jit
    def tracked_as_it_is(t):
        period = feasible.SPEED_SCALE * DT
        q = control.track(control.start_joints(t, rollout.ik_seeds(), period), t, period)
        return q, jax.vmap(control.tcp_pose7)(q)

    raw_q, raw_pose = (np.asarray(x) for x in tracked_as_it_is(traj))
    assert np.abs(raw_q[:, 2]).min() < np.deg2rad(1.0)
    raw = np.concatenate([raw_pose, traj[:, 6:7]], axis=1)
    assert not robot.validate(raw, start_q=raw_q[0]).ok
    plan, start = (np.asarray(x[0]) for x in feasible.feasible_plans_and_starts(traj[None], DT))
    rep = robot.validate(plan, start_q=start)
    assert rep.ok, rep.reasons
    assert np.abs(rep.joints[:, 2]).min() >= feasible.ELBOW_MARGIN - np.deg2rad(0.5)
