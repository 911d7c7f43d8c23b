"""Task progress and success detectors, computed from simulator state (anchor frame, SI units).

Each task defines its own (`cia_jax.tasks`, the family modules' docstrings give the paper's
criteria, Sec. 4.1): progress is the grasped object's lift (metres), a drawer's slide travel
(metres, 0 = closed), a door's hinge angle (radians, 0 = closed) or the fraction of marks
erased; success is read off the progress series. These are the generic entry points the
rollouts call.
"""

from __future__ import annotations

import jax

from cia_jax import tasks
from cia_jax.sim import scenes
from cia_jax.tasks.wipe import ERASE_RADIUS  # noqa: F401 (re-exported for the tests)


def progress(task: str, qpos: jax.Array, qpos0: jax.Array, erased: jax.Array) -> jax.Array:
    """Scalar task progress from `qpos [nq]`, the start `qpos0` and the erased marks."""
    return tasks.get(task).progress(scenes.ids(task), qpos, qpos0, erased)


def erase_marks(
    task: str,
    erased: jax.Array,
    marks: jax.Array,
    con_pos: jax.Array,
    con_touch: jax.Array,
) -> jax.Array:
    """Marks erased so far (only wiping erases any: `tasks.wipe`).

    Args:
      erased: `[N_MARKS]` bool so far.
      marks: `[N_MARKS, 2]` mark xy, anchor frame.
      con_pos: `[N, 3]` contact points.
      con_touch: `[N]` bool, the row is a touching hand-object contact.

    Returns:
      `[N_MARKS]` bool.
    """
    return tasks.get(task).erase_marks(erased, marks, con_pos, con_touch)


def success(task: str, prog: jax.Array, layout: scenes.Layout, dt: float) -> jax.Array:
    """Bool success from the progress series `prog [T]` sampled every `dt` seconds."""
    return tasks.get(task).success(prog, layout, dt)
