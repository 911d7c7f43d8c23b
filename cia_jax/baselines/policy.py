"""State/action encoding and autoregressive rollout shared by the BC and CQL baselines.

A trajectory `tau [T, 7]` (tcp position in the anchor frame, metres; axis-angle rotation,
radians; gripper in [0, 1]) is read as a sequence of `T - 1` transitions. Row `t` is the pose
the robot is commanded to at step `t`, and the action that leads from row `t` to row `t + 1` is
the 7-d vector

    a_t = (p_{t+1} - p_t  [3, metres],  log(R_{t+1} R_t^T)  [3, axis-angle, radians],
           g_{t+1}  [1, in [0, 1]]),

i.e. a position increment, a rotation *increment* (in the anchor frame) and the next gripper
command (the paper's "seven-dimensional actions", Sec. 4.1.2 / 4.2). Rotation increments are
small and smooth for every demonstration, so a regressor's error on them is a small rotation
error, whereas a regressed *absolute* axis-angle jumps between steps (and across the +-pi
branch cut of a downward-pointing tool), which asks the joints for more than their speed
limits. The observation of step `t` depends on the baseline (`features`):

- `"bc"`: `(c [3], p_t [3])`, the object's contact point and the end-effector position, exactly
  the paper's BC input (Sec. 4.2);
- `"cql"`: `(c [3], p_t [3], g_t [1], t / (T - 1) [1])`. CQL needs a Markov state for its
  Bellman backup and the per-step rewards depend on task progress, so the gripper state and
  the normalised time are added (a departure from the paper's two-input description, stated
  here and in the report).

The policies are executed open loop on the adapter (which takes a whole trajectory), so the
state is built from the *commanded* pose: a rollout starts at `start [7]` and feeds every
predicted row back as the next state (`rollout`). Every method starts from a real row of its
own training data chosen the same way, the medoid of the data set's start rows
(`medoid_start`): an average of start poses is in general no pose any demonstration had (the
mean of axis-angles is not a rotation between them).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from cia_jax.kinematics.rotations import axis_angle_to_matrix, matrix_to_axis_angle

OBS_DIMS = {"bc": 6, "cql": 8}
ACT_DIM = 7
ROT_METRES_PER_RAD = 0.1
"""Weight of a rotation angle against a position distance in `medoid_start` (m per rad)."""

_ACTIVATIONS = {"relu": nn.relu, "tanh": jnp.tanh, "identity": lambda x: x}


class MLP(nn.Module):
    """Fully connected layers `features` (the last one is the output, no activation)."""

    features: Sequence[int]
    activation: str = "relu"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = _ACTIVATIONS[self.activation]
        for i, f in enumerate(self.features):
            x = nn.Dense(f, name=f"fc{i}")(x)
            if i < len(self.features) - 1:
                x = act(x)
        return x


def observation(features: str, contact: jax.Array, row: jax.Array, t: jax.Array, steps: int):
    """Observation `[OBS_DIMS[features]]` of commanded row `row [7]` at step `t` (see module)."""
    if features == "bc":
        return jnp.concatenate([contact, row[:3]])
    frac = jnp.asarray(t, jnp.float32)[None] / max(steps - 1, 1)
    return jnp.concatenate([contact, row[:3], row[6:7], frac])


def rotation_increment(r0: jax.Array, r1: jax.Array) -> jax.Array:
    """`[..., 3]` axis-angle of `R(r1) R(r0)^T` (the anchor-frame rotation from `r0` to `r1`)."""
    m0, m1 = axis_angle_to_matrix(r0), axis_angle_to_matrix(r1)
    return matrix_to_axis_angle(m1 @ jnp.swapaxes(m0, -1, -2))


def nearest_equivalent(r: jax.Array, ref: jax.Array) -> jax.Array:
    """The axis-angle `[3]` of the same rotation as `r [3]` nearest to `ref [3]`: one of
    `(theta + 2 pi k) n`, `k in {-1, 0, 1}` (keeps a rollout's rotation channel continuous)."""
    theta = jnp.linalg.norm(r)
    axis = r / jnp.maximum(theta, 1e-9)
    cands = jnp.stack([r, axis * (theta - 2 * jnp.pi), axis * (theta + 2 * jnp.pi)])
    best = cands[jnp.argmin(jnp.linalg.norm(cands - ref, axis=1))]
    return jnp.where(theta < 1e-9, r, best)


def transitions(features: str, traj: jax.Array, contact: jax.Array):
    """`(obs [T-1, O], act [T-1, 7], next_obs [T-1, O])` of one trajectory `traj [T, 7]`."""
    steps = traj.shape[0]
    t = jnp.arange(steps)
    obs = jax.vmap(lambda r, i: observation(features, contact, r, i, steps))(traj, t)
    drot = rotation_increment(traj[:-1, 3:6], traj[1:, 3:6])
    act = jnp.concatenate([traj[1:, :3] - traj[:-1, :3], drot, traj[1:, 6:7]], axis=-1)
    return obs[:-1], act, obs[1:]


def apply_action(row: jax.Array, action: jax.Array) -> jax.Array:
    """Next commanded row `[7]` from row `[7]` and action `[7]` (gripper clipped to [0, 1]);
    the new rotation `exp(drot) R(row)` is written as the axis-angle nearest the row's."""
    grip = jnp.clip(action[6:7], 0.0, 1.0)
    rot = matrix_to_axis_angle(axis_angle_to_matrix(action[3:6]) @ axis_angle_to_matrix(row[3:6]))
    return jnp.concatenate([row[:3] + action[:3], nearest_equivalent(rot, row[3:6]), grip])


def start_distances(starts: jax.Array) -> jax.Array:
    """`[N, N]` distances between start rows `starts [N, 7]`: position distance (metres) plus
    `ROT_METRES_PER_RAD` times the geodesic rotation angle (radians)."""
    dp = jnp.linalg.norm(starts[:, None, :3] - starts[None, :, :3], axis=-1)
    ang = jnp.linalg.norm(
        jax.vmap(lambda a: jax.vmap(lambda b: rotation_increment(a, b))(starts[:, 3:6]))(
            starts[:, 3:6]
        ),
        axis=-1,
    )
    return dp + ROT_METRES_PER_RAD * ang


def medoid_start(trajs: jax.Array) -> jax.Array:
    """`[7]` rollout start of a data set `trajs [N, T, 7]`: the start row `trajs[i, 0]` with
    the least summed `start_distances` to all other start rows (a real, reachable row; the
    same rule for every baseline)."""
    starts = jnp.asarray(trajs, jnp.float32)[:, 0]
    return starts[jnp.argmin(start_distances(starts).sum(1))]


def rollout(
    policy: Callable[[jax.Array], jax.Array],
    features: str,
    contact: jax.Array,
    start: jax.Array,
    steps: int,
) -> jax.Array:
    """`[steps, 7]` trajectory of `policy(obs [O]) -> action [7]` from `start [7]` (open loop).

    Args:
      policy: deterministic policy in physical units (jit-traceable).
      features: "bc" or "cql" (static).
      contact: `[3]` contact point of the scene (anchor frame, metres).
      start: `[7]` commanded start pose (row 0 of the returned trajectory).
      steps: trajectory length (static).
    """

    def step(row, t):
        nxt = apply_action(row, policy(observation(features, contact, row, t, steps)))
        return nxt, nxt

    _, rows = jax.lax.scan(step, start, jnp.arange(steps - 1))
    return jnp.concatenate([start[None], rows], axis=0)


__all__ = [
    "MLP",
    "OBS_DIMS",
    "ACT_DIM",
    "ROT_METRES_PER_RAD",
    "observation",
    "rotation_increment",
    "nearest_equivalent",
    "transitions",
    "apply_action",
    "start_distances",
    "medoid_start",
    "rollout",
]
