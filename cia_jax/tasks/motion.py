"""Pieces of the scripted motions: waypoint interpolation, hand orientations, grasp geometry.

Each task's scripted reference (`Task.reference`) is a short list of waypoints `(time
fraction, tcp position, hand yaw, gripper)`, linearly interpolated to `steps` rows of `[7]`
(tcp position in the anchor frame, axis-angle rotation, gripper in [0, 1]). They exist to check
that the scenes, the controller and the success detectors work together (a correct script
succeeds, a shifted one fails), as sanity baselines, and as the motion the synthetic human
demonstrator performs; the learned pipeline never sees them.

Hand orientations (anchor frame): `FINGERS_DOWN` has the palm facing forward (+x) and the
fingers pointing down, so the curled fingers hook under a horizontal bar or an object;
`PALM_LEFT` has the fingers forward and the palm facing +y, for a vertical door handle.
`grasp_offset` puts a bar or object of radius / half-size `r` where the curled fingers, the
palm and the thumb enclose it.

The hand dimensions the motions are written for live here, and `cia_jax/sim/hand.py` builds
the hand from them (hand frame: z the approach axis, fingers curl toward +x; metres).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

PALM_HALF = (0.014, 0.038, 0.045)  # box half-sizes (x normal, y width, z length)
FINGER_BASE_Z = 0.14
# name, lateral offset y, proximal length, distal length, radius, distal coupling ratio
FINGERS = (
    ("index", 0.0255, 0.040, 0.032, 0.0080, 1.13),
    ("middle", 0.0085, 0.044, 0.034, 0.0082, 1.13),
    ("ring", -0.0085, 0.040, 0.032, 0.0080, 1.08),
    ("pinky", -0.0255, 0.034, 0.028, 0.0075, 1.15),
)

PALM_LEFT = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
FINGERS_DOWN = np.diag([1.0, -1.0, -1.0])  # palm facing +x, fingers pointing down


def grasp_offset(r: jax.Array) -> jax.Array:
    """`[3]` from the tcp to the centre of a held object / bar of radius `r`, hand frame."""
    px = PALM_HALF[0]
    z_inner = FINGER_BASE_Z - 0.008  # inner face of the curled proximal phalanges
    return jnp.stack([px + r + 0.003, 0.0, z_inner - r - 0.10])


def interp(steps: int, times, values) -> jax.Array:
    """Piecewise-linear `[steps, D]` through `values [W, D]` at fractions `times [W]`."""
    t = jnp.linspace(0.0, 1.0, steps)
    v = jnp.asarray(values)
    return jax.vmap(lambda col: jnp.interp(t, jnp.asarray(times), col), 1, 1)(v)


def assemble(steps, times, pos, rots, grip) -> jax.Array:
    """`[steps, 7]` from waypoint positions `pos`, per-row rotations `rots [steps, 3]` and
    waypoint gripper commands `grip` at fractions `times`."""
    p = interp(steps, times, jnp.stack(pos))
    g = interp(steps, times, jnp.asarray(grip)[:, None])
    return jnp.concatenate([p, rots, g], axis=1)


def min_jerk(s):
    """Min-jerk progress `10 s^3 - 15 s^4 + 6 s^5` of a fraction `s` (clipped to [0, 1])."""
    s = jnp.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def two_legs(start, via, end, s):
    """The point at fraction `s` of the arc length along the straight legs `start -> via ->
    end` (`[3]` points; `s` broadcasts, e.g. `[N, 1]`). The path never leaves the box of its
    three points, as a curve through `via` would."""
    l1, l2 = jnp.linalg.norm(via - start), jnp.linalg.norm(end - via)
    arc = s * (l1 + l2)
    return jnp.where(
        arc <= l1,
        start + (via - start) * (arc / jnp.maximum(l1, 1e-6)),
        via + (end - via) * jnp.clip((arc - l1) / jnp.maximum(l2, 1e-6), 0.0, 1.0),
    )
