"""Differentiable contact point C(tau) of a trajectory (Sec. 3.4.1, Eq. 3.4.3).

The contact point is where the gripper closes. The gripper state `g_t` in [0, 1] is first
soft-thresholded at `level` (0.5), `s_t = sigmoid((g_t - level) / temperature)`; the contact
point is the average of the interval midpoints weighted by the positive increments of `s`:

    w_t = relu(s_{t+1} - s_t),   C(tau) = sum_t w_t (p_t + p_{t+1}) / 2 / (sum_t w_t + eps)

i.e. the wrist position where the gripper state rises through `level` (for a single close the
weights sum to ~1 and concentrate on the crossing interval). The threshold matters for human
data: the extracted contact state carries smoothed detector flips, bumps of ~0.25 that a
plain rise-weighted average would count (each shifting C towards the start of the reach);
with temperature 0.05 a bump of 0.25 weighs < 1% of a full close. Multiple closes are
averaged (the six tasks close once). `w` is differentiable, so the gradient reaches both the
positions and the timing of the close. A trajectory whose gripper never crosses the level has
`C = mean position` (the `eps` term), so the function is finite for every input.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cia_jax.trajgan.data import GRIPPER

EPS = 1e-6
LEVEL = 0.5
TEMPERATURE = 0.05


def contact_weights(
    tau: jax.Array, level: float = LEVEL, temperature: float = TEMPERATURE
) -> jax.Array:
    """`[steps - 1]` unnormalised weights of the intervals of `tau [steps, 7]` (rise of the soft-thresholded gripper)."""
    s = jax.nn.sigmoid((tau[:, GRIPPER] - level) / temperature)
    return jax.nn.relu(jnp.diff(s))


def contact_point(
    tau: jax.Array, level: float = LEVEL, temperature: float = TEMPERATURE
) -> jax.Array:
    """`[3]` contact point (anchor frame, metres) of one trajectory `tau [steps, 7]`; vmap for a batch."""
    pos = tau[:, :3]
    mid = 0.5 * (pos[1:] + pos[:-1])
    w = contact_weights(tau, level, temperature)
    return (w @ mid + EPS * jnp.mean(pos, axis=0)) / (jnp.sum(w) + EPS)
