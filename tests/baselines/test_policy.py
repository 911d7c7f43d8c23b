"""The shared action encoding: rotation increments agree with scipy, replaying a
demonstration's own actions reproduces it (across the +-pi branch cut of axis-angle), and the
rollout start is the medoid start row computed by brute force."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from cia_jax.baselines import policy as pol


def _tool_down_demo(steps=20):
    """A tool pointing down (rotation near pi) that turns about a tilted axis through pi, so
    the axis-angle of the rows crosses the branch cut."""
    t = np.linspace(0, 1, steps)
    rots = Rotation.from_rotvec(np.pi * np.array([1.0, 0.0, 0.0])) * Rotation.from_rotvec(
        np.outer(t - 0.5, [0.1, 0.3, 0.8])
    )
    rv = rots.as_rotvec()
    pos = np.stack([0.3 + 0.1 * t, -0.2 + 0.05 * t, 0.02 * np.sin(3 * t)], axis=1)
    grip = (t > 0.6).astype(float)[:, None]
    return np.concatenate([pos, rv, grip], axis=1).astype(np.float32), rots


def test_rotation_increments_match_scipy_and_replay_the_demonstration():
    demo, rots = _tool_down_demo()
    obs, act, nxt = jax.jit(pol.transitions, static_argnums=0)(
        "bc", jnp.asarray(demo), jnp.zeros(3)
    )
    ref = (rots[1:] * rots[:-1].inv()).as_rotvec()
    np.testing.assert_allclose(np.asarray(act[:, 3:6]), ref, atol=2e-5)
    assert np.abs(np.asarray(act[:, 3:6])).max() < 0.1  # small increments, not absolute angles
    rows, step = [jnp.asarray(demo[0])], jax.jit(pol.apply_action)
    for a in act:
        rows.append(step(rows[-1], a))
    out = np.stack([np.asarray(r) for r in rows])
    np.testing.assert_allclose(out[:, :3], demo[:, :3], atol=1e-5)
    np.testing.assert_allclose(out[:, 6], demo[:, 6], atol=1e-6)
    got = Rotation.from_rotvec(out[:, 3:6])
    assert np.max((got * rots.inv()).magnitude()) < 1e-4  # the same rotations
    assert np.abs(np.diff(out[:, 3:6], axis=0)).max() < 0.2  # and a continuous channel


def test_medoid_start_is_the_brute_force_medoid():
    rng = np.random.default_rng(0)
    n = 9
    pos = rng.normal(size=(n, 3)) * 0.05
    rv = (
        Rotation.from_rotvec([np.pi, 0, 0]) * Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.3)
    ).as_rotvec()
    trajs = np.zeros((n, 4, 7), np.float32)
    trajs[:, 0, :3], trajs[:, 0, 3:6] = pos, rv
    trajs[:, 1:] = 5.0  # only the start rows matter
    r = Rotation.from_rotvec(rv)
    d = np.array(
        [
            [
                np.linalg.norm(pos[i] - pos[j])
                + pol.ROT_METRES_PER_RAD * (r[j] * r[i].inv()).magnitude()
                for j in range(n)
            ]
            for i in range(n)
        ]
    )
    np.testing.assert_allclose(
        np.asarray(jax.jit(pol.start_distances)(jnp.asarray(trajs[:, 0]))), d, atol=1e-4
    )
    got = np.asarray(jax.jit(pol.medoid_start)(jnp.asarray(trajs)))
    np.testing.assert_array_equal(got, trajs[np.argmin(d.sum(1)), 0])
