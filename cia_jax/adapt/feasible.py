"""Feasible plans: a generated trajectory filtered through the arm's own controller limits.

TrajGAN samples (and their semantic edits) are demonstration-like tcp paths, but nothing in
the generator bounds how fast the arm's joints would have to move to follow them: an edit can
ask for more than the vendor joint speeds, and the streaming checks (`hardware.safety`)
rightly refuse such a path before anything moves. The paper's robot (Sec. 4.1) executes what
its controller can track; we make that explicit and checkable:

    q_0 = IK(traj[0]) on the branch that follows traj best  (`control.start_joints`)
    q_t = ik_step(q_{t-1}, traj[t], speed_scale * dt)   (joint position and speed limits)
    plan[t] = (tcp_pose(q_t), traj[t, 6])

i.e. the joint path the simulated controller itself commands, at `speed_scale` (< 1) of the
vendor speed limits, mapped back to tcp poses. A plan is therefore reachable frame to frame
and within the speed limits by construction (up to the interpolation between frames the
streaming adapters do, which the margin `1 - speed_scale` covers for all but extreme jumps;
the safety checks still run on every plan), it is what the MJX rollout
ranks and what the adapter receives, and where the generated path was already feasible the
plan equals it to the IK tolerance. This is a departure from the paper, which sends `G(v)`
itself (the paper's host loop, docs/design.md): recorded in the execution log as `trajectory` (the plan) next
to `generated` (`G(v)`).

The plan's start joints are chosen here once (`control.start_joints` on the generated path)
and carried with the plan (`feasible_plan_and_start`): the rollouts and the adapters start
from them instead of searching the branch again on the plan, where several branches can
track equally well and a re-search could pick another one than the plan was built on.

Pure and jittable: `feasible_plan(traj, dt)`; `feasible_plans` is its `vmap`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from cia_jax.sim import control, rollout

# Fraction of the vendor joint speed limits a plan may use. The streaming adapters interpolate
# the plan linearly in Cartesian space at 20 ms, and the joint path under a straight tcp segment
# is not the straight joint segment the plan was built from: on fast 80 ms rows the joint speeds
# of the streamed path measured up to 1.44x the plan's (tests/adapt/test_feasible.py's jumps);
# 0.75 keeps 10-15 cm-per-row jumps inside the limits.
SPEED_SCALE = 0.75


def plan_start(traj: jax.Array, dt: float, speed_scale: float = SPEED_SCALE) -> jax.Array:
    """`[6]` joints (radians) the plan of `traj [steps, >=6]` starts from: the start branch
    (`control.start_joints`) at the plan's period `speed_scale * dt`."""
    return control.start_joints(
        jnp.asarray(traj, jnp.float32), rollout.ik_seeds(), speed_scale * dt
    )


def plan_joints(traj: jax.Array, dt: float, speed_scale: float = SPEED_SCALE) -> jax.Array:
    """`[steps, 6]` joint commands (radians) the controller gives for `traj [steps, >=6]`.

    Args:
      traj: `[steps, 7]` tcp position (metres), axis-angle (radians), gripper; anchor frame.
      dt: control period, seconds (one trajectory row).
      speed_scale: fraction of `rm65.JOINT_SPEED_MAX` allowed.
    """
    traj = jnp.asarray(traj, jnp.float32)
    return control.track(plan_start(traj, dt, speed_scale), traj, speed_scale * dt)


def feasible_plan_and_start(
    traj: jax.Array, dt: float, speed_scale: float = SPEED_SCALE
) -> tuple[jax.Array, jax.Array]:
    """`(plan [steps, 7], start [6])`: the tcp poses of `plan_joints` with the gripper column of
    `traj`, and the joints of the plan's first row (`plan_joints(...)[0]`, an exact IK
    solution of `plan[0]`). The start travels with the plan to the rollouts and the adapters,
    so everything that executes the plan starts on the branch the plan was built on."""
    qs = plan_joints(traj, dt, speed_scale)
    poses = jax.vmap(control.tcp_pose7)(qs)
    plan = jnp.concatenate([poses, jnp.asarray(traj, jnp.float32)[:, 6:7]], axis=1)
    return plan, qs[0]


def feasible_plan(traj: jax.Array, dt: float, speed_scale: float = SPEED_SCALE) -> jax.Array:
    """`[steps, 7]` plan: the tcp poses of `plan_joints` and the gripper column of `traj`."""
    return feasible_plan_and_start(traj, dt, speed_scale)[0]


@functools.partial(jax.jit, static_argnames=("dt", "speed_scale"))
def feasible_plans_and_starts(
    trajs: jax.Array, dt: float, speed_scale: float = SPEED_SCALE
) -> tuple[jax.Array, jax.Array]:
    """Batched `feasible_plan_and_start`: `[B, steps, 7] -> ([B, steps, 7], [B, 6])` (jitted)."""
    return jax.vmap(lambda t: feasible_plan_and_start(t, dt, speed_scale))(trajs)


@functools.partial(jax.jit, static_argnames=("dt", "speed_scale"))
def feasible_plans(trajs: jax.Array, dt: float, speed_scale: float = SPEED_SCALE) -> jax.Array:
    """Batched `feasible_plan`: `[B, steps, 7] -> [B, steps, 7]` (jitted)."""
    return jax.vmap(lambda t: feasible_plan(t, dt, speed_scale))(trajs)


__all__ = [
    "SPEED_SCALE",
    "plan_start",
    "plan_joints",
    "feasible_plan",
    "feasible_plan_and_start",
    "feasible_plans",
    "feasible_plans_and_starts",
]
