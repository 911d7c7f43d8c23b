"""Drawers: open a closed drawer, or close an opened one, by its horizontal bar handle.

Scene: a cabinet with one drawer on a slide joint (travel set per layout) and a bar handle
`HANDLE_STANDOFF` in front of the drawer front; two drawer sizes (`DRAWER_SIZES`). The hand
pairs with the handle only. Progress: slide travel (metres, 0 = closed). Success: opened more
than `DRAWER_OPEN_FRAC` of its travel; closed to less than `DRAWER_CLOSED` (at the end of the
trajectory). Scripted reference: fingers down hooked behind the bar, pulled out / pushed in by
the travel and 1.5 cm more.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cia_jax.kinematics.rotations import matrix_to_axis_angle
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

DRAWER_SIZES = ((0.15, 0.06), (0.20, 0.08))  # (half width, half height) of the two drawers
HANDLE_STANDOFF = 0.05  # handle axis in front of the drawer front, metres
HANDLE_RADIUS = 0.01
DRAWER_OPEN_FRAC = 0.8
DRAWER_CLOSED = 0.01  # m

OPEN_RANGES = {
    "handle_x": (0.40, 0.47),
    "handle_y": (-0.32, -0.15),
    "handle_z": (-0.02, 0.10),
    "travel": (0.12, 0.16),  # drawer slide travel (two drawer sizes in sim)
}
CLOSE_RANGES = {
    "handle_x": (0.28, 0.33),  # handle of the opened drawer
    "handle_y": (-0.32, -0.15),
    "handle_z": (-0.02, 0.10),
    "travel": (0.12, 0.16),
}


@dataclasses.dataclass(frozen=True, eq=False)
class DrawerIds(ObjectIds):
    """`geoms` is the handle; `qpos` the slide's address."""

    cabinet: int
    front: int
    box: int
    joint: int


@dataclasses.dataclass(frozen=True, eq=False)
class Drawer(Task):
    """`closing`: the drawer starts open by its travel and is pushed shut."""

    family = "drawer"
    closing: bool = False

    def sample_layout(self, key):
        r, k = self.ranges, layout_keys(key)
        lay = default_fields()
        lay.update(
            target=jnp.stack(
                [uniform(k[i], r[n]) for i, n in enumerate(("handle_x", "handle_y", "handle_z"))]
            ),
            travel=uniform(k[3], r["travel"]),
            size_id=jax.random.randint(k[4], (), 0, 2),
        )
        return Layout(**lay)

    def closed_handle_pos(self, layout):
        if self.closing:
            return layout.target + jnp.stack([layout.travel, 0.0, 0.0])
        return layout.target

    def scene_parts(self, hand_geoms):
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
        return body, _mjcf.pairs(hand_geoms, ["handle"], _mjcf.HAND_FRICTION)

    def object_ids(self, m):
        return DrawerIds(
            body=m.body("drawer").id,
            geoms=frozen_ids(m.geom("handle").id),
            qpos=int(m.jnt_qposadr[m.joint("drawer_slide").id]),
            cabinet=m.body("cabinet").id,
            front=m.geom("drawer_front").id,
            box=m.geom("drawer_box").id,
            joint=m.joint("drawer_slide").id,
        )

    def apply_layout(self, ids, m, layout, qpos):
        o, lay = ids.obj, layout
        closed = self.closed_handle_pos(lay)
        body_pos = m.body_pos.at[o.cabinet].set(closed + jnp.stack([HANDLE_STANDOFF, 0.0, 0.0]))
        hw = jnp.asarray([s[0] for s in DRAWER_SIZES])[lay.size_id]
        hh = jnp.asarray([s[1] for s in DRAWER_SIZES])[lay.size_id]
        geom_size = m.geom_size.at[o.front].set(jnp.stack([0.01, hw, hh]))
        geom_size = geom_size.at[o.box].set(jnp.stack([0.16, hw - 0.01, hh - 0.02]))
        m = m.replace(
            jnt_range=m.jnt_range.at[o.joint].set(jnp.stack([0.0, lay.travel])),
            body_pos=body_pos,
            geom_size=geom_size,
        )
        if self.closing:
            qpos = qpos.at[o.qpos].set(lay.travel)
        return m, qpos

    def resized_geoms(self, ids):
        return (ids.obj.front, ids.obj.box)

    def success(self, prog, layout, dt):
        if self.closing:
            return prog[-1] < DRAWER_CLOSED
        return prog[-1] > DRAWER_OPEN_FRAC * layout.travel

    def box_geom(self, ids, geom_size, layout):
        return ids.obj.front, geom_size[ids.obj.front]

    def workspace(self):
        r = self.ranges
        sign = 1.0 if self.closing else -1.0
        x = (r["handle_x"][0], r["handle_x"][1])
        moved = tuple(v + sign * r["travel"][1] for v in x)
        return (min(x + moved), max(x + moved)), r["handle_y"], r["handle_z"]

    def reference(self, layout, steps):
        lay = layout
        rot = jnp.asarray(motion.FINGERS_DOWN)
        tcp = lay.target - rot @ motion.grasp_offset(jnp.float32(HANDLE_RADIUS))
        pre = tcp - jnp.array([0.06, 0.0, 0.0])
        sign = 1.0 if self.closing else -1.0
        moved = tcp + jnp.stack([sign * (lay.travel + 0.015), 0.0, 0.0])
        times = [0.0, 0.2, 0.3, 0.42, 0.85, 1.0]
        pos = [pre, tcp, tcp, tcp, moved, moved]
        grip = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
        rots = jnp.broadcast_to(matrix_to_axis_angle(rot), (steps, 3))
        return motion.assemble(steps, times, pos, rots, grip)

    def demo_object(self, layout):
        face = box_corners(
            layout.target + jnp.array([HANDLE_STANDOFF, 0.0, 0.0]), jnp.array([0.005, 0.15, 0.07])
        )
        return demo_object(face, attach=jnp.array([1.0, 0.0, 0.0]))


_DRAWER = dict(phase_times=(0.42, 0.85), offset=(-0.05, 0.0, 0.0))
OPEN_DRAWER = Drawer(name="open_drawer", ranges=OPEN_RANGES, label="Open Drawer", **_DRAWER)
CLOSE_DRAWER = Drawer(
    name="close_drawer", ranges=CLOSE_RANGES, label="Close Drawer", closing=True, **_DRAWER
)
