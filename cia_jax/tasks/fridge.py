"""Fridge doors: swing a closed door open, or push an opened one shut, by its vertical handle.

Scene: a fridge shell and a door on a vertical hinge (right side, at `handle_y - door_width`),
the handle `HANDLE_STANDOFF` in front of the hinge line; two door heights
(`DOOR_HALF_HEIGHT`). The hand pairs with the handle only. Progress: hinge angle (radians,
0 = closed). Success: opened more than `DOOR_OPEN`; closed to less than `DOOR_CLOSED` (at the
end). Scripted reference: palm left on the handle, the hand yawing with the door by
`FRIDGE_YAW_RATIO` of its angle along an arc about the hinge.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics.rotations import matrix_to_axis_angle, rot_z
from cia_jax.tasks import _mjcf, motion
from cia_jax.tasks.base import (
    Layout,
    ObjectIds,
    Task,
    default_fields,
    demo_object,
    frozen_ids,
    layout_keys,
    uniform,
)

DOOR_HALF_HEIGHT = (0.22, 0.32)  # the two fridge sizes
HANDLE_STANDOFF = 0.05  # handle axis in front of the door hinge line, metres
HANDLE_RADIUS = 0.01
DOOR_OPEN = np.deg2rad(60.0)
DOOR_CLOSED = np.deg2rad(5.0)
FRIDGE_YAW_RATIO = 0.7  # the hand yaws by this fraction of the door angle (0.6-0.85 all
# give >= 94 % scripted close_fridge success over 100 draws; 0.5 lost the arm to a joint limit)
DOOR_OPEN_TARGET = 1.25  # radians the scripted opening aims for (success needs 60 deg)
DOOR_CLOSE_TARGET = -0.06  # radians the scripted closing aims for (success needs < 5 deg;
# aiming past closed, into the hinge stop at -0.05, keeps pushing where the grip lags)
FRIDGE_PRE = 0.05  # metres the hand starts behind the handle, against the palm normal
# Closing: the hand rests on the door's inner side, so the demonstrator's approach goes round
# the door's free edge to the handle's outer side: through a point this far beyond the edge
# along the door and out from its outer face (metres), at no less than `CLOSE_VIA_X_MIN` (the
# safety box reaches x = -0.035). The straight approach from the rest pose runs into the
# handle and swings the door open: the scripted reference after a 16-row approach on 30 novel
# layouts, MuJoCo C: straight 0.00 success, two legs through this point 0.70 (0.67-0.73 for
# 0.12-0.25 along x 0.06-0.20 out; 0.13 for 0.12 x 0.06; the reference alone, no approach, 0.87).
CLOSE_VIA = (0.15, 0.10)
CLOSE_VIA_X_MIN = 0.0

OPEN_RANGES = {
    "handle_x": (0.42, 0.50),
    "handle_y": (-0.20, -0.08),
    "handle_z": (0.05, 0.22),
    "door_width": (0.28, 0.36),  # hinge at handle_y - door_width (right side)
    "angle": (1.15, 1.40),  # radians the demonstrator opens the door
}
CLOSE_RANGES = {
    "handle_x": (0.42, 0.50),  # handle position when the door is closed
    "handle_y": (-0.20, -0.08),
    "handle_z": (0.05, 0.22),
    "door_width": (0.28, 0.36),
    "angle": (1.15, 1.40),  # initial opening angle, radians
}


def door_handle_pos(closed: jax.Array, width: jax.Array, angle: jax.Array) -> jax.Array:
    """Door handle `[3]` at opening `angle` (radians) given its closed position and door width.

    The hinge is at `closed + (HANDLE_STANDOFF, -width, 0)` with a vertical axis; opening
    rotates the handle toward the robot (-x).
    """
    hinge = closed + jnp.stack([HANDLE_STANDOFF, -width, 0.0])
    c, s = jnp.cos(angle), jnp.sin(angle)
    rel = jnp.stack([-HANDLE_STANDOFF * c - width * s, -HANDLE_STANDOFF * s + width * c, 0.0])
    return hinge + rel


@dataclasses.dataclass(frozen=True, eq=False)
class FridgeIds(ObjectIds):
    """`geoms` is the door handle; `qpos` the hinge's address."""

    fridge: int
    panel: int
    shell: int


@dataclasses.dataclass(frozen=True, eq=False)
class Fridge(Task):
    """`closing`: the door starts open by the layout's angle and is pushed shut."""

    family = "fridge"
    closing: bool = False

    def sample_layout(self, key):
        r, k = self.ranges, layout_keys(key)
        lay = default_fields()
        closed = jnp.stack(
            [uniform(k[i], r[n]) for i, n in enumerate(("handle_x", "handle_y", "handle_z"))]
        )
        width, angle = uniform(k[3], r["door_width"]), uniform(k[4], r["angle"])
        lay.update(door_width=width, angle=angle, size_id=jax.random.randint(k[5], (), 0, 2))
        opening = angle if self.closing else jnp.float32(0.0)
        lay.update(target=door_handle_pos(closed, width, opening))
        return Layout(**lay)

    def start_angle(self, layout) -> jax.Array:
        """The door's opening at the start, radians."""
        return layout.angle if self.closing else jnp.float32(0.0)

    def closed_handle_pos(self, layout):
        # invert door_handle_pos: rotate the handle back about the hinge by -angle
        opening = layout.angle if self.closing else 0.0
        w, s = layout.door_width, HANDLE_STANDOFF
        c, sn = jnp.cos(opening), jnp.sin(opening)
        rel = jnp.stack([-s * c - w * sn, -s * sn + w * c, 0.0])
        hinge = layout.target - rel
        return hinge - jnp.stack([s, -w, 0.0])

    def hinge_pos(self, layout) -> jax.Array:
        """Hinge position `[3]` of the door of `layout`."""
        closed = self.closed_handle_pos(layout)
        return closed + jnp.stack([HANDLE_STANDOFF, -layout.door_width, 0.0])

    def scene_parts(self, hand_geoms):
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
        return body, _mjcf.pairs(hand_geoms, ["door_handle"], _mjcf.HAND_FRICTION)

    def object_ids(self, m):
        return FridgeIds(
            body=m.body("door").id,
            geoms=frozen_ids(m.geom("door_handle").id),
            qpos=int(m.jnt_qposadr[m.joint("door_hinge").id]),
            fridge=m.body("fridge").id,
            panel=m.geom("door_panel").id,
            shell=m.geom("fridge_shell").id,
        )

    def apply_layout(self, ids, m, layout, qpos):
        o, lay = ids.obj, layout
        w = lay.door_width
        hz = jnp.asarray(DOOR_HALF_HEIGHT)[lay.size_id]
        body_pos = m.body_pos.at[o.fridge].set(self.hinge_pos(lay))
        geom_size = m.geom_size.at[o.panel].set(jnp.stack([0.012, (w + 0.03) / 2, hz]))
        geom_pos = m.geom_pos.at[o.panel].set(jnp.stack([-0.012, (w + 0.03) / 2, 0.0]))
        geom_size = geom_size.at[o.shell].set(jnp.stack([0.25, w / 2 + 0.02, hz + 0.02]))
        geom_pos = geom_pos.at[o.shell].set(jnp.stack([0.27, w / 2, 0.0]))
        geom_pos = geom_pos.at[o.geoms[0]].set(jnp.stack([-HANDLE_STANDOFF, w, 0.0]))
        m = m.replace(body_pos=body_pos, geom_size=geom_size, geom_pos=geom_pos)
        if self.closing:
            qpos = qpos.at[o.qpos].set(lay.angle)
        return m, qpos

    def resized_geoms(self, ids):
        return (ids.obj.panel, ids.obj.shell)

    def success(self, prog, layout, dt):
        if self.closing:
            return prog[-1] < DOOR_CLOSED
        return prog[-1] > DOOR_OPEN

    def box_geom(self, ids, geom_size, layout):
        return ids.obj.panel, geom_size[ids.obj.panel]

    def workspace(self):
        r = self.ranges
        w, a = r["door_width"][1], r["angle"][1]
        # Handle on a circle of radius w about the hinge at (x, y - w): x - w sin(a) at most.
        x = (r["handle_x"][0] - w * np.sin(a), r["handle_x"][1])
        y = (r["handle_y"][0] - w * (1.0 - np.cos(a)), r["handle_y"][1])
        return x, y, r["handle_z"]

    def reference(self, layout, steps):
        lay = layout
        a0 = self.start_angle(lay)
        a1 = jnp.float32(DOOR_CLOSE_TARGET if self.closing else DOOR_OPEN_TARGET)
        closed = self.closed_handle_pos(lay)
        n_arc = 8
        arc_t = np.linspace(0.42, 0.9, n_arc)
        angles = a0 + (a1 - a0) * jnp.linspace(0.0, 1.0, n_arc)
        palm_left = jnp.asarray(motion.PALM_LEFT)

        def tcp_at(a):
            rot = rot_z(FRIDGE_YAW_RATIO * a) @ palm_left
            h = door_handle_pos(closed, lay.door_width, a)
            return h - rot @ motion.grasp_offset(jnp.float32(HANDLE_RADIUS)), rot

        tcp0, rot0 = tcp_at(a0)
        pre = tcp0 - FRIDGE_PRE * rot0[:, 0]
        arc = [tcp_at(a)[0] for a in angles]
        times = [0.0, 0.2, 0.3, *arc_t.tolist(), 1.0]
        pos = [pre, tcp0, tcp0, *arc, arc[-1]]
        grip = [0.0, 0.0, 0.0] + [1.0] * n_arc + [1.0]
        yaw_w = jnp.concatenate([jnp.stack([a0, a0, a0]), angles, angles[-1:]])
        yaw = motion.interp(steps, times, (FRIDGE_YAW_RATIO * yaw_w)[:, None])[:, 0]
        rots = jax.vmap(lambda y: matrix_to_axis_angle(rot_z(y) @ palm_left))(yaw)
        return motion.assemble(steps, times, pos, rots, grip)

    def demo_object(self, layout):
        lay = layout
        closed = self.closed_handle_pos(lay)
        a0 = self.start_angle(lay)
        a1 = jnp.float32(0.0) if self.closing else lay.angle
        hinge = closed + jnp.stack([HANDLE_STANDOFF, -lay.door_width, 0.0])
        door = jnp.array(
            [[dx, dy, dz] for dx in (0.0, 0.03) for dy in (0.0, 1.0) for dz in (-1.0, 1.0)]
        )
        door = (
            hinge
            + door * jnp.stack([1.0, lay.door_width + 0.03, 0.3])
            + jnp.stack([0.0, 0.0, closed[2] - hinge[2]])
        )
        door = jax.vmap(lambda c: hinge + rot_z(a0) @ (c - hinge))(door)
        parts = dict(hinge=jnp.array(1.0), hinge_pos=hinge, angles=jnp.stack([a0, a1]))
        if self.closing:
            r = rot_z(a0)
            edge = hinge + r @ jnp.stack([0.0, lay.door_width + 0.03, 0.0])
            along, out = CLOSE_VIA
            via = edge + r @ jnp.array([-out, along, 0.0])
            via = jnp.stack([jnp.maximum(via[0], CLOSE_VIA_X_MIN), via[1], lay.target[2]])
            parts.update(via=via, has_via=jnp.array(1.0))
        return demo_object(door, **parts)


_FRIDGE = dict(phase_times=(0.42, 0.9), offset=(0.0, -0.05, 0.0))
OPEN_FRIDGE = Fridge(name="open_fridge", ranges=OPEN_RANGES, label="Open Refrig.", **_FRIDGE)
CLOSE_FRIDGE = Fridge(
    name="close_fridge", ranges=CLOSE_RANGES, label="Close Refrig.", closing=True, **_FRIDGE
)
