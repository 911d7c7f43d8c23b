"""The task scenes: compiled models, model ids and layout application, read from the registry.

A scene is one compiled model per task (static structure) built from the task's MJCF parts
(`cia_jax.tasks.TASKS[task].scene_parts`) around the arm and hand (`model.mjcf`); a `Layout`
is a pytree of the parameters that vary between episodes, drawn by the pure
`sample_layout(task, key)` from the task's ranges (shared with the human-demo generator).
`apply_layout` writes a layout into an `mjx.Model` (the arm and hand at home, then the task's
own `apply_layout`: body positions, geom sizes, masses, joint ranges) and returns the initial
`qpos`; it is pure and vmappable, so one compiled rollout serves every layout. `ids(task)` is
the frozen `SceneIds` record of the model's ids, looked up once.

Contacts exist only through explicit pairs: hand geoms with the task object (grasp object,
drawer handle, door handle, wiping board), and the grasp object with the table and the floor.
"""

from __future__ import annotations

import functools
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from cia_jax import tasks
from cia_jax.sim import hand, model
from cia_jax.tasks import N_MARKS, Layout, SceneIds, check_task  # noqa: F401 (re-exported)

HAND_FINGERS = ("index", "middle", "ring", "pinky", "thumb")  # hand joint name prefixes


def sample_layout(task: str, key: jax.Array) -> Layout:
    """Draws a layout of `task` from its ranges (pure; vmap over keys for a batch)."""
    return tasks.get(task).sample_layout(key)


def closed_handle_pos(task: str, layout: Layout) -> jax.Array:
    """Handle position `[3]` with the drawer / door closed (the target for the other tasks)."""
    return tasks.get(task).closed_handle_pos(layout)


def contact_target(task: str, layout: Layout) -> jax.Array:
    """The point `[3]` (anchor frame) the hand must close on: object centre, handle, board."""
    check_task(task)
    return layout.target


def scene_parts(task: str) -> tuple[str, str]:
    """`(worldbody, contact)` MJCF fragments of `task` at a nominal layout."""
    return tasks.get(task).scene_parts(hand.hand_geom_names())


def mjcf(task: str) -> str:
    """The MJCF text of `task`'s scene at the nominal layout."""
    return model.mjcf(*scene_parts(task), name=f"rm65_{task}")


def task_cache(fn):
    """`functools.cache` for a function of `(task name, ...)`, keyed by the registered `Task`
    record rather than its name, so that a task registered again under a name (a test's
    variant) never reads another's cached model or compiled function."""
    cached = functools.cache(lambda t, *args, **kwargs: fn(t.name, *args, **kwargs))

    @functools.wraps(fn)
    def wrapper(task: str, *args, **kwargs):
        return cached(tasks.get(task), *args, **kwargs)

    return wrapper


@task_cache
def mj_model(task: str) -> mujoco.MjModel:
    """Compiled MuJoCo model of `task` at the nominal layout (cached; treat as read-only)."""
    return mujoco.MjModel.from_xml_string(mjcf(task))


@task_cache
def mjx_model(task: str) -> mjx.Model:
    """`mjx.put_model(mj_model(task))` (cached; built eagerly even when first called in a trace)."""
    with jax.ensure_compile_time_eval():
        return mjx.put_model(mj_model(task))


@task_cache
def ids(task: str) -> SceneIds:
    """Static ids (Python ints / read-only numpy arrays) of the scene's named elements."""
    m = mj_model(task)
    arm = np.array([m.jnt_qposadr[m.joint(f"joint{i + 1}").id] for i in range(6)])
    hand_geoms = np.array([m.geom(n).id for n in hand.hand_geom_names()])
    for a in (arm, hand_geoms):
        a.setflags(write=False)
    hand_qpos = {
        n: int(m.jnt_qposadr[m.joint(n).id])
        for n in [m.joint(j).name for j in range(m.njnt)]
        if m.joint(n).name.split("_")[0] in HAND_FINGERS
    }
    return SceneIds(
        tcp=m.site("tcp").id,
        palm=m.geom("palm").id,
        hand_geoms=hand_geoms,
        arm_qpos=arm,
        hand_qpos=types.MappingProxyType(hand_qpos),
        obj=tasks.get(task).object_ids(m),
    )


def initial_hand_qpos(task: str) -> dict[str, float]:
    """Hand joint positions at the open pose (thumb pre-rotated)."""
    return {
        n: (float(hand.OPEN_POSE[-1]) if n == "thumb_rot" else 0.0) for n in ids(task).hand_qpos
    }


def apply_layout(task: str, m: mjx.Model, layout: Layout) -> tuple[mjx.Model, jax.Array]:
    """Writes `layout` into the model; returns `(model, qpos0 [nq])` (arm at `model.HOME_Q`).

    Pure and vmappable over `layout` (and `m`).
    """
    t, i = tasks.get(task), ids(task)
    qpos = jnp.asarray(mj_model(task).qpos0, jnp.float32)
    qpos = qpos.at[i.arm_qpos].set(jnp.asarray(model.HOME_Q, jnp.float32))
    for n, v in initial_hand_qpos(task).items():
        qpos = qpos.at[i.hand_qpos[n]].set(v)
    m, qpos = t.apply_layout(i, m, layout, qpos)
    return _refresh_bounds(task, m), qpos


def _refresh_bounds(task: str, m: mjx.Model) -> mjx.Model:
    """Recomputes `geom_rbound` / `geom_aabb` of the geoms whose size a layout sets.

    MuJoCo C culls every explicit pair whose bounding spheres (`geom_rbound` + margin) do not
    overlap before running the narrow phase, so a geom grown by the layout must grow its
    bounding sphere too, or its contacts silently vanish in `mj_step` (MJX runs every pair).
    Sphere: r; capsule: r + half-length; box: |half-sizes| (MuJoCo's definitions).
    """
    gids = tasks.get(task).resized_geoms(ids(task))
    if not gids:
        return m
    types_ = mj_model(task).geom_type
    rbound, aabb = m.geom_rbound, m.geom_aabb
    for g in gids:
        s = m.geom_size[g]
        t = types_[g]
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            rb, half = s[0], jnp.stack([s[0], s[0], s[0]])
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            rb, half = s[0] + s[1], jnp.stack([s[0], s[0], s[0] + s[1]])
        elif t == mujoco.mjtGeom.mjGEOM_BOX:
            rb, half = jnp.linalg.norm(s), s
        else:
            raise ValueError(
                f"_refresh_bounds: task {task!r} resizes geom {g} of unsupported type {t}"
            )
        rbound = rbound.at[g].set(rb)
        aabb = aabb.at[g].set(jnp.concatenate([jnp.zeros(3, aabb.dtype), half]))
    return m.replace(geom_rbound=rbound, geom_aabb=aabb)


# geom_rbound / geom_aabb must travel with geom_size: MuJoCo C culls pairs with them.
LAYOUT_FIELDS = (
    "body_pos",
    "geom_size",
    "geom_pos",
    "body_mass",
    "body_inertia",
    "jnt_range",
    "geom_rbound",
    "geom_aabb",
)


def to_mj_model(task: str, m: mjx.Model, fields=LAYOUT_FIELDS) -> mujoco.MjModel:
    """A fresh `mujoco.MjModel` of `task` with `fields` copied from the (laid-out) mjx model."""
    out = mujoco.MjModel.from_xml_string(mjcf(task))
    for f in fields:
        getattr(out, f)[...] = np.asarray(getattr(m, f), np.float64)
    return out
