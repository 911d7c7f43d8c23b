"""The six task scenes: MJCF bodies, layout sampling and layout application, in the anchor frame.

A scene is one compiled model per task (static structure); a `Layout` is a pytree of the
parameters that vary between episodes, drawn by the pure `sample_layout(task, key)` from the
ranges in `cia_jax.tasks.LAYOUT_RANGES` (shared with the human-demo generator). `apply_layout`
writes a layout into an `mjx.Model` (body positions, geom sizes, masses, joint ranges) and
returns the initial `qpos`; it is pure and vmappable, so one compiled rollout serves every
layout. Object shapes of the grasp task are three geoms of one free body; the unused two are
shrunk to 0.1 mm inside the used one, which keeps shapes static for MJX.

Contacts exist only through explicit pairs: hand geoms with the task object (grasp object,
drawer handle, door handle, wiping board), and the grasp object with the table and the floor.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from cia_jax.sim import hand, model
from cia_jax.tasks import LAYOUT_RANGES, check_task

N_MARKS = 8
SHAPES = ("box", "sphere", "capsule")
CAPSULE_ASPECT = 0.5  # capsule half-length / radius
MASS_RANGE = (0.05, 0.25)  # kg, grasp object
DRAWER_SIZES = ((0.15, 0.06), (0.20, 0.08))  # (half width, half height) of the two drawers
DOOR_HALF_HEIGHT = (0.22, 0.32)  # the two fridge sizes
HANDLE_STANDOFF = 0.05  # handle axis in front of the drawer front / door hinge line, metres
HANDLE_RADIUS = 0.01
TABLE_HALF = (0.25, 0.32, 0.02)
BOARD_HALF = (0.09, 0.17, 0.005)
MARK_SPREAD_X = 0.012  # marks lie within board_x +- this (and within the stroke along y)
HAND_FRICTION = "1.5 1.5 0.005 0.0001 0.0001"
BOARD_FRICTION = "0.3 0.3 0.005 0.0001 0.0001"
TABLE_FRICTION = "0.7 0.7 0.01 0.01 0.01"  # rolling friction keeps round objects put


@struct.dataclass
class Layout:
    """Parameters of one scene layout (anchor frame, metres, radians, kilograms).

    Every task fills every field (unused ones keep their defaults) so that layouts of one task
    stack into a batch with fixed shapes.

    Attributes:
      target: `[3]` contact target at the start: object centre / handle / board centre.
      table_z: table top height (grasp, wipe).
      shape: int32 index into `SHAPES` (grasp).
      half: object half-size (grasp: box half-edge, sphere and capsule radius).
      mass: object mass (grasp).
      lift: lift height the demonstrator uses (grasp; the reference trajectory uses it).
      travel: drawer slide travel.
      size_id: int32 drawer / fridge size variant (0 or 1).
      door_width: hinge-to-handle distance.
      angle: door opening the demonstrator uses (open) or the initial opening (close).
      stroke: wiping stroke half-length along y.
      marks: `[N_MARKS, 2]` xy of the marks on the board (wipe).
    """

    target: jax.Array
    table_z: jax.Array
    shape: jax.Array
    half: jax.Array
    mass: jax.Array
    lift: jax.Array
    travel: jax.Array
    size_id: jax.Array
    door_width: jax.Array
    angle: jax.Array
    stroke: jax.Array
    marks: jax.Array


def _u(key, lo_hi) -> jax.Array:
    lo, hi = lo_hi
    return jax.random.uniform(key, (), jnp.float32, lo, hi)


def sample_layout(task: str, key: jax.Array) -> Layout:
    """Draws a layout of `task` from `LAYOUT_RANGES` (pure; vmap over keys for a batch)."""
    r = LAYOUT_RANGES[check_task(task)]
    k = jax.random.split(key, 12)
    f0 = jnp.float32(0.0)
    lay = dict(
        target=jnp.zeros(3, jnp.float32), table_z=f0, shape=jnp.int32(0), half=f0, mass=f0,
        lift=f0, travel=f0, size_id=jnp.int32(0), door_width=f0, angle=f0, stroke=f0,
        marks=jnp.zeros((N_MARKS, 2), jnp.float32),
    )  # fmt: skip
    if task == "grasp":
        half, tz = _u(k[3], r["object_half"]), _u(k[2], r["table_z"])
        lay.update(
            target=jnp.stack([_u(k[0], r["object_x"]), _u(k[1], r["object_y"]), tz + half]),
            table_z=tz, half=half, shape=jax.random.randint(k[4], (), 0, 3),
            mass=_u(k[5], MASS_RANGE), lift=_u(k[6], r["lift"]),
        )  # fmt: skip
    elif task in ("open_drawer", "close_drawer"):
        lay.update(
            target=jnp.stack([_u(k[i], r[n]) for i, n in enumerate(("handle_x", "handle_y", "handle_z"))]),
            travel=_u(k[3], r["travel"]), size_id=jax.random.randint(k[4], (), 0, 2),
        )  # fmt: skip
    elif task in ("open_fridge", "close_fridge"):
        closed = jnp.stack(
            [_u(k[i], r[n]) for i, n in enumerate(("handle_x", "handle_y", "handle_z"))]
        )
        width, angle = _u(k[3], r["door_width"]), _u(k[4], r["angle"])
        lay.update(door_width=width, angle=angle, size_id=jax.random.randint(k[5], (), 0, 2))
        opening = angle if task == "close_fridge" else f0
        lay.update(target=door_handle_pos(closed, width, opening))
    else:  # wipe
        bx, by, tz = _u(k[0], r["board_x"]), _u(k[1], r["board_y"]), _u(k[2], r["table_z"])
        stroke = _u(k[3], r["stroke"])
        u = jax.random.uniform(k[4], (N_MARKS, 2), jnp.float32, -1.0, 1.0)
        marks = jnp.stack([bx + MARK_SPREAD_X * u[:, 0], by + stroke * u[:, 1]], axis=1)
        lay.update(
            target=jnp.stack([bx, by, tz + 2 * BOARD_HALF[2]]), table_z=tz, stroke=stroke,
            marks=marks,
        )  # fmt: skip
    return Layout(**lay)


def door_handle_pos(closed: jax.Array, width: jax.Array, angle: jax.Array) -> jax.Array:
    """Door handle `[3]` at opening `angle` (radians) given its closed position and door width.

    The hinge is at `closed + (HANDLE_STANDOFF, -width, 0)` with a vertical axis; opening
    rotates the handle toward the robot (-x).
    """
    hinge = closed + jnp.stack([HANDLE_STANDOFF, -width, 0.0])
    c, s = jnp.cos(angle), jnp.sin(angle)
    rel = jnp.stack([-HANDLE_STANDOFF * c - width * s, -HANDLE_STANDOFF * s + width * c, 0.0])
    return hinge + rel


def door_hinge_pos(task: str, layout: Layout) -> jax.Array:
    """Hinge position `[3]` of the fridge door of `layout`."""
    closed = closed_handle_pos(task, layout)
    return closed + jnp.stack([HANDLE_STANDOFF, -layout.door_width, 0.0])


def closed_handle_pos(task: str, layout: Layout) -> jax.Array:
    """Handle position `[3]` with the drawer / door closed."""
    if task in ("open_fridge", "close_fridge"):
        # invert door_handle_pos: rotate the handle back about the hinge by -angle
        opening = layout.angle if task == "close_fridge" else 0.0
        w, s = layout.door_width, HANDLE_STANDOFF
        c, sn = jnp.cos(opening), jnp.sin(opening)
        rel = jnp.stack([-s * c - w * sn, -s * sn + w * c, 0.0])
        hinge = layout.target - rel
        return hinge - jnp.stack([s, -w, 0.0])
    if task == "close_drawer":
        return layout.target + jnp.stack([layout.travel, 0.0, 0.0])
    return layout.target


def contact_target(task: str, layout: Layout) -> jax.Array:
    """The point `[3]` (anchor frame) the hand must close on: object centre, handle, board."""
    check_task(task)
    return layout.target


# --- MJCF -----------------------------------------------------------------------------------


def _pairs(geoms_a, geoms_b, friction: str, condim: int = 3) -> str:
    return "\n".join(
        f'<pair geom1="{a}" geom2="{b}" condim="{condim}" friction="{friction}"/>'
        for a in geoms_a
        for b in geoms_b
    )


def _table(name: str = "table") -> str:
    tx, ty, tz = TABLE_HALF
    legs = "".join(
        f'<geom type="box" pos="{sx * (tx - 0.02)} {sy * (ty - 0.02)} -0.4" size="0.015 0.015 0.38"'
        f' rgba="0.45 0.33 0.22 1"/>'
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    return (
        f'<body name="{name}" pos="0.4 -0.2 -0.1">'
        f'<geom name="{name}_top" type="box" pos="0 0 {-tz}" size="{tx} {ty} {tz}" '
        f'rgba="0.62 0.47 0.32 1"/>{legs}</body>'
    )


def scene_parts(task: str) -> tuple[str, str]:
    """`(worldbody, contact)` MJCF fragments of `task` at a nominal layout."""
    hg = hand.hand_geom_names()
    if task == "grasp":
        obj = ["obj_box", "obj_sphere", "obj_capsule"]
        body = _table() + (
            '<body name="object" pos="0.4 -0.2 0.03"><freejoint name="object_free"/>'
            '<inertial pos="0 0 0" mass="0.1" diaginertia="5e-5 5e-5 5e-5"/>'
            '<geom name="obj_box" type="box" size="0.03 0.03 0.03" rgba="0.85 0.2 0.2 1"/>'
            '<geom name="obj_sphere" type="sphere" size="0.0001" rgba="0.2 0.7 0.2 1"/>'
            '<geom name="obj_capsule" type="capsule" size="0.0001 0.0001" quat="0.7071068 '
            '0.7071068 0 0" rgba="0.2 0.3 0.85 1"/></body>'
        )
        contact = (
            _pairs(hg, obj, HAND_FRICTION)
            + _pairs(["table_top"], obj, TABLE_FRICTION, condim=6)
            + _pairs(["floor"], obj, TABLE_FRICTION)
        )
    elif task in ("open_drawer", "close_drawer"):
        hw, hh = DRAWER_SIZES[1]
        s, r = HANDLE_STANDOFF, HANDLE_RADIUS
        body = (
            f'<body name="cabinet" pos="0.5 -0.2 0.0">'
            f'<geom name="cabinet_shell" type="box" pos="0.19 0 0" size="0.18 {hw + 0.03} '
            f'{hh + 0.05}" rgba="0.8 0.78 0.72 1"/>'
            f'<geom name="cabinet_leg" type="box" pos="0.19 0 -0.45" size="0.17 {hw} 0.4" '
            f'rgba="0.7 0.68 0.62 1"/>'
            f'<body name="drawer"><joint name="drawer_slide" type="slide" axis="-1 0 0" '
            f'range="0 0.16" damping="6" armature="0.5"/>'
            f'<geom name="drawer_front" type="box" size="0.01 {hw} {hh}" mass="0.6" '
            f'rgba="0.55 0.6 0.68 1"/>'
            f'<geom name="drawer_box" type="box" pos="0.17 0 -0.01" size="0.16 {hw - 0.01} '
            f'{hh - 0.02}" mass="0.8" rgba="0.65 0.65 0.6 1"/>'
            f'<geom name="handle" type="capsule" fromto="{-s} -0.055 0 {-s} 0.055 0" size="{r}" '
            f'mass="0.05" rgba="0.15 0.15 0.15 1"/>'
            f'<geom name="handle_post" type="capsule" fromto="{-s} -0.055 0 -0.01 -0.055 0" '
            f'size="0.006" rgba="0.15 0.15 0.15 1"/>'
            f'<geom name="handle_post2" type="capsule" fromto="{-s} 0.055 0 -0.01 0.055 0" '
            f'size="0.006" rgba="0.15 0.15 0.15 1"/></body></body>'
        )
        contact = _pairs(hg, ["handle"], HAND_FRICTION)
    elif task in ("open_fridge", "close_fridge"):
        w, hz, s = 0.32, DOOR_HALF_HEIGHT[1], HANDLE_STANDOFF
        body = (
            f'<body name="fridge" pos="0.5 -0.46 0.1">'
            f'<geom name="fridge_shell" type="box" pos="0.27 {w / 2} 0" size="0.25 {w / 2 + 0.02} '
            f'{hz + 0.02}" rgba="0.9 0.9 0.92 1"/>'
            f'<body name="door"><joint name="door_hinge" type="hinge" axis="0 0 1" '
            f'range="-0.05 1.75" damping="0.6" armature="0.05"/>'
            f'<geom name="door_panel" type="box" pos="-0.012 {(w + 0.03) / 2} 0" '
            f'size="0.012 {(w + 0.03) / 2} {hz}" mass="1.5" rgba="0.82 0.85 0.9 1"/>'
            f'<geom name="door_handle" type="capsule" fromto="{-s} {w} -0.07 {-s} {w} 0.07" '
            f'size="{HANDLE_RADIUS}" mass="0.05" rgba="0.15 0.15 0.15 1"/></body></body>'
        )
        contact = _pairs(hg, ["door_handle"], HAND_FRICTION)
    else:  # wipe
        bx, by, bz = BOARD_HALF
        marks = "".join(
            f'<geom name="mark{i}" type="cylinder" pos="0 0 {bz}" size="0.008 0.0008" '
            f'rgba="0.1 0.1 0.1 1"/>'
            for i in range(N_MARKS)
        )
        body = _table() + (
            f'<body name="board" pos="0.4 -0.2 -0.1"><geom name="board" type="box" '
            f'pos="0 0 {bz}" size="{bx} {by} {bz}" rgba="0.95 0.95 0.95 1"/>{marks}</body>'
        )
        contact = _pairs(hg, ["board"], BOARD_FRICTION)
    return body, contact


@functools.cache
def mj_model(task: str) -> mujoco.MjModel:
    """Compiled MuJoCo model of `task` at the nominal layout (cached; treat as read-only)."""
    body, contact = scene_parts(check_task(task))
    return mujoco.MjModel.from_xml_string(model.mjcf(body, contact, name=f"rm65_{task}"))


@functools.cache
def mjx_model(task: str) -> mjx.Model:
    """`mjx.put_model(mj_model(task))` (cached; built eagerly even when first called in a trace)."""
    with jax.ensure_compile_time_eval():
        return mjx.put_model(mj_model(task))


@functools.cache
def ids(task: str) -> dict:
    """Static indices (Python ints / numpy arrays) of the scene's named elements."""
    m = mj_model(task)
    out = {
        "tcp": m.site("tcp").id,
        "hand_geoms": np.array([m.geom(n).id for n in hand.hand_geom_names()]),
        "palm": m.geom("palm").id,
        "arm_qpos": np.array([m.jnt_qposadr[m.joint(f"joint{i + 1}").id] for i in range(6)]),
        "hand_qpos": {
            n: int(m.jnt_qposadr[m.joint(n).id])
            for n in [m.joint(j).name for j in range(m.njnt)]
            if m.joint(n).name.split("_")[0] in ("index", "middle", "ring", "pinky", "thumb")
        },
    }
    if task == "grasp":
        out.update(
            table=m.body("table").id, body=m.body("object").id,
            obj_geoms=np.array([m.geom(f"obj_{s}").id for s in SHAPES]),
            obj_qpos=int(m.jnt_qposadr[m.joint("object_free").id]),
        )  # fmt: skip
    elif task in ("open_drawer", "close_drawer"):
        out.update(
            cabinet=m.body("cabinet").id, body=m.body("drawer").id,
            obj_geoms=np.array([m.geom("handle").id]),
            front=m.geom("drawer_front").id, box=m.geom("drawer_box").id,
            joint=m.joint("drawer_slide").id,
            obj_qpos=int(m.jnt_qposadr[m.joint("drawer_slide").id]),
        )  # fmt: skip
    elif task in ("open_fridge", "close_fridge"):
        out.update(
            fridge=m.body("fridge").id, body=m.body("door").id,
            obj_geoms=np.array([m.geom("door_handle").id]),
            panel=m.geom("door_panel").id, shell=m.geom("fridge_shell").id,
            obj_qpos=int(m.jnt_qposadr[m.joint("door_hinge").id]),
        )  # fmt: skip
    else:
        out.update(
            table=m.body("table").id, body=m.body("board").id,
            obj_geoms=np.array([m.geom("board").id]),
            marks=np.array([m.geom(f"mark{i}").id for i in range(N_MARKS)]),
        )  # fmt: skip
    return out


def initial_hand_qpos(task: str) -> dict[str, float]:
    """Hand joint positions at the open pose (thumb pre-rotated)."""
    return {
        n: (float(hand.OPEN_POSE[-1]) if n == "thumb_rot" else 0.0) for n in ids(task)["hand_qpos"]
    }


def apply_layout(task: str, m: mjx.Model, layout: Layout) -> tuple[mjx.Model, jax.Array]:
    """Writes `layout` into the model; returns `(model, qpos0 [nq])` (arm at `model.HOME_Q`).

    Pure and vmappable over `layout` (and `m`).
    """
    i = ids(task)
    base = mj_model(task)
    qpos = jnp.asarray(base.qpos0, jnp.float32)
    qpos = qpos.at[i["arm_qpos"]].set(jnp.asarray(model.HOME_Q, jnp.float32))
    for n, v in initial_hand_qpos(task).items():
        qpos = qpos.at[i["hand_qpos"][n]].set(v)
    body_pos, geom_size, geom_pos = m.body_pos, m.geom_size, m.geom_pos
    lay = layout
    if task == "grasp":
        h = lay.half
        body_pos = body_pos.at[i["table"]].set(
            jnp.stack([lay.target[0], lay.target[1], lay.table_z])
        )
        tiny = jnp.full(3, 1e-4)
        sizes = jnp.stack(
            [
                jnp.stack([h, h, h]),
                jnp.stack([h, 0.0, 0.0]),
                jnp.stack([h, CAPSULE_ASPECT * h, 0.0]),
            ]
        )
        onehot = jax.nn.one_hot(lay.shape, 3)[:, None]
        geom_size = geom_size.at[i["obj_geoms"]].set(onehot * sizes + (1 - onehot) * tiny)
        inertia = (
            lay.mass
            * h**2
            * jnp.stack([jnp.full(3, 2.0 / 3.0), jnp.full(3, 0.4), jnp.array([0.45, 0.3, 0.45])])[
                lay.shape
            ]
        )
        m = m.replace(
            body_mass=m.body_mass.at[i["body"]].set(lay.mass),
            body_inertia=m.body_inertia.at[i["body"]].set(inertia),
        )
        adr = i["obj_qpos"]
        qpos = qpos.at[adr : adr + 7].set(jnp.concatenate([lay.target, jnp.array([1.0, 0, 0, 0])]))
    elif task in ("open_drawer", "close_drawer"):
        closed = closed_handle_pos(task, lay)
        body_pos = body_pos.at[i["cabinet"]].set(closed + jnp.stack([HANDLE_STANDOFF, 0.0, 0.0]))
        hw = jnp.asarray([s[0] for s in DRAWER_SIZES])[lay.size_id]
        hh = jnp.asarray([s[1] for s in DRAWER_SIZES])[lay.size_id]
        geom_size = geom_size.at[i["front"]].set(jnp.stack([0.01, hw, hh]))
        geom_size = geom_size.at[i["box"]].set(jnp.stack([0.16, hw - 0.01, hh - 0.02]))
        m = m.replace(jnt_range=m.jnt_range.at[i["joint"]].set(jnp.stack([0.0, lay.travel])))
        if task == "close_drawer":
            qpos = qpos.at[i["obj_qpos"]].set(lay.travel)
    elif task in ("open_fridge", "close_fridge"):
        w = lay.door_width
        hz = jnp.asarray(DOOR_HALF_HEIGHT)[lay.size_id]
        body_pos = body_pos.at[i["fridge"]].set(door_hinge_pos(task, lay))
        geom_size = geom_size.at[i["panel"]].set(jnp.stack([0.012, (w + 0.03) / 2, hz]))
        geom_pos = geom_pos.at[i["panel"]].set(jnp.stack([-0.012, (w + 0.03) / 2, 0.0]))
        geom_size = geom_size.at[i["shell"]].set(jnp.stack([0.25, w / 2 + 0.02, hz + 0.02]))
        geom_pos = geom_pos.at[i["shell"]].set(jnp.stack([0.27, w / 2, 0.0]))
        geom_pos = geom_pos.at[i["obj_geoms"][0]].set(jnp.stack([-HANDLE_STANDOFF, w, 0.0]))
        if task == "close_fridge":
            qpos = qpos.at[i["obj_qpos"]].set(lay.angle)
    else:  # wipe
        body_pos = body_pos.at[i["table"]].set(
            jnp.stack([lay.target[0], lay.target[1], lay.table_z])
        )
        body_pos = body_pos.at[i["body"]].set(
            jnp.stack([lay.target[0], lay.target[1], lay.table_z])
        )
        rel = lay.marks - lay.target[None, :2]
        mz = jnp.full((N_MARKS, 1), 2 * BOARD_HALF[2])
        geom_pos = geom_pos.at[i["marks"]].set(jnp.concatenate([rel, mz], axis=1))
    m = m.replace(body_pos=body_pos, geom_size=geom_size, geom_pos=geom_pos)
    return _refresh_bounds(task, m), qpos


def _refresh_bounds(task: str, m: mjx.Model) -> mjx.Model:
    """Recomputes `geom_rbound` / `geom_aabb` of the geoms whose size a layout sets.

    MuJoCo C culls every explicit pair whose bounding spheres (`geom_rbound` + margin) do not
    overlap before running the narrow phase, so a geom grown by the layout must grow its
    bounding sphere too, or its contacts silently vanish in `mj_step` (MJX runs every pair).
    Sphere: r; capsule: r + half-length; box: |half-sizes| (MuJoCo's definitions).
    """
    i = ids(task)
    if task == "grasp":
        gids = list(i["obj_geoms"])
    elif task in ("open_drawer", "close_drawer"):
        gids = [i["front"], i["box"]]
    elif task in ("open_fridge", "close_fridge"):
        gids = [i["panel"], i["shell"]]
    else:
        return m
    types = mj_model(task).geom_type
    rbound, aabb = m.geom_rbound, m.geom_aabb
    for g in gids:
        s = m.geom_size[g]
        t = types[g]
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            rb, half = s[0], jnp.stack([s[0], s[0], s[0]])
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            rb, half = s[0] + s[1], jnp.stack([s[0], s[0], s[0] + s[1]])
        elif t == mujoco.mjtGeom.mjGEOM_BOX:
            rb, half = jnp.linalg.norm(s), s
        else:  # pragma: no cover - the scenes size no other geom types
            raise ValueError(f"_refresh_bounds: unsupported geom type {t}")
        rbound = rbound.at[g].set(rb)
        aabb = aabb.at[g].set(jnp.concatenate([jnp.zeros(3, aabb.dtype), half]))
    return m.replace(geom_rbound=rbound, geom_aabb=aabb)


# geom_rbound / geom_aabb must travel with geom_size: MuJoCo C culls pairs with them.
LAYOUT_FIELDS = (
    "body_pos", "geom_size", "geom_pos", "body_mass", "body_inertia", "jnt_range",
    "geom_rbound", "geom_aabb",
)  # fmt: skip


def to_mj_model(task: str, m: mjx.Model, fields=LAYOUT_FIELDS) -> mujoco.MjModel:
    """A fresh `mujoco.MjModel` of `task` with `fields` copied from the (laid-out) mjx model."""
    out = mujoco.MjModel.from_xml_string(model.mjcf(*scene_parts(task), name=f"rm65_{task}"))
    for f in fields:
        getattr(out, f)[...] = np.asarray(getattr(m, f), np.float64)
    return out
