"""Every rotation helper of cia-jax: axis-angle <-> matrix, elementary rotations, Realman's
X-Y-Z euler angles, the 6-D rotation, the camera `look_at`, and axis-angle unwrapping.

Pure array code that imports nothing of cia-jax. Functions that the numpy side needs (the
hardware adapters, the MJCF generator) take an array namespace `xp` (`jax.numpy` by default,
`numpy` for float64 host code), so both sides run the same formulas; with `xp=jnp` they are
traceable and differentiable. Angles are radians; a rotation vector (axis-angle) is the axis
times the angle; matrices act on column vectors (`R @ v`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def axis_angle_to_matrix(aa, xp=jnp):
    """Rodrigues: `[..., 3]` axis-angle (radians) to `[..., 3, 3]`; exact and smooth at 0."""
    theta2 = xp.sum(aa * aa, axis=-1, keepdims=True)[..., None]
    small = theta2 < 1e-8
    # sin(t)/t and (1-cos t)/t^2 with Taylor expansions near zero; the safe value keeps the
    # unused branch (and so the gradient) finite at exactly zero.
    safe2 = xp.where(small, 1.0, theta2)
    theta = xp.sqrt(safe2)
    a = xp.where(small, 1.0 - theta2 / 6.0, xp.sin(theta) / theta)
    b = xp.where(small, 0.5 - theta2 / 24.0, (1.0 - xp.cos(theta)) / safe2)
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    zero = xp.zeros_like(x)
    k = xp.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(aa.shape[:-1] + (3, 3))
    eye = xp.eye(3, dtype=aa.dtype)
    return eye + a * k + b * (k @ k)


def matrix_to_axis_angle(r, xp=jnp):
    """`[..., 3, 3]` rotation matrices to `[..., 3]` axis-angle (angle in [0, pi]).

    Uses the quaternion route (Shepperd's method via the largest diagonal term), which is
    stable near 0 and near pi.
    """
    m = r
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = xp.stack(
        [
            xp.stack(
                [
                    1 + tr,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            xp.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            xp.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            xp.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
                ],
                -1,
            ),
        ],
        axis=-2,
    )
    diag = xp.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    idx = xp.argmax(diag, axis=-1)
    q = xp.take_along_axis(cands, idx[..., None, None], axis=-2)[..., 0, :]
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    q = xp.where(q[..., :1] < 0, -q, q)  # w >= 0 -> angle in [0, pi]
    w, v = q[..., 0], q[..., 1:]
    s = xp.linalg.norm(v, axis=-1)
    angle = 2.0 * xp.arctan2(s, w)
    # angle / sin(angle/2) with its limit 2 at zero.
    factor = xp.where(s < 1e-7, 2.0 / xp.maximum(w, 1e-7), angle / xp.maximum(s, 1e-12))
    return v * factor[..., None]


def matrix_to_axis_angle_acos(r: jax.Array) -> jax.Array:
    """`[3, 3]` rotation to `[3]` axis-angle by the trace route: angle `arccos((tr - 1) / 2)`,
    axis from the antisymmetric part. Accurate away from pi; at pi the antisymmetric part
    vanishes and so does the result, so use `matrix_to_axis_angle` for anything but a small
    residual. The safety checks' IK measures its residuals with it (`hardware.safety`)."""
    cos = jnp.clip((jnp.trace(r) - 1.0) * 0.5, -1.0, 1.0)
    angle = jnp.arccos(cos)
    vee = 0.5 * jnp.stack([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    sin = jnp.sin(angle)
    scale = jnp.where(sin > 1e-6, angle / jnp.maximum(sin, 1e-6), 1.0)
    return vee * scale


def axis_angle_to_6d(aa: jax.Array) -> jax.Array:
    """`[..., 3]` axis-angle to the continuous 6-D rotation `[..., 6]` (Zhou et al. 2019): the
    first two columns of the matrix, row by row."""
    return axis_angle_to_matrix(aa)[..., :, :2].reshape(aa.shape[:-1] + (6,))


def rot_x(a, xp=jnp):
    """`[3, 3]` rotation by `a` radians about x."""
    c, s = xp.cos(a), xp.sin(a)
    z, o = xp.zeros_like(a), xp.ones_like(a)
    return xp.stack([xp.stack([o, z, z]), xp.stack([z, c, -s]), xp.stack([z, s, c])])


def rot_y(a, xp=jnp):
    """`[3, 3]` rotation by `a` radians about y."""
    c, s = xp.cos(a), xp.sin(a)
    z, o = xp.zeros_like(a), xp.ones_like(a)
    return xp.stack([xp.stack([c, z, s]), xp.stack([z, o, z]), xp.stack([-s, z, c])])


def rot_z(a, xp=jnp):
    """`[3, 3]` rotation by `a` radians about z."""
    c, s = xp.cos(a), xp.sin(a)
    z, o = xp.zeros_like(a), xp.ones_like(a)
    return xp.stack([xp.stack([c, -s, z]), xp.stack([s, c, z]), xp.stack([z, z, o])])


def euler_xyz_to_matrix(rpy, xp=jnp):
    """Realman's pose angles `[rx, ry, rz]` (fixed-axis X-Y-Z, R = Rz Ry Rx) to `[3, 3]`."""
    return rot_z(rpy[2], xp) @ rot_y(rpy[1], xp) @ rot_x(rpy[0], xp)


def matrix_to_euler_xyz(r, xp=jnp):
    """Inverse of `euler_xyz_to_matrix` (away from ry = +-90 deg): `[3, 3]` to `[3]`."""
    ry = xp.arcsin(xp.clip(-r[2, 0], -1.0, 1.0))
    rx = xp.arctan2(r[2, 1], r[2, 2])
    rz = xp.arctan2(r[1, 0], r[0, 0])
    return xp.stack([rx, ry, rz])


def look_at(eye, target, up, xp=jnp):
    """`[3, 3]` world-to-camera rotation (rows: camera x right, y down, z forward) of a camera
    at `eye [3]` looking at `target [3]`, with `up [3]` pointing up in the image."""
    fwd = target - eye
    fwd = fwd / xp.linalg.norm(fwd)
    right = xp.cross(fwd, up)
    right = right / xp.linalg.norm(right)
    down = xp.cross(fwd, right)
    return xp.stack([right, down, fwd])


def unwrap_axis_angle(aa: jax.Array) -> jax.Array:
    """Makes an axis-angle sequence `[T, 3]` continuous in time.

    `matrix_to_axis_angle` returns angles in [0, pi], so a rotation near pi (a hand pointing
    its fingers down has one) flips between `+pi n` and `-pi n` from frame to frame, and
    anything that interpolates or learns the sequence sees jumps of 2 pi. Each frame keeps
    whichever of `theta n` and `(theta - 2 pi) n` (the same rotation) is nearer the previous
    frame, starting from frame 0 as given. Rodrigues' formula accepts any angle, so the result
    is a valid rotation vector of every frame.
    """

    def step(prev, x):
        theta = jnp.linalg.norm(x)
        axis = x / jnp.maximum(theta, 1e-9)
        cands = jnp.stack([x, axis * (theta - 2 * jnp.pi), axis * (theta + 2 * jnp.pi)])
        best = cands[jnp.argmin(jnp.linalg.norm(cands - prev, axis=1))]
        best = jnp.where(theta < 1e-9, x, best)
        return best, best

    _, out = jax.lax.scan(step, aa[0], aa)
    return out
