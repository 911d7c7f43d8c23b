"""Wipe: erase the marks on a board lying on a table with the open hand's fingertips.

Scene: a table and a board with `N_MARKS` thin mark geoms on it (placed per layout within
`MARK_SPREAD_X` of the board's centre line and the stroke along y). The hand pairs with the
board only; a touching hand-board contact point erases the marks within `ERASE_RADIUS` (xy).
Progress: the fraction of marks erased. Success: more than `WIPE_FRAC` erased. The hand stays
open (`open_hand`). Scripted reference: the open hand pitched down by `WIPE_TILT`, the middle
fingertip pressed `WIPE_PRESS` into the board, one stroke along y and back.

The object box the cameras report is the box of the marks not yet wiped
(`remaining_marks_points`), for the robot (`Wipe.box_points`, from the rollout's erased marks)
and in the human videos (`priors.synthetic`, from the demonstrator's fingertip) alike: the
static board, or marks that only fade, would hide the task's progress from the reward.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics.rotations import matrix_to_axis_angle, rot_y
from cia_jax.tasks import _mjcf, motion
from cia_jax.tasks.base import (
    N_MARKS,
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

BOARD_HALF = (0.09, 0.17, 0.005)
MARK_SPREAD_X = 0.012  # marks lie within board_x +- this (and within the stroke along y)
WIPE_FRAC = 0.9
ERASE_RADIUS = 0.022  # m, a touching contact point erases marks this close (xy)
WIPE_TILT = 0.35  # radians the wiping hand (fingers) points down from horizontal
WIPE_PRESS = 0.006  # metres the fingers are pushed into the board
MARK_RADIUS = 0.008  # m, the mark geoms' radius
# tool-frame offset of the wiping (middle) fingertip from the tool point
WIPE_TIP = np.array([0.004, 0.0, motion.FINGER_BASE_Z + 0.044 + 0.034], np.float32) - np.array(
    [0.0, 0.0, 0.10], np.float32
)
_MARK_SQUARE = np.array([[1, 1, 0], [-1, -1, 0], [1, -1, 0], [-1, 1, 0]], np.float32)

RANGES = {
    "board_x": (0.32, 0.44),
    "board_y": (-0.30, -0.12),
    "table_z": (-0.12, -0.04),
    "stroke": (0.08, 0.12),  # half-length of the wiping stroke along y
}


def remaining_marks_points(marks: jax.Array, remaining: jax.Array) -> jax.Array:
    """`[4 N_MARKS, 3]` points whose image box is the box of the marks not yet wiped.

    Each remaining mark contributes the four corners of its `MARK_RADIUS` square; a wiped
    mark's points are put on a remaining mark's centre (inside the box, so they change
    nothing). Once every mark is wiped, all points are the marks' centroid: a zero-size box,
    defined by the scene alone, so that the robot's observer needs no memory beyond the erased
    flags (pure, vmappable).

    Args:
      marks: `[N_MARKS, 3]` mark centres, anchor frame.
      remaining: `[N_MARKS]` bool, True where the mark is not wiped yet.
    """
    pts = marks[:, None, :] + MARK_RADIUS * jnp.asarray(_MARK_SQUARE)[None]
    fill = jnp.where(remaining.any(), marks[jnp.argmax(remaining)], marks.mean(axis=0))
    return jnp.where(remaining[:, None, None], pts, fill).reshape(-1, 3)


def marks_3d(layout: Layout) -> jax.Array:
    """`[N_MARKS, 3]` mark centres on the board's top face (`layout.target[2]`)."""
    z = jnp.broadcast_to(layout.target[2], (N_MARKS, 1))
    return jnp.concatenate([layout.marks, z], axis=1)


@dataclasses.dataclass(frozen=True, eq=False)
class WipeIds(ObjectIds):
    """`geoms` is the board; `qpos` is -1 (the board is fixed)."""

    table: int
    marks: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Wipe(Task):
    family = "wipe"

    def sample_layout(self, key):
        r, k = self.ranges, layout_keys(key)
        lay = default_fields()
        bx, by = uniform(k[0], r["board_x"]), uniform(k[1], r["board_y"])
        tz, stroke = uniform(k[2], r["table_z"]), uniform(k[3], r["stroke"])
        u = jax.random.uniform(k[4], (N_MARKS, 2), jnp.float32, -1.0, 1.0)
        marks = jnp.stack([bx + MARK_SPREAD_X * u[:, 0], by + stroke * u[:, 1]], axis=1)
        lay.update(
            target=jnp.stack([bx, by, tz + 2 * BOARD_HALF[2]]),
            table_z=tz,
            stroke=stroke,
            marks=marks,
        )
        return Layout(**lay)

    def scene_parts(self, hand_geoms):
        bx, by, bz = BOARD_HALF
        marks = "".join(
            f'<geom name="mark{i}" type="cylinder" pos="0 0 {bz}" size="0.008 0.0008" '
            f'rgba="0.1 0.1 0.1 1"/>'
            for i in range(N_MARKS)
        )
        body = _mjcf.table() + (
            f'<body name="board" pos="0.4 -0.2 -0.1"><geom name="board" type="box" '
            f'pos="0 0 {bz}" size="{bx} {by} {bz}" rgba="0.95 0.95 0.95 1"/>{marks}</body>'
        )
        return body, _mjcf.pairs(hand_geoms, ["board"], _mjcf.BOARD_FRICTION)

    def object_ids(self, m):
        return WipeIds(
            body=m.body("board").id,
            geoms=frozen_ids(m.geom("board").id),
            qpos=-1,
            table=m.body("table").id,
            marks=frozen_ids(*(m.geom(f"mark{i}").id for i in range(N_MARKS))),
        )

    def apply_layout(self, ids, m, layout, qpos):
        o, lay = ids.obj, layout
        at = jnp.stack([lay.target[0], lay.target[1], lay.table_z])
        body_pos = m.body_pos.at[o.table].set(at).at[o.body].set(at)
        rel = lay.marks - lay.target[None, :2]
        mz = jnp.full((N_MARKS, 1), 2 * BOARD_HALF[2])
        geom_pos = m.geom_pos.at[o.marks].set(jnp.concatenate([rel, mz], axis=1))
        return m.replace(body_pos=body_pos, geom_pos=geom_pos), qpos

    def progress(self, ids, qpos, qpos0, erased):
        return jnp.mean(erased.astype(jnp.float32))

    def success(self, prog, layout, dt):
        return prog[-1] > WIPE_FRAC

    def erase_marks(self, erased, marks, con_pos, con_touch):
        """A mark is erased once a touching hand-board contact point (`con_pos [N, 3]` where
        `con_touch [N]`) passes within `ERASE_RADIUS` of it (xy); `erased [N_MARKS]` bool."""
        d = jnp.linalg.norm(marks[:, None, :] - con_pos[None, :, :2], axis=-1)  # [M, N]
        return erased | jnp.any((d < ERASE_RADIUS) & con_touch[None, :], axis=1)

    def box_geom(self, ids, geom_size, layout):
        gid = int(ids.obj.geoms[0])
        return gid, geom_size[gid]

    def box_points(self, corners, layout, erased):
        return remaining_marks_points(marks_3d(layout), ~erased)

    def workspace(self):
        r = self.ranges
        s = r["stroke"][1]
        return r["board_x"], (r["board_y"][0] - s, r["board_y"][1] + s), (r["table_z"][0], 0.1)

    def reference(self, layout, steps):
        lay = layout
        rot = rot_y(np.pi / 2 + WIPE_TILT)
        middle = motion.FINGERS[1]
        r_tip = 0.95 * middle[4]

        def at(y):
            t = jnp.stack([lay.target[0], y, lay.target[2] + r_tip - WIPE_PRESS])
            return t - rot @ jnp.asarray(WIPE_TIP)

        a = at(lay.target[1] + lay.stroke + 0.03)
        b = at(lay.target[1] - lay.stroke - 0.03)
        lift = jnp.array([0.0, 0.0, 0.06])
        times = [0.0, 0.15, 0.25, 0.55, 0.85, 1.0]
        pos = [a + lift, a + lift, a, b, a, a + lift]
        grip = [0.0] * 6
        rots = jnp.broadcast_to(matrix_to_axis_angle(rot), (steps, 3))
        return motion.assemble(steps, times, pos, rots, grip)

    def demo_contact(self, ref):
        z = ref[:, 2]
        return (z < z.min() + 0.008).astype(jnp.float32)

    def demo_object(self, layout):
        return demo_object(
            box_corners(layout.target, jnp.asarray(BOARD_HALF)),
            marks=marks_3d(layout),
            wipe=jnp.array(1.0),
            tip=jnp.asarray(WIPE_TIP),
        )


WIPE = Wipe(
    name="wipe",
    ranges=RANGES,
    label="Wipe",
    phase_times=(0.25, 0.85),
    offset=(0.05, 0.0, 0.0),
    open_hand=True,
)
