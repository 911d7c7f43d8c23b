"""Feasible plans: a generated trajectory filtered through the arm's own controller limits.

TrajGAN samples (and their semantic edits) are demonstration-like tcp paths, but nothing in
the generator bounds how fast the arm's joints would have to move to follow them: an edit can
ask for more than the vendor joint speeds, and the streaming checks (`hardware.safety`)
rightly refuse such a path before anything moves. The paper's robot (Sec. 4.1) executes what
its controller can track; we make that explicit and checkable:

    goal = within_reach(traj)                           (the elbow kept bent, below)
    q_0 = IK(goal[0]) on the branch that follows goal best  (`control.start_joints`)
    q_t = ik_step(q_{t-1}, goal[t], speed_scale * dt)   (joint position and speed limits)
    plan[t] = (tcp_pose(q_t), traj[t, 6])

i.e. the joint path the simulated controller itself commands, at `speed_scale` (< 1) of the
vendor speed limits, mapped back to tcp poses. `within_reach` first moves every row whose wrist
centre lies farther from the shoulder than the arm reaches with the elbow bent by
`ELBOW_MARGIN` onto that sphere (its tool axis first turned about the tcp by up to `MAX_TILT`,
then what is left along the line to the shoulder): where a
generated path asks for more than the arm's reach (the door's outer side on close_fridge, the
far drawer handles), the controller alone would stretch the elbow straight, where the tcp
Jacobian loses a rank, cross to the other elbow branch and chatter between rows; the streamed
Cartesian path through that region has no well-defined joint path and the safety checks'
IK jumped on it (joint 3 at up to 523 deg/s against its 225: the default runs of 2026-12-22
refused `G(v_init)` in 7 / 22 / 16 / 1 / 18 / 0 of 30 trials on grasp / open_drawer /
close_drawer / open_fridge / close_fridge / wipe, 52 of those 64 plans with the elbow within
5 deg of straight).

A plan is therefore reachable frame to frame and within the speed limits by construction (up
to the interpolation between frames the streaming adapters do, which the margin
`1 - speed_scale` covers for all but extreme jumps; the safety checks still run on every
plan), it is what the MJX rollout ranks and what the adapter receives, and where the generated
path was already feasible and within reach the plan equals it to the IK tolerance. This is a
departure from the paper, which sends `G(v)` itself (the paper's host loop, docs/design.md):
recorded in the execution log as `trajectory` (the plan) next to `generated` (`G(v)`).

The plan's start joints are chosen here once (`control.start_joints` on `within_reach` of the
generated path) and carried with the plan (`feasible_plan_and_start`): the rollouts and the
adapters start from them instead of searching the branch again on the plan, where several
branches can track equally well and a re-search could pick another one than the plan was
built on.

Pure and jittable: `feasible_plan(traj, dt)`; `feasible_plans` is its `vmap`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics import rm65
from cia_jax.kinematics.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from cia_jax.sim import control, rollout

# Fraction of the vendor joint speed limits a plan may use. The streaming adapters interpolate
# the plan linearly in Cartesian space at 20 ms, and the joint path under a straight tcp segment
# is not the straight joint segment the plan was built from: on fast 80 ms rows the joint speeds
# of the streamed path measured up to 1.44x the plan's (tests/adapt/test_feasible.py's jumps).
# 0.75 kept 10-15 cm-per-row jumps inside the limits, but of the G(v_init) plans of the default
# runs (with `within_reach`) the streaming checks still refused 10 of 30 on open_drawer (joint 3
# at 1.03-1.27x its limit); 0.65 leaves 2 (grasp 5 -> 1, close_drawer 4 -> 3, close_fridge
# 2 -> 1), for 1-2 mm more mean distance between plan and G(v).
SPEED_SCALE = 0.65
# Least elbow bend (radians from straight, |q3|) a plan's rows ask for (`within_reach`): the
# tcp Jacobian's least singular value grows with it (0.024 at 15 deg, 0.032 at 20 deg, 0.047 at
# 30 deg, against the DLS damping 0.03), and it costs 7 mm of the wrist's 466 mm reach. On the
# default runs' G(v_init), the plans the streaming safety checks accept, with 10 / 20 / 30 deg:
# close_fridge 12 (none) -> 21 / 28 / 30 of 30, open_drawer 8 -> 14 / 20 / 22 (speed scale 0.75).
ELBOW_MARGIN = float(np.deg2rad(20.0))
# Most a row's tool axis is turned about the tcp to bring its wrist centre within reach before
# the tcp itself is moved (`within_reach`). Moving the tcp takes the hand off where the
# generator put it: on close_fridge the open door's handle lay 5-10 cm beyond reach for the
# generated hand orientation in the trials with no success, and on close_drawer the pulled end
# of the push slid back along the reach sphere while the hand was hooked, reopening the drawer
# 1-6 cm (failed candidates retracted 2.1 cm after their farthest planned row, G(v) itself
# 0.7 cm). On the G(v_init) of close_fridge's default run (Zen 5, 2026-12-24) rows move by more
# than 1 mm in 19 of 30 trials (up to 16 cm) without the turn, 5 (up to 4.9 cm) with 30 deg,
# none with 45 deg; adaptation with 2 iterations, close_fridge 0.50 / 0.70 / 0.77 and
# close_drawer 0.70 / 0.73 / 0.73 at 0 / 30 / 45 deg (README, "Adapt"). The turn follows the
# overreach row by row: a path 30 cm past reach turns the hand so fast between rows that the
# 20 ms stream's IK between them is refused by the safety checks (tests/adapt/test_feasible.py
# streams one 20 cm past; the generated paths of the default runs reached at most 16 cm past).
MAX_TILT = float(np.deg2rad(45.0))


def tilt_into_reach(x: jax.Array, reach: float, max_tilt: float = MAX_TILT) -> jax.Array:
    """Row `x [>=6]` (tcp position, axis-angle, ...) with its tool axis turned about the tcp,
    towards the shoulder-to-tcp line, by the least angle, at most `max_tilt` radians, that
    brings the wrist centre within `reach` of the shoulder; rows already within reach, and
    every column but the rotation, are returned unchanged.

    The wrist centre is `tcp - L z` (`L = rm65.WRIST_TO_TCP`, `z` the tool axis), so with
    `u = tcp - shoulder`, `d = |u|`: `|tcp - L z - shoulder| <= reach` exactly when the angle
    between `z` and `u` is at most `arccos((d^2 + L^2 - reach^2) / (2 L d))`."""
    rot = axis_angle_to_matrix(x[3:6])
    u = x[:3] - jnp.asarray(rm65.SHOULDER_IN_ORIGIN, jnp.float32)
    d = jnp.maximum(jnp.linalg.norm(u), 1e-9)
    big_l, z = rm65.WRIST_TO_TCP, rot[:, 2]
    angle_ok = jnp.arccos(jnp.clip((d * d + big_l**2 - reach**2) / (2.0 * big_l * d), -1.0, 1.0))
    angle_now = jnp.arccos(jnp.clip(jnp.dot(z, u / d), -1.0, 1.0))
    axis = jnp.cross(z, u / d)
    n = jnp.linalg.norm(axis)
    tilt = jnp.where(n > 1e-6, jnp.clip(angle_now - angle_ok, 0.0, max_tilt), 0.0)
    turned = axis_angle_to_matrix(axis / jnp.maximum(n, 1e-9) * tilt) @ rot
    return jnp.where(tilt > 0.0, x.at[3:6].set(matrix_to_axis_angle(turned)), x)


def within_reach(
    traj: jax.Array, elbow_margin: float = ELBOW_MARGIN, max_tilt: float = MAX_TILT
) -> jax.Array:
    """`traj [steps, >=6]` with each row whose wrist centre (`rm65.wrist_centre_in_origin`) is
    farther from the shoulder than `rm65.wrist_reach(elbow_margin)` brought onto that sphere:
    first its tool axis turned about the tcp by up to `max_tilt` (`tilt_into_reach`), then,
    for what is left, its tcp moved along the shoulder-wrist line (the turned orientation
    kept); the gripper column is kept, and reachable rows are returned unchanged."""
    traj = jnp.asarray(traj, jnp.float32)
    reach = rm65.wrist_reach(elbow_margin)
    shoulder = jnp.asarray(rm65.SHOULDER_IN_ORIGIN, jnp.float32)

    def row(x):
        if max_tilt > 0.0:
            x = tilt_into_reach(x, reach, max_tilt)
        rot = axis_angle_to_matrix(x[3:6])
        rel = rm65.wrist_centre_in_origin(x[:3], rot) - shoulder
        dist = jnp.linalg.norm(rel)
        pull = rel * (jnp.minimum(1.0, reach / jnp.maximum(dist, 1e-9)) - 1.0)
        return x.at[:3].add(pull)

    return jax.vmap(row)(traj)


def plan_start(traj: jax.Array, dt: float, speed_scale: float = SPEED_SCALE) -> jax.Array:
    """`[6]` joints (radians) the plan of `traj [steps, >=6]` starts from: the start branch
    (`control.start_joints`) of `within_reach(traj)` at the plan's period `speed_scale * dt`."""
    return _start(within_reach(traj), dt, speed_scale)


def _start(goal: jax.Array, dt: float, speed_scale: float) -> jax.Array:
    """`plan_start` of a trajectory already `within_reach`."""
    return control.start_joints(goal, rollout.ik_seeds(), speed_scale * dt)


def plan_joints(traj: jax.Array, dt: float, speed_scale: float = SPEED_SCALE) -> jax.Array:
    """`[steps, 6]` joint commands (radians) the controller gives for `traj [steps, >=6]`.

    Args:
      traj: `[steps, 7]` tcp position (metres), axis-angle (radians), gripper; anchor frame.
      dt: control period, seconds (one trajectory row).
      speed_scale: fraction of `rm65.JOINT_SPEED_MAX` allowed.
    """
    goal = within_reach(traj)
    return control.track(_start(goal, dt, speed_scale), goal, speed_scale * dt)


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
    "ELBOW_MARGIN",
    "within_reach",
    "plan_start",
    "plan_joints",
    "feasible_plan",
    "feasible_plan_and_start",
    "feasible_plans",
    "feasible_plans_and_starts",
]
