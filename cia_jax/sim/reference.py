"""Scripted reference trajectories and the scripted failures, from the task registry.

`reference_trajectory(task, layout, steps)` is the task's own scripted motion
(`cia_jax.tasks.TASKS[task].reference`, written from the known scene geometry of a layout;
`cia_jax/tasks/motion.py` describes the waypoints and hand orientations). They exist to check
that the scenes, the controller and the success detectors work together (a correct script
succeeds, a shifted one fails), and as sanity baselines; the learned pipeline never sees them.
`scripted_executions` derives the scripted failures from it with the task's phase times and
failure offset (`Task.phase_times`, `Task.offset`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cia_jax import tasks
from cia_jax.tasks import Layout

SCRIPTED = ("reference", "static", "reach_hold", "partial", "offset")


def reference_trajectory(task: str, layout: Layout, steps: int) -> jax.Array:
    """`[steps, 7]` scripted trajectory for `layout` (pure; vmappable over layouts)."""
    return tasks.get(task).reference(layout, steps)


def held_after(traj: jax.Array, frac: float) -> jax.Array:
    """`traj [steps, 7]` up to the row at time fraction `frac`, that row held afterwards."""
    i = int(round(frac * (traj.shape[0] - 1)))
    return traj.at[i:].set(traj[i])


def scripted_executions(task: str, layout: Layout, steps: int) -> dict[str, jax.Array]:
    """`{name: [steps, 7]}` scripted executions of one layout, successful and failed:
    `reference` (the scripted motion, succeeds), `static` (the hand stays at the start pose),
    `reach_hold` (reaches the object / handle / board, holds there), `partial` (stops midway
    through the manipulation), `offset` (the reference 5 cm off the object, `Task.offset`).
    Which succeed is for the simulator's success detector to say."""
    t = tasks.get(task)
    ref = t.reference(layout, steps)
    on, end = t.phase_times
    return {
        "reference": ref,
        "static": held_after(ref, 0.0),
        "reach_hold": held_after(ref, on),
        "partial": held_after(ref, 0.5 * (on + end)),
        "offset": shifted(ref, t.offset),
    }


def shifted(traj: jax.Array, offset) -> jax.Array:
    """`traj [steps, 7]` with its positions shifted by `offset [3]` metres (anchor frame)."""
    return traj.at[:, :3].add(jnp.asarray(offset, traj.dtype))
