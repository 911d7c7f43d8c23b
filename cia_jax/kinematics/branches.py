"""Closed-form inverse kinematics of the RM65: the eight branches of one tcp pose, in JAX.

The RM65-B's DH table (`rm65`) has no shoulder, elbow or wrist offsets: joints 2 and 3 turn
about parallel horizontal axes in the vertical plane through joint 1, the forearm runs from the
elbow straight to the wrist centre (`d4`), and the axes of joints 4, 5 and 6 meet at that centre
(a spherical wrist). A tcp pose therefore splits into a position problem for joints 1-3 (where
the wrist centre is) and an orientation problem for joints 4-6, each with two solutions a
stage:

    w      = p_flange - d6 z_flange                           wrist centre, base frame
    q1     = atan2(w_y, w_x)  or  that + pi                   shoulder front / back
    (u, v) = (+-|w_xy|, w_z - d1)                             w in joint 1's vertical plane
    cos q3 = (u^2 + v^2 - a2^2 - d4^2) / (2 a2 d4)            elbow, q3 = +-acos
    q2     = atan2(v, u) - atan2(d4 sin q3, a2 + d4 cos q3) - pi/2
    R36    = R3(q1, q2, q3)^T R_flange = RotX(90) RotZ(q4) RotY(q5) RotZ(q6)   Z-Y-Z Euler
    q5     = +-atan2(|(M02, M12)|, M22),  q4, q6 from the signs (M = RotX(90)^T R36)

A pose out of reach clamps `cos q3` to [-1, 1] (the arm stretched toward it); at the wrist
singularity (`q5` = 0) `q4 + q6` alone is determined and the split is arbitrary. Branches are
returned in a fixed order, not sorted by any score, and angles wrapped into (-pi, pi] (every
joint's range except joint 6's, whose 360-degree twin moves nothing). A branch may lie outside
the joint limits: the caller (`cia_jax.sim.control.start_joints`) clips and refines each with
the DLS IK and lets tracking decide.

Verified against the forward kinematics `rm65.tcp_pose_in_origin` on random reachable joints
(`tests/kinematics/test_branches.py`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics import rm65
from cia_jax.kinematics.rotations import rot_x

N_BRANCHES = 8
_D1, _A2, _D4 = (float(x) for x in (rm65.DH_D[0], rm65.DH_A[2], rm65.DH_D[3]))


def _wrap(a: jax.Array) -> jax.Array:
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def _arm_rotation(q1: jax.Array, q2: jax.Array, q3: jax.Array) -> jax.Array:
    """`[3, 3]` rotation of DH frame 3 in `base_link` for the first three joints."""
    q = jnp.stack([q1, q2, q3, jnp.zeros_like(q1), jnp.zeros_like(q1), jnp.zeros_like(q1)])
    return rm65.link_transforms(q)[1][2]


def _wrist(r36: jax.Array, sign: float) -> tuple[jax.Array, jax.Array, jax.Array]:
    """`(q4, q5, q6)` of `r36 [3, 3]` with `sign` (+1 / -1) the sign of sin q5."""
    m = rot_x(jnp.asarray(np.pi / 2, r36.dtype)).T @ r36
    s5 = jnp.hypot(m[0, 2], m[1, 2])
    q5 = jnp.arctan2(sign * s5, m[2, 2])
    q4 = jnp.arctan2(sign * m[1, 2], sign * m[0, 2])
    q6 = jnp.arctan2(sign * m[2, 1], -sign * m[2, 0])
    return q4, q5, q6


def ik_branches(pos: jax.Array, rot: jax.Array) -> jax.Array:
    """`[8, 6]` joints (radians) placing the tcp at `pos [3]` (metres) with rotation `rot
    [3, 3]`, both in the anchor frame (`rm65.tcp_pose_in_origin`'s frame).

    Order: shoulder (front, back) x elbow (q3 >= 0, q3 <= 0) x wrist (q5 >= 0, q5 <= 0),
    the last varying fastest. Not clipped to the joint limits; exact (to float32) for poses
    in reach, the stretched arm's best effort for poses out of it.
    """
    pos = jnp.asarray(pos, jnp.float32)
    rot = jnp.asarray(rot, jnp.float32)
    rb = jnp.asarray(rm65.BASE_ROT_IN_ORIGIN, jnp.float32)
    pb = jnp.asarray(rm65.BASE_POS_IN_ORIGIN, jnp.float32)
    r_flange = rb.T @ rot
    w = rb.T @ (pos - pb) - rm65.WRIST_TO_TCP * r_flange[:, 2]
    rho = jnp.hypot(w[0], w[1])
    v = w[2] - _D1
    c3 = jnp.clip((rho**2 + v**2 - _A2**2 - _D4**2) / (2.0 * _A2 * _D4), -1.0, 1.0)
    out = []
    for shoulder in (1.0, -1.0):
        q1 = _wrap(jnp.arctan2(w[1], w[0]) + (0.0 if shoulder > 0 else np.pi))
        u = shoulder * rho
        for elbow in (1.0, -1.0):
            q3 = elbow * jnp.arccos(c3)
            q2 = _wrap(
                jnp.arctan2(v, u)
                - jnp.arctan2(_D4 * jnp.sin(q3), _A2 + _D4 * jnp.cos(q3))
                - np.pi / 2
            )
            r36 = _arm_rotation(q1, q2, q3).T @ r_flange
            for wrist in (1.0, -1.0):
                q4, q5, q6 = _wrist(r36, wrist)
                out.append(jnp.stack([q1, q2, q3, q4, q5, q6]))
    return jnp.stack(out)


__all__ = ["N_BRANCHES", "ik_branches"]
