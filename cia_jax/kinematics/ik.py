"""The one damped-least-squares (DLS) inverse kinematics of the RM65 tcp, in JAX.

One iteration (`dls_step`) from joints `q` toward a tcp pose `(pos_t [3], rot_t [3, 3])` in
the anchor frame:

    e   = [pos_t - p(q);  w log(rot_t R(q)^T)]          (metres; w = rot_weight m/rad)
    J_w = diag(1, 1, 1, w, w, w) J(q)                    (`rm65.tcp_pose_and_jacobian`)
    dq  = J_w^T (J_w J_w^T + damping^2 I)^-1 e       (`spd_solve`: unrolled Cholesky)
    dq *= min(1, max_step / max|dq|)                     (only with a `max_step`)
    q'  = clip(q + dq, -limit, limit)

`dls_solve` repeats it on one pose, `dls_solve_path` along a trajectory warm-started frame
to frame. The callers keep their own parameters: the Cartesian controller
(`cia_jax.sim.control`: weight 0.3, damping 0.03, limits less a 2 deg margin, quaternion log)
and the pre-motion safety checks (`cia_jax.hardware.safety`: weight 1, damping from its
config, steps of at most 0.3 rad, the vendor limits, the arccos log). `rot_log` names the log
map of the rotation error: "quaternion" (`rotations.matrix_to_axis_angle`) or "acos"
(`rotations.matrix_to_axis_angle_acos`); both give the same vector away from pi.

`rot_weight`, `max_step` and `rot_log` are static Python values; `limit` and `damping` may be
traced (the safety checks pass them as arguments of a jitted function).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cia_jax.kinematics.rm65 import tcp_pose_and_jacobian
from cia_jax.kinematics.rotations import matrix_to_axis_angle, matrix_to_axis_angle_acos

ROT_LOGS = {"quaternion": matrix_to_axis_angle, "acos": matrix_to_axis_angle_acos}


def _log(rot_log: str):
    if rot_log not in ROT_LOGS:
        raise ValueError(f"rot_log must be one of {sorted(ROT_LOGS)}, got {rot_log!r}")
    return ROT_LOGS[rot_log]


def spd_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """`x` with `a x = b` for a symmetric positive definite `a [n, n]` (small, static `n`) and
    `b [n]`: Cholesky unrolled into plain arithmetic, then the two triangular solves.

    The DLS normal matrix `J_w J_w^T + damping^2 I` is SPD (damping > 0). `jnp.linalg.solve`
    lowers on the CPU to a LAPACK LU custom call per 6x6 system, which a `vmap` over thousands
    of them (64 candidates x 9 start candidates x 64 tracked rows in the start-branch search) runs
    one matrix at a time; this unrolled form is elementwise over the batch and fuses with the
    rest of the iteration (the feasible plans of 64 grasp candidates: 1.58 s -> 0.95 s here).
    Equal to `jnp.linalg.solve` to float32 rounding (`tests/kinematics/test_ik.py`).
    """
    n = a.shape[-1]
    low = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            acc = a[..., i, j]
            for k in range(j):
                acc = acc - low[i][k] * low[j][k]
            low[i][j] = jnp.sqrt(acc) if i == j else acc / low[j][j]
    y = [None] * n
    for i in range(n):
        acc = b[..., i]
        for k in range(i):
            acc = acc - low[i][k] * y[k]
        y[i] = acc / low[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - low[k][i] * x[k]
        x[i] = acc / low[i][i]
    return jnp.stack(x, axis=-1)


def pose_error(
    q: jax.Array, pos_t: jax.Array, rot_t: jax.Array, rot_log: str = "quaternion"
) -> jax.Array:
    """`[6]` error (position metres, rotation vector radians) from tcp(q) to `(pos_t, rot_t)`."""
    pos, rot, _ = tcp_pose_and_jacobian(q)
    return jnp.concatenate([pos_t - pos, _log(rot_log)(rot_t @ rot.T)])


def dls_step(
    q: jax.Array,
    pos_t: jax.Array,
    rot_t: jax.Array,
    *,
    limit: jax.Array,
    damping: float | jax.Array,
    rot_weight: float = 1.0,
    max_step: float | None = None,
    rot_log: str = "quaternion",
) -> jax.Array:
    """One DLS iteration (module docstring).

    Args:
      q: `[6]` joints, radians (float32).
      pos_t, rot_t: target tcp position `[3]` (metres) and rotation `[3, 3]`, anchor frame.
      limit: `[6]` symmetric joint limits (radians) the iterate is clipped to.
      damping: DLS damping lambda (squared in the normal equations).
      rot_weight: metres per radian of rotation error against position error (static).
      max_step: largest joint change of one iteration, radians (static; None: unbounded).
      rot_log: "quaternion" or "acos", the log map of the rotation error (static).

    Returns:
      `[6]` next joints.
    """
    pos, rot, jac = tcp_pose_and_jacobian(q)
    r_err = _log(rot_log)(rot_t @ rot.T)
    if rot_weight == 1.0:
        err, jw = jnp.concatenate([pos_t - pos, r_err]), jac
    else:
        err = jnp.concatenate([pos_t - pos, rot_weight * r_err])
        w = jnp.concatenate([jnp.ones(3), jnp.full(3, rot_weight)])
        jw = jac * w[:, None]
    eye = jnp.eye(6, dtype=q.dtype)
    dq = jw.T @ spd_solve(jw @ jw.T + damping**2 * eye, err)
    if max_step is not None:
        dq = dq * jnp.minimum(1.0, max_step / jnp.maximum(jnp.max(jnp.abs(dq)), 1e-9))
    return jnp.clip(q + dq, -limit, limit)


def dls_solve(q0: jax.Array, pos_t: jax.Array, rot_t: jax.Array, iters: int, **params) -> jax.Array:
    """`[6]` joints after `iters` `dls_step`s from `q0 [6]` toward `(pos_t, rot_t)`; `params`
    are `dls_step`'s keyword arguments."""
    return jax.lax.fori_loop(0, iters, lambda _, x: dls_step(x, pos_t, rot_t, **params), q0)


def residuals(
    q: jax.Array, pos_t: jax.Array, rot_t: jax.Array, rot_log: str = "quaternion"
) -> tuple[jax.Array, jax.Array]:
    """`(position error m, rotation error rad)`, the norms of `pose_error`."""
    err = pose_error(q, pos_t, rot_t, rot_log)
    return jnp.linalg.norm(err[:3]), jnp.linalg.norm(err[3:])


def dls_solve_path(
    pos: jax.Array,
    rot: jax.Array,
    q0: jax.Array,
    iters_first: int,
    iters: int,
    **params,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """DLS IK of a tcp trajectory, warm-started frame to frame.

    Args:
      pos: `[T, 3]` tcp positions, anchor frame, metres.
      rot: `[T, 3, 3]` tcp rotations, anchor frame.
      q0: `[6]` start joints (radians) for frame 0.
      iters_first, iters: `dls_step`s for frame 0 and for each later frame (static).
      **params: `dls_step`'s keyword arguments.

    Returns:
      `(q [T, 6] radians, pos_err [T] metres, rot_err [T] radians)`, the residuals measured
      with the same `rot_log`.
    """
    rot_log = params.get("rot_log", "quaternion")

    def solve(q, pos_t, rot_t, n):
        q = dls_solve(q, pos_t, rot_t, n, **params)
        pe, re = residuals(q, pos_t, rot_t, rot_log)
        return q, pe, re

    q_first, pe0, re0 = solve(q0, pos[0], rot[0], iters_first)

    def step(q, target):
        q, pe, re = solve(q, target[0], target[1], iters)
        return q, (q, pe, re)

    _, (qs, pe, re) = jax.lax.scan(step, q_first, (pos[1:], rot[1:]))
    qs = jnp.concatenate([q_first[None], qs])
    return qs, jnp.concatenate([pe0[None], pe]), jnp.concatenate([re0[None], re])
