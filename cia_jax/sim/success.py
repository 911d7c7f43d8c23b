"""Task progress and success detectors, computed from simulator state (anchor frame, SI units).

Progress per task: grasp, object lift above its start height (metres); drawers, slide travel
(metres, 0 = closed); fridge doors, hinge angle (radians, 0 = closed); wipe, fraction of marks
erased. Success (paper tasks, Sec. 4.1):

- grasp: lifted more than `LIFT_MIN` and held there for `HOLD_S` seconds;
- open_drawer: opened more than `DRAWER_OPEN_FRAC` of its travel; close_drawer: closed to less
  than `DRAWER_CLOSED` (at the end of the trajectory);
- open_fridge: door opened more than `DOOR_OPEN`; close_fridge: closed to less than
  `DOOR_CLOSED` (at the end);
- wipe: more than `WIPE_FRAC` of the marks erased.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.sim import scenes

LIFT_MIN = 0.05  # m
HOLD_S = 1.0  # s
DRAWER_OPEN_FRAC = 0.8
DRAWER_CLOSED = 0.01  # m
DOOR_OPEN = np.deg2rad(60.0)
DOOR_CLOSED = np.deg2rad(5.0)
WIPE_FRAC = 0.9
ERASE_RADIUS = 0.022  # m, a touching contact point erases marks this close (xy)


def progress(task: str, qpos: jax.Array, qpos0: jax.Array, erased: jax.Array) -> jax.Array:
    """Scalar task progress (see module docstring) from `qpos [nq]` and the start `qpos0`."""
    i = scenes.ids(task)
    if task == "grasp":
        z = i["obj_qpos"] + 2
        return qpos[z] - qpos0[z]
    if task == "wipe":
        return jnp.mean(erased.astype(jnp.float32))
    return qpos[i["obj_qpos"]]


def erase_marks(
    task: str,
    erased: jax.Array,
    marks: jax.Array,
    con_pos: jax.Array,
    con_touch: jax.Array,
) -> jax.Array:
    """Wipe: a mark is erased once a touching hand-board contact point passes within reach.

    Args:
      erased: `[N_MARKS]` bool so far.
      marks: `[N_MARKS, 2]` mark xy, anchor frame.
      con_pos: `[N, 3]` contact points.
      con_touch: `[N]` bool, the row is a touching hand-board contact.

    Returns:
      `[N_MARKS]` bool.
    """
    if task != "wipe":
        return erased
    d = jnp.linalg.norm(marks[:, None, :] - con_pos[None, :, :2], axis=-1)  # [M, N]
    return erased | jnp.any((d < ERASE_RADIUS) & con_touch[None, :], axis=1)


def success(task: str, prog: jax.Array, layout: scenes.Layout, dt: float) -> jax.Array:
    """Bool success from the progress series `prog [T]` sampled every `dt` seconds."""
    if task == "grasp":
        need = int(np.ceil(HOLD_S / dt))

        def run(c, above):
            c = jnp.where(above, c + 1, 0)
            return c, c

        _, runs = jax.lax.scan(run, jnp.int32(0), prog > LIFT_MIN)
        return jnp.max(runs) >= need
    if task == "open_drawer":
        return prog[-1] > DRAWER_OPEN_FRAC * layout.travel
    if task == "close_drawer":
        return prog[-1] < DRAWER_CLOSED
    if task == "open_fridge":
        return prog[-1] > DOOR_OPEN
    if task == "close_fridge":
        return prog[-1] < DOOR_CLOSED
    return prog[-1] > WIPE_FRAC
