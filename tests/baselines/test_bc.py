"""BC's learning signal: the regression fits a known linear map like least squares (sklearn),
the data set pairs each commanded pose with the action that leads to the next row, and the
autoregressive rollout replays a demonstration the policy has memorised."""

import jax
import jax.numpy as jnp
import numpy as np
from sklearn.linear_model import LinearRegression

from cia_jax.baselines import bc
from cia_jax.baselines import policy as pol
from cia_jax.trajgan.contact import contact_point


def test_linear_bc_matches_least_squares():
    """With identity activations the three layers are one linear map: Adam on the MSE reaches
    the least-squares solution of a noisy known map (sklearn LinearRegression)."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 6)).astype(np.float32)
    a = rng.normal(size=(6, 7)).astype(np.float32)
    b = rng.normal(size=7).astype(np.float32)
    y = x @ a + b + 0.05 * rng.normal(size=(2000, 7)).astype(np.float32)
    cfg = bc.BCConfig(hidden=(16, 16), activation="identity", steps=1500, lr=3e-3)
    params = bc.fit(cfg, jnp.asarray(x), jnp.asarray(y), jax.random.PRNGKey(0))
    x_test = rng.normal(size=(200, 6)).astype(np.float32)
    ref = LinearRegression().fit(x, y).predict(x_test)
    got = np.asarray(bc.predict(params, jnp.asarray(x_test)))
    np.testing.assert_allclose(got, ref, atol=0.03)
    np.testing.assert_allclose(ref, x_test @ a + b, atol=0.03)  # and sklearn recovers the map


def test_nonlinear_bc_fits_better_than_linear():
    """ReLU layers fit a nonlinear map that no linear regression can (R^2 well above)."""
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, size=(3000, 6)).astype(np.float32)
    y = np.stack([np.sin(2 * x[:, i % 6]) * x[:, (i + 1) % 6] for i in range(7)], axis=1).astype(
        np.float32
    )
    params = bc.fit(
        bc.BCConfig(hidden=(64, 64), steps=2000),
        jnp.asarray(x),
        jnp.asarray(y),
        jax.random.PRNGKey(1),
    )
    r2 = lambda p: 1 - np.mean((p - y) ** 2) / np.mean((y - y.mean(0)) ** 2)
    lin = LinearRegression().fit(x, y).predict(x)
    assert r2(np.asarray(bc.predict(params, jnp.asarray(x)))) > r2(lin) + 0.3


def _demo(c, steps=12):
    """A demonstration: straight line from home to the contact point c, close, lift."""
    home = np.array([0.2, -0.27, 0.05])
    t = np.linspace(0, 1, steps)[:, None]
    reach = np.minimum(t / 0.6, 1.0)
    pos = home + reach * (c - home) + np.maximum(t - 0.6, 0) * np.array([0, 0, 0.3])
    grip = (t[:, 0] >= 0.6).astype(np.float32)
    rot = np.tile([np.pi, 0, 0], (steps, 1))
    return np.concatenate([pos, rot, grip[:, None]], axis=1).astype(np.float32)


def test_dataset_and_rollout_replay_a_demonstration():
    cs = [np.array([0.35, -0.2, -0.05]), np.array([0.42, -0.3, 0.0]), np.array([0.3, -0.15, 0.02])]
    trajs = jnp.asarray(np.stack([_demo(c) for c in cs]))
    x, y = bc.dataset(trajs)
    assert x.shape == (3 * 11, 6) and y.shape == (3 * 11, 7)
    c0 = np.asarray(contact_point(trajs[0]))
    np.testing.assert_allclose(c0, cs[0], atol=0.02)  # the contact channel closes at c
    np.testing.assert_allclose(np.asarray(x[:11, 3:]), np.asarray(trajs[0, :-1, :3]), atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(y[:11, :3]), np.diff(np.asarray(trajs[0, :, :3]), axis=0), atol=1e-6
    )
    # rollout of a policy that knows the demonstration's actions reproduces it exactly
    demo = np.asarray(trajs[0])
    table = {
        tuple(np.round(o, 5)): a
        for o, a in zip(np.asarray(x[:11]), np.asarray(y[:11]), strict=True)
    }
    nearest = lambda o: jnp.asarray(
        min(table.items(), key=lambda kv: np.sum((np.array(kv[0]) - o) ** 2))[1]
    )
    rows, step = [demo[0]], jax.jit(pol.apply_action)
    for t in range(11):
        o = np.asarray(pol.observation("bc", jnp.asarray(c0), jnp.asarray(rows[-1]), t, 12))
        rows.append(np.asarray(step(jnp.asarray(rows[-1]), nearest(o))))
    np.testing.assert_allclose(np.stack(rows), demo, atol=1e-5)
    # and the trained BC rollout goes to the right place
    params = bc.train(bc.BCConfig(hidden=(64, 64), steps=1500), trajs, jax.random.PRNGKey(2))
    out = np.asarray(bc.rollout(params, jnp.asarray(c0), 12))
    assert out.shape == (12, 7) and np.all(np.isfinite(out))
    assert np.linalg.norm(out[:, :3] - demo[:, :3], axis=1).max() < 0.03
