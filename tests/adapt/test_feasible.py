"""Feasible plans: within the joint speed limits by construction, equal to a feasible input.

The reference is independent of the plan's own code: joint speeds are checked by finite
differences against `rm65.JOINT_SPEED_MAX`, reachability by the shared safety checks (their
own DLS solver on `rm65.tcp_pose_in_origin`), and closeness by plain position error.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.adapt import feasible
from cia_jax.hardware.sim_robot import SimRobot
from cia_jax.kinematics import rm65
from cia_jax.sim import model, reference, scenes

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
