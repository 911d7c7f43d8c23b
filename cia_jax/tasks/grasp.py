"""Grasp: pick an object (box, sphere or capsule) off a table and lift it.

Scene: a table and one free body with three geoms, one per shape; the layout sizes the used
one and shrinks the other two to 0.1 mm inside it, which keeps shapes static for MJX. The
hand pairs with the three object geoms, the object with the table top (condim 6: rolling
friction keeps round objects put) and the floor. Progress: the object's lift above its start
height (metres). Success: lifted more than `LIFT_MIN` and held there for `HOLD_S` seconds.
Scripted reference: fingers down, leaning forward by `GRASP_LEAN`, close, lift by the layout's
`lift`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics.rotations import matrix_to_axis_angle, rot_y
from cia_jax.tasks import _mjcf, motion
from cia_jax.tasks.base import (
    Layout,
    ObjectIds,
    Task,
    box_corners,
    default_fields,
    demo_object,
    frozen_ids,
    layout_keys,
    uniform,
)

SHAPES = ("box", "sphere", "capsule")
CAPSULE_ASPECT = 0.5  # capsule half-length / radius
MASS_RANGE = (0.05, 0.25)  # kg, grasp object
LIFT_MIN = 0.05  # m
HOLD_S = 1.0  # s
GRASP_LEAN = 0.3  # radians the grasping hand (fingers down, palm forward) leans forward

RANGES = {
    "object_x": (0.30, 0.45),
    "object_y": (-0.35, -0.12),
    "table_z": (-0.14, -0.04),  # table top height
    "object_half": (0.022, 0.035),  # half-size of the object (cube/sphere/capsule)
    "lift": (0.10, 0.16),  # how high the demonstrator lifts it
}


@dataclasses.dataclass(frozen=True, eq=False)
class GraspIds(ObjectIds):
    """`geoms` are the three shape geoms in `SHAPES` order; `qpos` the free joint's address."""

    table: int


@dataclasses.dataclass(frozen=True, eq=False)
class Grasp(Task):
    family = "grasp"

    def sample_layout(self, key):
        r, k = self.ranges, layout_keys(key)
        lay = default_fields()
        half, tz = uniform(k[3], r["object_half"]), uniform(k[2], r["table_z"])
        lay.update(
            target=jnp.stack(
                [uniform(k[0], r["object_x"]), uniform(k[1], r["object_y"]), tz + half]
            ),
            table_z=tz,
            half=half,
            shape=jax.random.randint(k[4], (), 0, 3),
            mass=uniform(k[5], MASS_RANGE),
            lift=uniform(k[6], r["lift"]),
        )
        return Layout(**lay)

    def scene_parts(self, hand_geoms):
        obj = [f"obj_{s}" for s in SHAPES]
        body = _mjcf.table() + (
            '<body name="object" pos="0.4 -0.2 0.03"><freejoint name="object_free"/>'
            '<inertial pos="0 0 0" mass="0.1" diaginertia="5e-5 5e-5 5e-5"/>'
            '<geom name="obj_box" type="box" size="0.03 0.03 0.03" rgba="0.85 0.2 0.2 1"/>'
            '<geom name="obj_sphere" type="sphere" size="0.0001" rgba="0.2 0.7 0.2 1"/>'
            '<geom name="obj_capsule" type="capsule" size="0.0001 0.0001" quat="0.7071068 '
            '0.7071068 0 0" rgba="0.2 0.3 0.85 1"/></body>'
        )
        contact = (
            _mjcf.pairs(hand_geoms, obj, _mjcf.HAND_FRICTION)
            + _mjcf.pairs(["table_top"], obj, _mjcf.TABLE_FRICTION, condim=6)
            + _mjcf.pairs(["floor"], obj, _mjcf.TABLE_FRICTION)
        )
        return body, contact

    def object_ids(self, m):
        return GraspIds(
            body=m.body("object").id,
            geoms=frozen_ids(*(m.geom(f"obj_{s}").id for s in SHAPES)),
            qpos=int(m.jnt_qposadr[m.joint("object_free").id]),
            table=m.body("table").id,
        )

    def apply_layout(self, ids, m, layout, qpos):
        o, lay, h = ids.obj, layout, layout.half
        body_pos = m.body_pos.at[o.table].set(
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
        geom_size = m.geom_size.at[o.geoms].set(onehot * sizes + (1 - onehot) * tiny)
        inertia = (
            lay.mass
            * h**2
            * jnp.stack([jnp.full(3, 2.0 / 3.0), jnp.full(3, 0.4), jnp.array([0.45, 0.3, 0.45])])[
                lay.shape
            ]
        )
        m = m.replace(
            body_mass=m.body_mass.at[o.body].set(lay.mass),
            body_inertia=m.body_inertia.at[o.body].set(inertia),
            body_pos=body_pos,
            geom_size=geom_size,
        )
        qpos = qpos.at[o.qpos : o.qpos + 7].set(
            jnp.concatenate([lay.target, jnp.array([1.0, 0, 0, 0])])
        )
        return m, qpos

    def resized_geoms(self, ids):
        return tuple(int(g) for g in ids.obj.geoms)

    def progress(self, ids, qpos, qpos0, erased):
        z = ids.obj.qpos + 2
        return qpos[z] - qpos0[z]

    def success(self, prog, layout, dt):
        need = int(np.ceil(HOLD_S / dt))

        def run(c, above):
            c = jnp.where(above, c + 1, 0)
            return c, c

        _, runs = jax.lax.scan(run, jnp.int32(0), prog > LIFT_MIN)
        return jnp.max(runs) >= need

    def box_geom(self, ids, geom_size, layout):
        gid = jnp.asarray(ids.obj.geoms)[layout.shape]
        s = geom_size[gid]
        ext = jnp.stack([s, jnp.stack([s[0]] * 3), jnp.stack([s[0], s[0], s[0] + s[1]])])
        return gid, ext[layout.shape]

    def workspace(self):
        r = self.ranges
        top = r["table_z"][1] + 2 * r["object_half"][1] + r["lift"][1]
        return r["object_x"], r["object_y"], (r["table_z"][0], top)

    def reference(self, layout, steps):
        lay = layout
        rot = rot_y(-GRASP_LEAN) @ jnp.asarray(motion.FINGERS_DOWN)
        tcp = lay.target - rot @ motion.grasp_offset(lay.half)
        pre = tcp - 0.06 * rot[:, 0] + jnp.array([0.0, 0.0, 0.03])
        up = tcp + jnp.stack([0.0, 0.0, lay.lift])
        times = [0.0, 0.25, 0.33, 0.45, 0.62, 1.0]
        pos = [pre, tcp, tcp, tcp, up, up]
        grip = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
        rots = jnp.broadcast_to(matrix_to_axis_angle(rot), (steps, 3))
        return motion.assemble(steps, times, pos, rots, grip)

    def demo_object(self, layout):
        return demo_object(box_corners(layout.target, layout.half), attach=jnp.ones(3))


GRASP = Grasp(
    name="grasp", ranges=RANGES, label="Grasp", phase_times=(0.45, 0.62), offset=(0.0, 0.05, 0.0)
)
