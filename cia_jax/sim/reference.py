"""Scripted reference trajectories, written from the known scene geometry of a layout.

Each task is a short list of waypoints `(time fraction, tcp position, hand yaw, gripper)`,
linearly interpolated to `steps` rows of `[7]` (tcp position in the anchor frame, axis-angle
rotation, gripper in [0, 1]). They exist to check that the scenes, the controller and the
success detectors work together (a correct script succeeds, a shifted one fails), and as
sanity baselines; the learned pipeline never sees them.

Hand orientations (anchor frame): `FINGERS_DOWN` has the palm facing forward (+x) and the
fingers pointing down, so the curled fingers hook under a horizontal bar or an object (the
grasp leans it forward by `GRASP_LEAN`, the drawers use it as is); `PALM_LEFT` has the fingers
forward and the palm facing +y, for the vertical door handle (yawing with the door by
`FRIDGE_YAW_RATIO` of its angle); the wipe points the open hand's fingertips down onto the
board at `WIPE_TILT`. `grasp_offset` puts a bar or object of radius / half-size `r` where the
curled fingers, the palm and the thumb enclose it (see `hand.py` for the hand frame).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics.rotations import matrix_to_axis_angle, rot_y, rot_z
from cia_jax.sim import hand, scenes

GRASP_LEAN = 0.3  # radians the grasping hand (fingers down, palm forward) leans forward
WIPE_TILT = 0.35  # radians the wiping hand (fingers) points down from horizontal
WIPE_PRESS = 0.006  # metres the fingers are pushed into the board
FRIDGE_YAW_RATIO = 0.7  # the hand yaws by this fraction of the door angle (0.6-0.85 all
# give >= 94 % scripted close_fridge success over 100 draws; 0.5 lost the arm to a joint limit)
DOOR_OPEN_TARGET = 1.25  # radians the scripted opening aims for (success needs 60 deg)
DOOR_CLOSE_TARGET = -0.06  # radians the scripted closing aims for (success needs < 5 deg;
# aiming past closed, into the hinge stop at -0.05, keeps pushing where the grip lags)
FRIDGE_PRE = 0.05  # metres the hand starts behind the handle, against the palm normal
PALM_LEFT = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
FINGERS_DOWN = np.diag([1.0, -1.0, -1.0])  # palm facing +x, fingers pointing down


def grasp_offset(r: jax.Array) -> jax.Array:
    """`[3]` from the tcp to the centre of a held object / bar of radius `r`, hand frame."""
    px = hand.PALM_HALF[0]
    z_inner = hand.FINGER_BASE_Z - 0.008  # inner face of the curled proximal phalanges
    return jnp.stack([px + r + 0.003, 0.0, z_inner - r - 0.10])


def _interp(steps: int, times, values) -> jax.Array:
    """Piecewise-linear `[steps, D]` through `values [W, D]` at fractions `times [W]`."""
    t = jnp.linspace(0.0, 1.0, steps)
    v = jnp.asarray(values)
    return jax.vmap(lambda col: jnp.interp(t, jnp.asarray(times), col), 1, 1)(v)


def _assemble(steps, times, pos, rots, grip) -> jax.Array:
    p = _interp(steps, times, jnp.stack(pos))
    g = _interp(steps, times, jnp.asarray(grip)[:, None])
    return jnp.concatenate([p, rots, g], axis=1)


def reference_trajectory(task: str, layout: scenes.Layout, steps: int) -> jax.Array:
    """`[steps, 7]` scripted trajectory for `layout` (pure; vmappable over layouts)."""
    lay = layout
    if task == "grasp":
        rot = rot_y(-GRASP_LEAN) @ jnp.asarray(FINGERS_DOWN)
        tcp = lay.target - rot @ grasp_offset(lay.half)
        pre = tcp - 0.06 * rot[:, 0] + jnp.array([0.0, 0.0, 0.03])
        up = tcp + jnp.stack([0.0, 0.0, lay.lift])
        times = [0.0, 0.25, 0.33, 0.45, 0.62, 1.0]
        pos = [pre, tcp, tcp, tcp, up, up]
        grip = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
        rots = jnp.broadcast_to(matrix_to_axis_angle(rot), (steps, 3))
    elif task in ("open_drawer", "close_drawer"):
        rot = jnp.asarray(FINGERS_DOWN)
        tcp = lay.target - rot @ grasp_offset(jnp.float32(scenes.HANDLE_RADIUS))
        pre = tcp - jnp.array([0.06, 0.0, 0.0])
        sign = 1.0 if task == "close_drawer" else -1.0
        moved = tcp + jnp.stack([sign * (lay.travel + 0.015), 0.0, 0.0])
        times = [0.0, 0.2, 0.3, 0.42, 0.85, 1.0]
        pos = [pre, tcp, tcp, tcp, moved, moved]
        grip = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
        rots = jnp.broadcast_to(matrix_to_axis_angle(rot), (steps, 3))
    elif task in ("open_fridge", "close_fridge"):
        a0 = lay.angle if task == "close_fridge" else jnp.float32(0.0)
        a1 = DOOR_CLOSE_TARGET if task == "close_fridge" else DOOR_OPEN_TARGET
        a1 = jnp.float32(a1)
        closed = scenes.closed_handle_pos(task, lay)
        n_arc = 8
        arc_t = np.linspace(0.42, 0.9, n_arc)
        angles = a0 + (a1 - a0) * jnp.linspace(0.0, 1.0, n_arc)

        def tcp_at(a):
            rot = rot_z(FRIDGE_YAW_RATIO * a) @ jnp.asarray(PALM_LEFT)
            h = scenes.door_handle_pos(closed, lay.door_width, a)
            return h - rot @ grasp_offset(jnp.float32(scenes.HANDLE_RADIUS)), rot

        tcp0, rot0 = tcp_at(a0)
        pre = tcp0 - FRIDGE_PRE * rot0[:, 0]
        arc = [tcp_at(a)[0] for a in angles]
        times = [0.0, 0.2, 0.3, *arc_t.tolist(), 1.0]
        pos = [pre, tcp0, tcp0, *arc, arc[-1]]
        grip = [0.0, 0.0, 0.0] + [1.0] * n_arc + [1.0]
        yaw_w = jnp.concatenate([jnp.stack([a0, a0, a0]), angles, angles[-1:]])
        yaw = _interp(steps, times, (FRIDGE_YAW_RATIO * yaw_w)[:, None])[:, 0]
        rots = jax.vmap(lambda y: matrix_to_axis_angle(rot_z(y) @ jnp.asarray(PALM_LEFT)))(yaw)
    else:  # wipe: open hand pitched down, fingertips pressed onto the board
        rot = rot_y(np.pi / 2 + WIPE_TILT)
        tip = jnp.array([0.004, 0.0, hand.FINGER_BASE_Z + 0.044 + 0.034])  # middle fingertip
        r_tip = 0.95 * hand.FINGERS[1][4]

        def at(y):
            t = jnp.stack([lay.target[0], y, lay.target[2] + r_tip - WIPE_PRESS])
            return t - rot @ (tip - jnp.array([0.0, 0.0, 0.10]))

        a = at(lay.target[1] + lay.stroke + 0.03)
        b = at(lay.target[1] - lay.stroke - 0.03)
        lift = jnp.array([0.0, 0.0, 0.06])
        times = [0.0, 0.15, 0.25, 0.55, 0.85, 1.0]
        pos = [a + lift, a + lift, a, b, a, a + lift]
        grip = [0.0] * 6
        rots = jnp.broadcast_to(matrix_to_axis_angle(rot), (steps, 3))
    return _assemble(steps, times, pos, rots, grip)


# Fractions of the reference's time where the hand first holds (grasp closed, handle hooked,
# fingertips on the board) and where the manipulation ends (the waypoint times above).
PHASE_TIMES = {
    "grasp": (0.45, 0.62),
    "open_drawer": (0.42, 0.85),
    "close_drawer": (0.42, 0.85),
    "open_fridge": (0.42, 0.9),
    "close_fridge": (0.42, 0.9),
    "wipe": (0.25, 0.85),
}
# A shift of 5 cm in the direction that takes the hand off the object / handle / marks.
OFFSETS = {
    "grasp": (0.0, 0.05, 0.0),
    "open_drawer": (-0.05, 0.0, 0.0),
    "close_drawer": (-0.05, 0.0, 0.0),
    "open_fridge": (0.0, -0.05, 0.0),
    "close_fridge": (0.0, -0.05, 0.0),
    "wipe": (0.05, 0.0, 0.0),
}
SCRIPTED = ("reference", "static", "reach_hold", "partial", "offset")


def held_after(traj: jax.Array, frac: float) -> jax.Array:
    """`traj [steps, 7]` up to the row at time fraction `frac`, that row held afterwards."""
    i = int(round(frac * (traj.shape[0] - 1)))
    return traj.at[i:].set(traj[i])


def scripted_executions(task: str, layout: scenes.Layout, steps: int) -> dict[str, jax.Array]:
    """`{name: [steps, 7]}` scripted executions of one layout, successful and failed:
    `reference` (the scripted motion, succeeds), `static` (the hand stays at the start pose),
    `reach_hold` (reaches the object / handle / board, holds there), `partial` (stops midway
    through the manipulation), `offset` (the reference 5 cm off the object, `OFFSETS`). Which
    succeed is for the simulator's success detector to say."""
    ref = reference_trajectory(task, layout, steps)
    on, end = PHASE_TIMES[task]
    return {
        "reference": ref,
        "static": held_after(ref, 0.0),
        "reach_hold": held_after(ref, on),
        "partial": held_after(ref, 0.5 * (on + end)),
        "offset": shifted(ref, OFFSETS[task]),
    }


def shifted(traj: jax.Array, offset) -> jax.Array:
    """`traj [steps, 7]` with its positions shifted by `offset [3]` metres (anchor frame)."""
    return traj.at[:, :3].add(jnp.asarray(offset, traj.dtype))
