"""What a task is: the `Task` record every task family fills in, the `Layout` pytree, the ids.

A `Task` is a frozen record of one task's data (name, layout ranges, table label, the scripted
motion's phase times and failure offset, whether the hand stays open) whose methods are the
task's behaviour: layout sampling and application, MJCF parts, model-id lookup, progress and
success, the object box the cameras see, the workspace the hand needs and the scripted
reference / human-demo plan. A family (`grasp.py`, `drawer.py`, `fridge.py`, `wipe.py`)
subclasses it; its instances are registered by name in `cia_jax.tasks.TASKS`. A variant is
`dataclasses.replace(TASKS["grasp"], name=..., ranges=...)`: the methods read the record's
fields, never a global table.

Every position is in the anchor frame (x forward, y left, z up, metres): the pelvis for a
human, the robot origin for the robot. Ranges are `(low, high)` of uniform draws.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Mapping
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

N_MARKS = 8  # marks on the wiping board; every layout carries them so batches stack


@struct.dataclass
class Layout:
    """Parameters of one scene layout (anchor frame, metres, radians, kilograms).

    Every task fills every field (unused ones keep their defaults) so that layouts of one task
    stack into a batch with fixed shapes.

    Attributes:
      target: `[3]` contact target at the start: object centre / handle / board centre.
      table_z: table top height (grasp, wipe).
      shape: int32 index into `grasp.SHAPES` (grasp).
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


def default_fields() -> dict:
    """The `Layout` fields at their defaults (zeros), for a family to update."""
    f0 = jnp.float32(0.0)
    return dict(
        target=jnp.zeros(3, jnp.float32),
        table_z=f0,
        shape=jnp.int32(0),
        half=f0,
        mass=f0,
        lift=f0,
        travel=f0,
        size_id=jnp.int32(0),
        door_width=f0,
        angle=f0,
        stroke=f0,
        marks=jnp.zeros((N_MARKS, 2), jnp.float32),
    )


def uniform(key: jax.Array, lo_hi) -> jax.Array:
    """A float32 scalar drawn uniformly from `(low, high)`."""
    lo, hi = lo_hi
    return jax.random.uniform(key, (), jnp.float32, lo, hi)


def layout_keys(key: jax.Array) -> jax.Array:
    """The 12 keys every family's `sample_layout` draws its fields from (index = field slot)."""
    return jax.random.split(key, 12)


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectIds:
    """Model ids of a task's object, looked up once from the compiled model.

    Attributes:
      body: the task body whose position the rollout records (object / drawer / door / board).
      geoms: `[G]` int geoms whose touching contact with the hand counts as hand-object contact.
      qpos: qpos address of the object's joint (free joint, slide, hinge); -1 when it has none.
    """

    body: int
    geoms: np.ndarray
    qpos: int


@dataclasses.dataclass(frozen=True, eq=False)
class SceneIds:
    """Static ids of a compiled task scene (Python ints / read-only numpy arrays).

    Attributes:
      tcp: the tool-point site.
      palm: the palm geom.
      hand_geoms: `[H]` hand geoms taking part in contacts.
      arm_qpos: `[6]` qpos addresses of the arm joints.
      hand_qpos: hand joint name -> qpos address.
      obj: the task's own ids (`ObjectIds` or the family's subclass of it).
    """

    tcp: int
    palm: int
    hand_geoms: np.ndarray
    arm_qpos: np.ndarray
    hand_qpos: Mapping[str, int]
    obj: ObjectIds


def frozen_ids(*ids) -> np.ndarray:
    """A read-only int numpy array of `ids`."""
    out = np.array(ids, dtype=np.int64)
    out.setflags(write=False)
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class Task(abc.ABC):
    """One task: its data as fields, its behaviour as methods (a family implements the abstract
    ones; instantiating a family that misses one fails, naming it).

    Attributes:
      name: registry key, e.g. `"open_drawer"`.
      ranges: per layout parameter `(low, high)` of its uniform draw.
      label: column header in result tables.
      phase_times: time fractions of the scripted reference where the hand first holds
        (grasp closed, handle hooked, fingertips on the board) and where the manipulation ends.
      offset: `[3]` metres: the scripted failure shift that takes the hand off the object.
      open_hand: contact is made with an open hand, so the trajectory's 7th channel (the human
        contact state, Sec. 3.4) is not a closing command for the robot hand.
    """

    family: ClassVar[str] = ""

    name: str
    ranges: Mapping[str, tuple[float, float]]
    label: str
    phase_times: tuple[float, float]
    offset: tuple[float, float, float]
    open_hand: bool = False

    # --- layouts --------------------------------------------------------------------------

    @abc.abstractmethod
    def sample_layout(self, key: jax.Array) -> Layout:
        """Draws a layout from `ranges` (pure; vmap over keys for a batch)."""

    def closed_handle_pos(self, layout: Layout) -> jax.Array:
        """Handle position `[3]` with the drawer / door closed (the target for the others)."""
        return layout.target

    # --- the scene ------------------------------------------------------------------------

    @abc.abstractmethod
    def scene_parts(self, hand_geoms: tuple[str, ...]) -> tuple[str, str]:
        """`(worldbody, contact)` MJCF fragments at a nominal layout; `hand_geoms` are the hand
        geom names to pair with the object."""

    @abc.abstractmethod
    def object_ids(self, m) -> ObjectIds:
        """The task's `ObjectIds` (or the family's subclass) from a compiled `mujoco.MjModel`."""

    @abc.abstractmethod
    def apply_layout(self, ids: SceneIds, m, layout: Layout, qpos: jax.Array):
        """Writes `layout` into `mjx.Model` `m` (body positions, sizes, masses, joint ranges)
        and the object's joint into `qpos [nq]`; returns `(m, qpos)` (pure, vmappable)."""

    def resized_geoms(self, ids: SceneIds) -> tuple[int, ...]:
        """Geoms whose size `apply_layout` sets (their bounding volumes must follow)."""
        return ()

    # --- what the rollout observes ----------------------------------------------------------

    def progress(self, ids: SceneIds, qpos, qpos0, erased) -> jax.Array:
        """Scalar progress from `qpos [nq]`, the start `qpos0` and the erased marks: by default
        the object joint's position (slide travel m / hinge angle rad)."""
        return qpos[ids.obj.qpos]

    @abc.abstractmethod
    def success(self, prog: jax.Array, layout: Layout, dt: float) -> jax.Array:
        """Bool success from the progress series `prog [T]` sampled every `dt` seconds."""

    def erase_marks(self, erased, marks, con_pos, con_touch) -> jax.Array:
        """Marks erased by the touching hand-object contacts (only wiping erases any)."""
        return erased

    @abc.abstractmethod
    def box_geom(self, ids: SceneIds, geom_size, layout: Layout):
        """`(geom id, half-extents [3])` of the geom whose box the cameras see."""

    def box_points(self, corners: jax.Array, layout: Layout, erased: jax.Array) -> jax.Array:
        """`[P, 3]` anchor-frame points whose image box is the object box the cameras report:
        by default the `corners [8, 3]` of the `box_geom` box; wiping reports the marks not yet
        wiped instead (`erased [N_MARKS]` bool), what the task changes."""
        return corners

    # --- motion -----------------------------------------------------------------------------

    @abc.abstractmethod
    def workspace(self) -> tuple[tuple[float, float], ...]:
        """`(x, y, z)` ranges, metres, the tool must reach over all layouts (no margin)."""

    @abc.abstractmethod
    def reference(self, layout: Layout, steps: int) -> jax.Array:
        """`[steps, 7]` scripted trajectory (tcp, axis-angle, gripper) for `layout` (pure)."""

    def demo_contact(self, ref: jax.Array) -> jax.Array:
        """Contact state `[S]` of the demonstrator along the reference `ref [S, 7]`: the
        closed hand, by default."""
        return (ref[:, 6] > 0.5).astype(jnp.float32)

    @abc.abstractmethod
    def demo_object(self, layout: Layout) -> dict:
        """How the object moves in a human demonstration: `corners [8, 3]` of its box at the
        start, `attach [3]` (axes along which it follows the hand), `hinge` (1: it swings
        about `hinge_pos [3]` from `angles[0]` to `angles[1]`), `marks [N_MARKS, 3]` and
        `wipe` (1: the box is the marks not yet wiped, `wipe.remaining_marks_points`), `tip [3]`
        (the tool-frame offset of the point that erases marks, zero but for wiping) and `via
        [3]` with `has_via` (1: the hand's approach from the rest pose passes through `via`
        instead of going straight to the first reference pose, to get round the object)."""


def box_corners(center: jax.Array, half) -> jax.Array:
    """`[8, 3]` corners of the axis-aligned box at `center` with half-extents `half`."""
    signs = jnp.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], jnp.float32
    )
    return center + signs * half


def demo_object(corners, **parts) -> dict:
    """A `Task.demo_object` dict: `corners` and the given parts, the rest at their defaults
    (still, not hinged, no marks)."""
    out = dict(
        hinge=jnp.array(0.0),
        hinge_pos=jnp.zeros(3),
        angles=jnp.zeros(2),
        attach=jnp.zeros(3),
        marks=jnp.zeros((N_MARKS, 3)),
        wipe=jnp.array(0.0),
        tip=jnp.zeros(3),
        via=jnp.zeros(3),
        has_via=jnp.array(0.0),
        corners=corners,
    )
    out.update(parts)
    return out
