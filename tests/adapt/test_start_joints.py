"""The start branch: `control.start_joints` picks the IK branch of frame 0 that can follow the
whole trajectory, and the planner, the rollouts and the simulated robot all use it.

The fixture is a real case: `G(v_init)` of trial 2 of the default grasp run
(`tests/adapt/data/grasp_trial2_generated.json`). Its first pose is not exactly reachable, and
the branch that fits it best (the old rule, `control.pose_ik_multi` on frame 0) ends pinned at
the joint 2 and 3 limits, more than 15 cm off the generated path a few rows later, while
another branch follows the rest of it exactly. Tracking errors are measured independently of
the controller's own kinematics: the SDK-checked forward kinematics `rm65.tcp_pose_in_origin`
and scipy's rotations.
"""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from cia_jax.adapt import feasible
from cia_jax.hardware.sim_robot import SimRobot, _start_ik
from cia_jax.kinematics import rm65
from cia_jax.sim import control, model, rollout, scenes
from cia_jax.tasks import robot_command

DT = 20 * model.TIMESTEP  # 80 ms rows, the default config's
GEN = np.asarray(
    json.loads((Path(__file__).parent / "data" / "grasp_trial2_generated.json").read_text())[
        "generated"
    ],
    np.float32,
)


_fk = jax.jit(jax.vmap(rm65.tcp_pose_in_origin))


def _tracking_error(qs: np.ndarray, traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-row position (metres) and rotation (radians) error of joints `qs` against `traj`."""
    p, r = (np.asarray(x, np.float64) for x in _fk(jnp.asarray(qs, jnp.float32)))
    pe = np.linalg.norm(p - traj[:, :3], axis=1)
    rel = Rotation.from_rotvec(traj[:, 3:6]).as_matrix() @ np.swapaxes(r, 1, 2)
    return pe, Rotation.from_matrix(rel).magnitude()


_track = jax.jit(control.track, static_argnames="dt")
_start = jax.jit(lambda t: control.start_joints(t, rollout.ik_seeds(), DT))


def _mean_cost(q0) -> float:
    qs = np.asarray(_track(jnp.asarray(q0), jnp.asarray(GEN), dt=DT))
    pe, re = _tracking_error(qs, GEN)
    return float(np.mean(pe + control.ROT_WEIGHT * re))


def test_start_branch_follows_the_trajectory_where_the_frame0_fit_does_not():
    q_new = _start(jnp.asarray(GEN))
    q_old = jax.jit(control.pose_ik_multi)(jnp.asarray(GEN[0, :6]), rollout.ik_seeds(32))
    # The old rule's branch is pinned at joint limits and loses the path; the new one follows.
    old_pe, _ = _tracking_error(np.asarray(_track(q_old, jnp.asarray(GEN), dt=DT)), GEN)
    new_pe, _ = _tracking_error(np.asarray(_track(q_new, jnp.asarray(GEN), dt=DT)), GEN)
    assert old_pe.max() > 0.15, old_pe.max()
    assert np.median(new_pe) < 0.005 and new_pe[8:].max() < 0.05, (np.median(new_pe), new_pe.max())
    # Among every start candidate, and the solutions from 32 random seeds besides (the search
    # before the closed-form branches), the choice has the least mean tracking cost (within
    # the 1 mm tie band), measured with the independent kinematics.
    pose = jnp.asarray(GEN[0, :6])
    sols = np.concatenate(
        [
            np.asarray(jax.jit(control.start_candidates)(pose, rollout.ik_seeds())),
            np.asarray(
                jax.jit(jax.vmap(lambda s: control.pose_ik(s, pose, 80)))(rollout.ik_seeds(32))
            ),
        ]
    )
    costs = np.asarray([_mean_cost(s) for s in sols])
    assert _mean_cost(q_new) <= costs.min() + 1.5e-3, (_mean_cost(q_new), costs.min())


def test_planner_rollout_and_sim_robot_start_on_the_same_branch():
    plan = np.asarray(feasible.feasible_plans(jnp.asarray(GEN[None]), DT)[0])
    q_plan = np.asarray(feasible.plan_joints(jnp.asarray(GEN), DT))
    # The plan is the FK of its joints (independent kinematics), within float32.
    pe, re = _tracking_error(q_plan, plan)
    assert pe.max() < 1e-4 and re.max() < 1e-3
    robot = SimRobot("grasp", substeps=20, perturb=False)
    cmd = np.asarray(robot_command("grasp", plan))
    q_robot = np.asarray(_start_ik(jnp.asarray(cmd), DT))
    lay = scenes.sample_layout("grasp", jax.random.PRNGKey(0))
    _, _, q_roll = rollout.initial_state(
        "grasp", scenes.mjx_model("grasp"), lay, jnp.asarray(cmd), DT
    )
    np.testing.assert_allclose(np.asarray(q_roll), q_robot, atol=1e-5)
    # The robot starts where the plan starts (up to joint 6's 360-degree twin) and the plan,
    # streamed at 20 ms, passes the shared safety checks from there.
    d = (q_robot - q_plan[0] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(d).max() < 0.02, np.degrees(d)
    rep = robot.validate(cmd)
    assert rep.ok, rep.reasons


def test_start_branch_is_stable_under_float32_noise():
    """Several branches of the fixture's first pose track it equally well (within 4e-5 m);
    the choice among them goes to the first seed, so rounding-level changes of the trajectory
    (what another CPU or XLA build does to it) give the same start joints. Measured with the
    old rule (ties to the largest distance from the joint limits, which differed by one float32
    ulp between branches): the noisy plans below started 4.6 or 6.3 rad away on another branch."""
    start = _start
    plan = np.asarray(feasible.feasible_plans(jnp.asarray(GEN[None]), DT)[0])
    rng = np.random.default_rng(0)
    for traj in (GEN, plan):
        q_ref = np.asarray(start(jnp.asarray(traj)))
        for _ in range(6):
            noisy = traj * (1.0 + rng.normal(size=traj.shape).astype(np.float32) * 4e-7)
            assert not np.array_equal(noisy, traj)
            q = np.asarray(start(jnp.asarray(noisy, np.float32)))
            assert np.abs(q - q_ref).max() < 1e-3, np.degrees(q - q_ref)


def test_the_plans_start_travels_with_it_and_is_checked():
    """The planner's start joints are what the rollouts and the simulated robot start from, and
    a start that does not solve frame 0 is refused by name before anything moves."""
    plan, start = (np.asarray(x) for x in feasible.feasible_plan_and_start(jnp.asarray(GEN), DT))
    np.testing.assert_allclose(start, np.asarray(feasible.plan_joints(jnp.asarray(GEN), DT))[0])
    lay = scenes.sample_layout("grasp", jax.random.PRNGKey(0))
    cmd = np.asarray(robot_command("grasp", plan))
    _, qpos0, q_roll = rollout.initial_state(
        "grasp", scenes.mjx_model("grasp"), lay, jnp.asarray(cmd), DT, jnp.asarray(start)
    )
    np.testing.assert_allclose(np.asarray(q_roll), start, atol=1e-6)
    robot = SimRobot("grasp", substeps=20, perturb=False)
    rep = robot.validate(cmd, start_q=start)
    assert rep.ok, rep.reasons
    np.testing.assert_allclose(rep.joints[0], start, atol=2e-3)
    wrong = start.copy()
    wrong[1] += 0.3
    bad = robot.validate(cmd, start_q=wrong)
    assert not bad.ok and "start_q is not an IK solution of frame 0" in bad.reasons[0], bad.reasons
