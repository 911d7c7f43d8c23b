"""Cartesian control of the RM65: damped-least-squares differential IK on the tcp, in JAX.

A trajectory row is `[7]`: tcp position (metres, anchor frame), tcp rotation (axis-angle,
anchor frame), gripper command in [0, 1]. `ik_step` moves a joint command toward the row's
pose with a few iterations of the project's one DLS IK (`cia_jax.kinematics.ik.dls_step`, with
the controller's parameters `DLS_PARAMS`), then limits the change by the vendor joint speed
limits over the control period and clamps to the joint position limits (with a small
margin). The Jacobian is the geometric one of the analytic DH chain
(`cia_jax.kinematics.rm65`), so the controller needs no simulator state and runs the same in
MJX, MuJoCo C and on hardware.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics import branches, ik, rm65
from cia_jax.kinematics.rotations import axis_angle_to_matrix, matrix_to_axis_angle

DAMPING = 0.03  # DLS damping lambda (metres / radians)
ROT_WEIGHT = 0.3  # metres per radian: weight of orientation error against position error
LIMIT_MARGIN = 2.0 * rm65.DEG  # stay this far inside the joint position limits
IK_ITERS = 3  # DLS iterations per control period
# The controller's `ik.dls_step` parameters: joint limits less the margin, quaternion log map.
DLS_PARAMS = {
    "limit": np.asarray(rm65.JOINT_LIMIT - LIMIT_MARGIN, np.float32),
    "damping": DAMPING,
    "rot_weight": ROT_WEIGHT,
    "max_step": None,
    "rot_log": "quaternion",
}


def pose_error(q: jax.Array, target: jax.Array) -> jax.Array:
    """`[6]` error (position metres, rotation vector radians) from tcp(q) to `target [6]`."""
    return ik.pose_error(q, target[:3], axis_angle_to_matrix(target[3:6]))


def _solve(q: jax.Array, target: jax.Array, iters: int) -> jax.Array:
    return ik.dls_solve(q, target[:3], axis_angle_to_matrix(target[3:6]), iters, **DLS_PARAMS)


def clamp_joints(q: jax.Array) -> jax.Array:
    """Clamps `q [6]` to the vendor joint limits minus `LIMIT_MARGIN`."""
    lim = jnp.asarray(rm65.JOINT_LIMIT - LIMIT_MARGIN, q.dtype)
    return jnp.clip(q, -lim, lim)


def ik_step(q: jax.Array, target: jax.Array, dt: float, iters: int = IK_ITERS) -> jax.Array:
    """One control period of differential IK.

    Args:
      q: `[6]` current joint command, radians.
      target: `[>=6]` tcp pose target (position, axis-angle) in the anchor frame.
      dt: control period, seconds (sets the per-period joint speed limit).
      iters: DLS iterations.

    Returns:
      `[6]` next joint command within the joint position and speed limits.
    """
    q = jnp.asarray(q, jnp.float32)
    target = jnp.asarray(target, jnp.float32)
    q_new = _solve(q, target, iters)
    vmax = jnp.asarray(rm65.JOINT_SPEED_MAX, q.dtype) * dt
    return clamp_joints(q + jnp.clip(q_new - q, -vmax, vmax))


def pose_ik(q0: jax.Array, target: jax.Array, iters: int = 60) -> jax.Array:
    """Static IK of one pose (no speed limit) from seed `q0 [6]` to the tcp pose
    `target [>=6]` with the controller's DLS; `[6]`."""
    return _solve(jnp.asarray(q0, jnp.float32), jnp.asarray(target, jnp.float32), iters)


def pose_ik_multi(target: jax.Array, seeds: jax.Array, iters: int = 80) -> jax.Array:
    """Static IK from each of `seeds [S, 6]`; returns the `[6]` solution with the least error.

    Ties within 1 mm / 0.01 rad go to the solution farthest from the joint limits.
    """
    sols = jax.vmap(lambda s: pose_ik(s, target, iters))(jnp.asarray(seeds, jnp.float32))
    err = jax.vmap(lambda q: pose_error(q, target))(sols)
    cost = jnp.linalg.norm(err[:, :3], axis=1) + 0.1 * jnp.linalg.norm(err[:, 3:], axis=1)
    return _pick(sols, cost, -_limit_slack(sols))


def _limit_slack(sols: jax.Array) -> jax.Array:
    """`[S]` distance (radians) of each solution `sols [S, 6]` to its nearest joint limit."""
    return jnp.min(jnp.asarray(rm65.JOINT_LIMIT, jnp.float32) - jnp.abs(sols), axis=1)


def _pick(sols: jax.Array, cost: jax.Array, tie: jax.Array) -> jax.Array:
    """The solution of least `cost [S]`, ties within 1e-3 going to the least `tie [S]`."""
    return sols[jnp.argmin(jnp.where(cost < cost.min() + 1e-3, tie, jnp.inf))]


# Start-branch ties: costs within this margin of the least (metres of mean tracking error) are
# the same for the choice. Distinct branches of one pose often track a reachable trajectory
# equally well (measured on a generated grasp: five branches within 4e-5 m of each other), and
# any continuous tie-break between them (distance to the limits, to the current joints) is
# decided by float32 rounding, which differs between CPUs and XLA builds. The margin is far
# above that noise (~1e-6 m) and below a branch that really tracks worse (>= 1 cm). It is
# 5 mm, not less, because tracking is kinematics only: on the scripted close_fridge reference
# of layout 1001 a shoulder-back branch tracks 3 mm better than the home seed's and then fails
# the task in the physics, where the arm meets the scene (tests/sim/test_rollout.py).
START_TIE_MARGIN = 5e-3


def first_within_margin(cost: jax.Array, margin: float = START_TIE_MARGIN) -> jax.Array:
    """Index of the first entry of `cost [S]` within `margin` of its minimum: ties within
    the margin go to the fixed order of the candidates (a rule float32 noise cannot flip
    unless a cost sits exactly at the margin's edge)."""
    return jnp.argmax(cost <= jnp.min(cost) + margin)


def track(q0: jax.Array, traj: jax.Array, dt: float, iters: int = IK_ITERS) -> jax.Array:
    """`[T, 6]` joint commands of `ik_step` following `traj [T, >=6]` from `q0 [6]` (the
    controller's speed-limited path: row t's command after one period `dt` toward row t)."""
    traj = jnp.asarray(traj, jnp.float32)

    def step(q, row):
        q = ik_step(q, row[:6], dt, iters)
        return q, q

    return jax.lax.scan(step, jnp.asarray(q0, jnp.float32), traj)[1]


START_REFINE_ITERS = 20  # DLS iterations polishing each closed-form branch (clipped to limits)


def start_candidates(pose: jax.Array, seeds: jax.Array, iters: int = 80) -> jax.Array:
    """`[S + 8, 6]` IK solutions of the tcp pose `pose [>=6]` the start branch is chosen from,
    in a fixed order: the DLS solution (`iters` iterations) from each of `seeds [S, 6]`, then
    the eight closed-form branches (`kinematics.branches.ik_branches`), each clipped into the
    limits and polished by `START_REFINE_ITERS` DLS iterations (which also pulls a pose out of
    reach to the controller's least-squares fit)."""
    pose = jnp.asarray(pose, jnp.float32)
    from_seeds = jax.vmap(lambda s: pose_ik(s, pose, iters))(jnp.asarray(seeds, jnp.float32))
    closed = branches.ik_branches(pose[:3], axis_angle_to_matrix(pose[3:6]))
    polished = jax.vmap(lambda q: pose_ik(clamp_joints(q), pose, START_REFINE_ITERS))(closed)
    return jnp.concatenate([from_seeds, polished])


def start_joints(traj: jax.Array, seeds: jax.Array, dt: float, iters: int = 80) -> jax.Array:
    """`[6]` start joints for `traj [T, >=6]`: the IK solution of its first row from which the
    speed-limited controller (`track` at period `dt`) follows the whole trajectory best.

    A first pose has up to eight IK branches (shoulder, elbow, wrist; joint 6 also repeats
    every 360 deg), and the branch that fits frame 0 best can be pinned at a joint limit a few
    rows later while another one follows every row (seen on generated grasps: 17 cm of
    tracking error on one branch, none on the other). Every candidate of `start_candidates`
    (the DLS solutions from `seeds`, then the eight closed-form branches) is tracked through
    the trajectory; the one with the least mean tracking error (position in metres plus
    `ROT_WEIGHT` x rotation in radians) wins. Ties within `START_TIE_MARGIN` go to the first
    candidate in that fixed order (`first_within_margin`), never to a continuous score, so the
    choice does not flip with float32 rounding, and a seed passed first (the home joints, a
    real arm's current joints) wins among equally good branches.

    This is the one place a start branch is chosen. The planner (`adapt.feasible`) chooses it
    once per trajectory and carries it with the plan; the rollouts and the adapters start from
    the carried joints and call this only for a trajectory that comes without them.
    """
    traj = jnp.asarray(traj, jnp.float32)
    sols = start_candidates(traj[0, :6], seeds, iters)
    paths = jax.vmap(lambda q0: track(q0, traj, dt))(sols)  # [S + 8, T, 6]
    err = jax.vmap(jax.vmap(pose_error, in_axes=(0, 0)), in_axes=(0, None))(paths, traj[:, :6])
    cost = jnp.mean(
        jnp.linalg.norm(err[..., :3], axis=-1)
        + ROT_WEIGHT * jnp.linalg.norm(err[..., 3:], axis=-1),
        axis=1,
    )
    return sols[first_within_margin(cost)]


def start_mismatch(q0: jax.Array, row: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`(position error m, rotation error rad)` of start joints `q0 [6]` against the first
    trajectory row `row [>=6]`: how far a carried start is from being an IK solution of it."""
    err = pose_error(jnp.asarray(q0, jnp.float32), jnp.asarray(row, jnp.float32)[:6])
    return jnp.linalg.norm(err[:3]), jnp.linalg.norm(err[3:])


def tcp_pose7(q: jax.Array) -> jax.Array:
    """`[6]` tcp pose (position, axis-angle) in the anchor frame for joints `q [6]`."""
    pos, rot, _ = rm65.tcp_pose_and_jacobian(q)
    return jnp.concatenate([pos, matrix_to_axis_angle(rot)])
