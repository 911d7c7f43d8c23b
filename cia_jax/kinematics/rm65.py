"""RM65-B kinematics from the vendor's modified (Craig) DH table (docs/design.md, "Frames and units").

Pure JAX; angles in radians, lengths in metres, poses in the `base_link` frame unless named
`_in_origin` (the anchor frame). The same constants build the MJCF (`cia_jax/sim/model.py`),
the controller (`cia_jax/sim/control.py`) and the hardware safety checks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics.rotations import rot_x, rot_z

DEG = np.pi / 180.0
# Modified DH per joint i = 1..6: link transform RotX(alpha) TransX(a) RotZ(q + offset) TransZ(d).
DH_D = np.array([0.2405, 0.0, 0.0, 0.210, 0.0, 0.144])
DH_A = np.array([0.0, 0.0, 0.256, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([0.0, 90.0, 0.0, 90.0, -90.0, 90.0]) * DEG
DH_OFFSET = np.array([0.0, 90.0, 90.0, 0.0, 0.0, 0.0]) * DEG
JOINT_LIMIT = np.array([178.0, 130.0, 135.0, 178.0, 128.0, 360.0]) * DEG  # symmetric +-
JOINT_SPEED_MAX = np.array([180.0, 180.0, 225.0, 225.0, 225.0, 225.0]) * DEG  # rad/s
PASS_THROUGH_MAX_STEP = 10.0 * DEG  # max joint change between streamed frames (docs/hardware.md)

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
        rx = rot_x(jnp.asarray(DH_ALPHA[i], q.dtype))
        pos = pos + rot @ jnp.array([DH_A[i], 0.0, 0.0], q.dtype)
        rot = rot @ rx
        rot = rot @ rot_z(q[i] + DH_OFFSET[i])
        pos = pos + rot @ jnp.array([0.0, 0.0, DH_D[i]], q.dtype)
        out_p.append(pos)
        out_r.append(rot)
    return jnp.stack(out_p), jnp.stack(out_r)


def flange_pose(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Flange pose in `base_link`: `(pos [3] metres, rot [3, 3])` for joints `q [6]` (radians)."""
    p, r = link_transforms(q)
    return p[-1], r[-1]


def tcp_pose_in_origin(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """TCP pose in the anchor (robot origin) frame: `(pos [3] metres, rot [3, 3])` for `q [6]`."""
    p, r = flange_pose(q)
    p = p + r @ jnp.asarray(TCP_IN_FLANGE, q.dtype)
    rb = jnp.asarray(BASE_ROT_IN_ORIGIN, q.dtype)
    return jnp.asarray(BASE_POS_IN_ORIGIN, q.dtype) + rb @ p, rb @ r


def tcp_pose_and_jacobian(q: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """TCP pose and geometric Jacobian in the anchor frame.

    Args:
      q: `[6]` joint angles, radians (computed in float32).

    Returns:
      `(pos [3] metres, rot [3, 3], jac [6, 6])`; jac rows are linear then angular velocity
      of the tcp per unit joint velocity.
    """
    q = jnp.asarray(q, jnp.float32)
    lp, lr = link_transforms(q)
    rb = jnp.asarray(BASE_ROT_IN_ORIGIN, q.dtype)
    pb = jnp.asarray(BASE_POS_IN_ORIGIN, q.dtype)
    tcp_b = lp[-1] + lr[-1] @ jnp.asarray(TCP_IN_FLANGE, q.dtype)
    axes = lr[:, :, 2]  # joint i rotates about z of DH frame i
    lin = jnp.cross(axes, tcp_b[None, :] - lp)
    jac = jnp.concatenate([(lin @ rb.T).T, (axes @ rb.T).T], axis=0)
    return pb + rb @ tcp_b, rb @ lr[-1], jac


# --- Reach (the straight elbow) -------------------------------------------------------------
# The wrist is spherical (joints 4-6 meet at frame 4's origin), so the tcp pose fixes the
# wrist centre, `WRIST_TO_TCP` behind the tcp along the tool axis, and the elbow's bend fixes
# the wrist centre's distance from the shoulder (joint 2's axis on joint 1's, `DH_D[0]` above
# the base): `sqrt(a^2 + d^2 + 2 a d cos q3)` for the upper arm `a = DH_A[2]` and the forearm
# `d = DH_D[3]`. At q3 = 0 the elbow is straight, that distance is greatest and the tcp
# Jacobian loses a rank.
SHOULDER_IN_ORIGIN = BASE_POS_IN_ORIGIN + BASE_ROT_IN_ORIGIN @ np.array([0.0, 0.0, DH_D[0]])
# The flange-to-tcp offset lies along the flange z axis, so the wrist centre is a fixed
# distance behind the tcp along that axis (`branches` relies on it too).
assert np.allclose(TCP_IN_FLANGE[:2], 0.0), "the wrist centre assumes the tcp on the flange z axis"
WRIST_TO_TCP = float(DH_D[5] + TCP_IN_FLANGE[2])  # metres along the tool axis (z)


def wrist_reach(bend: float) -> float:
    """Shoulder-to-wrist-centre distance (metres) with the elbow bent by `bend` radians from
    straight (|q3| = bend); greatest, 0.466 m, at 0."""
    a, d = float(DH_A[2]), float(DH_D[3])
    return float(np.sqrt(a * a + d * d + 2.0 * a * d * np.cos(bend)))


def wrist_centre_in_origin(pos: jax.Array, rot: jax.Array) -> jax.Array:
    """Wrist centre `[3]` (anchor frame, metres) of the tcp pose `(pos [3], rot [3, 3])`."""
    return pos - rot[:, 2] * WRIST_TO_TCP
