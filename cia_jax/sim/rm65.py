"""RM65-B kinematics from the vendor's modified (Craig) DH table (docs/design.md, "Frames and units").

Pure JAX; angles in radians, lengths in metres, poses in the `base_link` frame. The same
constants build the MJCF (`cia_jax/sim/model.py`) and the hardware safety checks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

DEG = np.pi / 180.0
# Modified DH per joint i = 1..6: link transform RotX(alpha) TransX(a) RotZ(q + offset) TransZ(d).
DH_D = np.array([0.2405, 0.0, 0.0, 0.210, 0.0, 0.144])
DH_A = np.array([0.0, 0.0, 0.256, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([0.0, 90.0, 0.0, 90.0, -90.0, 90.0]) * DEG
DH_OFFSET = np.array([0.0, 90.0, 90.0, 0.0, 0.0, 0.0]) * DEG
JOINT_LIMIT = np.array([178.0, 130.0, 135.0, 178.0, 128.0, 360.0]) * DEG  # symmetric +-
JOINT_SPEED_MAX = np.array([180.0, 180.0, 225.0, 225.0, 225.0, 225.0]) * DEG  # rad/s
PASS_THROUGH_MAX_STEP = 10.0 * DEG  # max joint change between streamed frames (docs/hardware.md)


def _rot_x(a):
    c, s = jnp.cos(a), jnp.sin(a)
    z, o = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def _rot_z(a):
    c, s = jnp.cos(a), jnp.sin(a)
    z, o = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def link_transforms(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Poses of the six joint frames in `base_link`.

    Args:
      q: `[6]` joint angles, radians.

    Returns:
      `(pos [6, 3], rot [6, 3, 3])`: frame i (after joint i) position and rotation.
    """
    pos, rot = jnp.zeros(3, q.dtype), jnp.eye(3, dtype=q.dtype)
    out_p, out_r = [], []
    for i in range(6):
        rx = _rot_x(jnp.asarray(DH_ALPHA[i], q.dtype))
        pos = pos + rot @ jnp.array([DH_A[i], 0.0, 0.0], q.dtype)
        rot = rot @ rx
        rot = rot @ _rot_z(q[i] + DH_OFFSET[i])
        pos = pos + rot @ jnp.array([0.0, 0.0, DH_D[i]], q.dtype)
        out_p.append(pos)
        out_r.append(rot)
    return jnp.stack(out_p), jnp.stack(out_r)


def flange_pose(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Flange pose in `base_link`: `(pos [3] metres, rot [3, 3])` for joints `q [6]` (radians)."""
    p, r = link_transforms(q)
    return p[-1], r[-1]


def euler_xyz_to_matrix(rpy: jax.Array) -> jax.Array:
    """Realman's pose angles `[rx, ry, rz]` (fixed-axis X-Y-Z, R = Rz Ry Rx) to `[3, 3]`."""
    return _rot_z(rpy[2]) @ _rot_y(rpy[1]) @ _rot_x(rpy[0])


def _rot_y(a):
    c, s = jnp.cos(a), jnp.sin(a)
    z, o = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def matrix_to_euler_xyz(r: jax.Array) -> jax.Array:
    """Inverse of `euler_xyz_to_matrix` (away from ry = +-90 deg)."""
    ry = jnp.arcsin(jnp.clip(-r[2, 0], -1.0, 1.0))
    rx = jnp.arctan2(r[2, 1], r[2, 2])
    rz = jnp.arctan2(r[1, 0], r[0, 0])
    return jnp.stack([rx, ry, rz])


# --- Mounting (Sec. 4.1.1: arm mounted horizontally on a mobile chassis) --------------------
# All trajectories, priors and layouts live in the *anchor frame*: x forward, y left, z up,
# metres. For the robot the anchor is the robot origin, a point a fixed vertical offset below
# the arm base (the paper's "fixed vertical offset point of the robotic arm base"), as the
# pelvis is below the human shoulder. The base is mounted on the chassis side with its z axis
# pointing to the robot's right (-y), so joint 2 sits where a right shoulder would.
BASE_POS_IN_ORIGIN = np.array([0.0, 0.0, 0.35])
# Columns are the base_link axes expressed in the anchor frame: x_b = +x, y_b = +z, z_b = -y.
BASE_ROT_IN_ORIGIN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
# Tool centre point (palm centre of the hand) in the flange frame, metres.
TCP_IN_FLANGE = np.array([0.0, 0.0, 0.10])


def tcp_pose_in_origin(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """TCP pose in the anchor (robot origin) frame: `(pos [3] metres, rot [3, 3])` for `q [6]`."""
    p, r = flange_pose(q)
    p = p + r @ jnp.asarray(TCP_IN_FLANGE, q.dtype)
    rb = jnp.asarray(BASE_ROT_IN_ORIGIN, q.dtype)
    return jnp.asarray(BASE_POS_IN_ORIGIN, q.dtype) + rb @ p, rb @ r


# Public elementary rotations (one home for the project's R_y / R_z helpers).
rot_y = _rot_y
rot_z = _rot_z
