"""Domain randomisation as a pure function `(mjx.Model, key) -> mjx.Model` (vmap it over keys).

Scales, each by an independent uniform factor (ranges below): the friction of every explicit
contact pair (the only contacts in these models, so `geom_friction` would have no effect), the
mass and rotational inertia of every body (inertia scaled with the mass, so the mass
distribution keeps its shape), joint damping, and the position-actuator gains (`kp` enters
both the gain and the bias term, so they are scaled together).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from mujoco import mjx

FRICTION_SCALE = (0.7, 1.3)
MASS_SCALE = (0.8, 1.2)
DAMPING_SCALE = (0.8, 1.2)
KP_SCALE = (0.9, 1.1)


def _scale(key, shape, lo_hi):
    return jax.random.uniform(key, shape, jnp.float32, *lo_hi)


def randomize(m: mjx.Model, key: jax.Array) -> mjx.Model:
    """Returns `m` with randomised friction, masses, damping and actuator gains (pure)."""
    k_f, k_m, k_d, k_p = jax.random.split(key, 4)
    f = _scale(k_f, (m.pair_friction.shape[0], 1), FRICTION_SCALE)
    s = _scale(k_m, (m.body_mass.shape[0],), MASS_SCALE)
    dmp = _scale(k_d, m.dof_damping.shape, DAMPING_SCALE)
    kp = _scale(k_p, (m.actuator_gainprm.shape[0],), KP_SCALE)
    gain = m.actuator_gainprm.at[:, 0].multiply(kp)
    bias = m.actuator_biasprm.at[:, 1].multiply(kp)
    return m.replace(
        pair_friction=m.pair_friction * f,
        body_mass=m.body_mass * s,
        body_inertia=m.body_inertia * s[:, None],
        dof_damping=m.dof_damping * dmp,
        actuator_gainprm=gain,
        actuator_biasprm=bias,
    )
