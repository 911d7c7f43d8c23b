"""CLS: the classifier separates two known distributions as well as sklearn's logistic
regression, its features ignore what only tells the embodiments apart, label smoothing keeps
it from saturating, early stopping reports a correct held-out accuracy, and the reward is the
log-odds of "human" placed on the last valid frame."""

import jax
import jax.numpy as jnp
import numpy as np
from sklearn.linear_model import LogisticRegression

from cia_jax.baselines import cls, rewards
from cia_jax.priors.format import Priors


def _gaussians(rng, n, d=10):
    mu = np.zeros(d)
    mu[:3] = [1.0, -0.7, 0.5]
    x = np.concatenate([rng.normal(size=(n, d)) + mu, rng.normal(size=(n, d)) - mu])
    return x.astype(np.float32), np.concatenate([np.ones(n), np.zeros(n)])


def test_classifier_matches_logistic_regression():
    rng = np.random.default_rng(0)
    x, y = _gaussians(rng, 600)
    xt, yt = _gaussians(rng, 600)
    ref = LogisticRegression().fit(x, y).score(xt, yt)
    for hidden in ((), (16,)):
        p = cls.fit(
            cls.ClassifierConfig(hidden=hidden, steps=800),
            jnp.asarray(x),
            jnp.asarray(y),
            jax.random.PRNGKey(0),
        )
        acc = np.mean((np.asarray(cls.predict_proba(p, jnp.asarray(xt))) > 0.5) == yt)
        assert acc > ref - 0.02, (hidden, acc, ref)
    assert ref > 0.85  # the distributions are separable enough for the comparison to mean something


def test_early_stopping_reports_the_held_out_accuracy_of_what_it_returns():
    rng = np.random.default_rng(1)
    x, y = _gaussians(rng, 40, d=30)  # few samples, many dims: training overfits
    xv, yv = _gaussians(rng, 200, d=30)
    cfg = cls.ClassifierConfig(hidden=(64,), steps=1500, l2=0.0, label_smoothing=0.0, lr=1e-2)
    p, rep = cls.fit(
        cfg, jnp.asarray(x), jnp.asarray(y), jax.random.PRNGKey(0), jnp.asarray(xv), jnp.asarray(yv)
    )
    z = np.asarray(cls.logits(p, jnp.asarray(xv)))
    acc = np.mean((z > 0) == (yv > 0.5))  # balanced classes: plain accuracy = balanced accuracy
    np.testing.assert_allclose(float(rep["val_accuracy"]), acc, atol=1e-6)
    nll = np.mean(np.logaddexp(0, z) - yv * z)
    np.testing.assert_allclose(float(rep["val_loss"]), nll, rtol=1e-4)
    assert 0 < float(rep["best_step"]) < cfg.steps  # stopped before the overfitted end
    last = cls.fit(cfg, jnp.asarray(x), jnp.asarray(y), jax.random.PRNGKey(0))
    zl = np.asarray(cls.logits(last, jnp.asarray(xv)))
    assert np.mean(np.logaddexp(0, zl) - yv * zl) > nll  # the end of training is worse held out


def _videos(n, t, offset, key, contact_at=None):
    k = jax.random.split(key, 3)
    contact_at = t // 2 if contact_at is None else contact_at
    return Priors(
        wrist_pos=jax.random.normal(k[0], (n, t, 3)) * 0.05 + offset,
        wrist_rot=jnp.zeros((n, t, 3)),
        keypoints_2d=jax.random.uniform(k[1], (n, t, 1, 2)),
        contact=(jnp.arange(t) > contact_at).astype(jnp.float32)[None].repeat(n, 0),
        object_box=jax.random.uniform(k[2], (n, t, 4)) * 0.5,
        mask=jnp.arange(t)[None].repeat(n, 0) < t - 3,
    )


def test_features_ignore_embodiment_only_differences():
    """A constant offset of the wrist, a different wrist rotation, other image keypoints and a
    shifted camera framing of the object leave the features unchanged."""
    v = _videos(3, 20, 0.0, jax.random.PRNGKey(1))
    w = v.replace(
        wrist_pos=v.wrist_pos + jnp.array([0.1, -0.2, 0.05]),
        wrist_rot=v.wrist_rot + jnp.array([np.pi, 0.0, 0.3]),
        keypoints_2d=1.0 - v.keypoints_2d,
        object_box=v.object_box + jnp.array([0.2, 0.1, 0.2, 0.1]),
    )
    np.testing.assert_allclose(
        np.asarray(cls.batch_features(v, 8)), np.asarray(cls.batch_features(w, 8)), atol=1e-5
    )
    moved = v.replace(contact=jnp.roll(v.contact, 5, axis=1))  # the task's own timing does count
    assert np.abs(np.asarray(cls.batch_features(moved, 8) - cls.batch_features(v, 8))).max() > 0.5


def test_video_classifier_is_smoothed_and_reward_is_log_odds_on_last_frame():
    human = _videos(20, 30, 0.1, jax.random.PRNGKey(1), contact_at=10)  # grasps early
    robot = _videos(20, 24, -0.1, jax.random.PRNGKey(2), contact_at=20)  # grasps late
    p, rep = cls.train_on_videos(
        cls.ClassifierConfig(frames=8, steps=300), human, robot, jax.random.PRNGKey(3)
    )
    assert abs(rep["val_accuracy"] - 1.0) < 1e-5 and rep["n_holdout"] == 10 and rep["n_train"] == 30
    ph, pr = np.asarray(cls.p_human(p, human)), np.asarray(cls.p_human(p, robot))
    assert ph.min() > 0.8 and pr.max() < 0.2  # separated ...
    assert ph.max() < 0.97 and pr.min() > 0.03  # ... but not saturated (targets 0.95 / 0.05)
    raw = cls.train_on_videos(
        cls.ClassifierConfig(frames=8, steps=300, l2=0.0, label_smoothing=0.0),
        human,
        robot,
        jax.random.PRNGKey(3),
    )[0]
    assert np.median(np.asarray(cls.p_human(raw, robot))) < 0.01  # unregularised, it saturates
    lo = np.asarray(cls.log_odds(p, robot))
    np.testing.assert_allclose(1 / (1 + np.exp(-lo)), pr, rtol=1e-5)
    src = rewards.cls_source(p)
    fr = src.frames(robot, jax.random.PRNGKey(0))
    assert fr.shape == (20, 24)
    np.testing.assert_allclose(fr[:, 20], lo, rtol=1e-5)  # last valid frame (mask: t < 21)
    np.testing.assert_allclose(fr.sum(1), lo, rtol=1e-5)
    np.testing.assert_allclose(src.fitness(robot, None), lo, rtol=1e-5)
