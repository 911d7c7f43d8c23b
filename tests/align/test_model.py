"""IAAformer: shapes, masks, receptive field, robot priors (K = 1), ablation configs, jit cache."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.align import model
from cia_jax.priors.format import pad_priors, select_keypoints

CFG = model.IAAConfig(window=5, dim=16, heads=2, temporal_layers=1)


@pytest.fixture
def params():
    return model.init_params(CFG, jax.random.key(0))


def test_shape_and_padding_invariance(videos, params):
    v = videos[0]
    z = model.embed(params, v, CFG)
    assert z.shape == (v.length, 128)
    assert bool(jnp.all(jnp.isfinite(z)))
    zp = model.embed(params, pad_priors(v, v.length + 9), CFG)
    np.testing.assert_allclose(zp[: v.length], z, atol=1e-5)


def test_receptive_field_is_the_window(videos, params):
    v = videos[0]
    z = model.embed(params, v, CFG)
    t = 20  # change frame t: only frames within window // 2 of it (and the velocity of t+1) move
    moved = v.replace(wrist_pos=v.wrist_pos.at[t].add(0.1), object_box=v.object_box.at[t].add(0.01))
    dz = np.abs(np.asarray(model.embed(params, moved, CFG) - z)).max(axis=1)
    half = CFG.window // 2
    changed = np.flatnonzero(dz > 1e-6)
    assert changed.min() >= t - half and changed.max() <= t + 1 + half
    assert t in changed


def test_robot_priors_and_ablations(videos, params):
    robot = select_keypoints(videos[1], 1).replace(body_pose=None, global_orient=None)
    np.testing.assert_allclose(
        model.embed(params, robot, CFG), model.embed(params, videos[1], CFG), atol=1e-6
    )  # only the wrist keypoint is read
    for cfg in (dataclasses.replace(CFG, inputs="pose"), dataclasses.replace(CFG, attention=False)):
        p = model.init_params(cfg, jax.random.key(1))
        assert model.embed(p, robot, cfg).shape == (robot.length, 128)
    pose_cfg = dataclasses.replace(CFG, inputs="pose")
    p = model.init_params(pose_cfg, jax.random.key(1))
    other_obj = robot.replace(object_box=robot.object_box[::-1], contact=1.0 - robot.contact)
    np.testing.assert_allclose(model.embed(p, other_obj, pose_cfg), model.embed(p, robot, pose_cfg))
    with pytest.raises(ValueError, match="window must be odd"):
        model.IAAConfig(window=4)


def test_vmap_and_no_recompile(videos, params):
    from cia_jax.priors.format import pad_batch

    batch = pad_batch(videos[:3])
    f = jax.vmap(model.embed, in_axes=(None, 0, None))
    z = f(params, batch, CFG)
    assert z.shape == (3, batch.length, 128)
    before = model.embed._cache_size()
    model.embed(params, videos[0], CFG)
    model.embed(params, videos[0].replace(wrist_pos=videos[0].wrist_pos + 1.0), CFG)
    assert model.embed._cache_size() <= before + 1


def test_6d_rotation_input_is_continuous_at_pi():
    """The same rotation as `+pi n` and `-pi n` (the sign axis-angle leaves arbitrary) gives one
    6-D input, the first two columns of the rotation matrix; the model embeds it."""
    from scipy.spatial.transform import Rotation

    from cia_jax.priors.format import Priors

    t = 6
    n = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    aa = np.stack([np.pi * n * (1 if i % 2 else -1) for i in range(t)]).astype(np.float32)
    p = Priors(
        wrist_pos=jnp.zeros((t, 3)),
        wrist_rot=jnp.asarray(aa),
        keypoints_2d=jnp.full((t, 1, 2), 0.5),
        contact=jnp.zeros(t),
        object_box=jnp.full((t, 4), 0.5),
        mask=jnp.ones(t, bool),
    )
    cfg = model.IAAConfig(window=3, dim=16, heads=2, temporal_layers=1, out_dim=8, rotation="6d")
    action, _ = model.frame_features(p, cfg)
    assert action.shape == (t, cfg.action_dim)
    six = np.asarray(action[:, 6:12])
    ref = Rotation.from_rotvec(aa.astype(np.float64)).as_matrix()[:, :, :2].reshape(t, 6)
    np.testing.assert_allclose(six, ref, atol=1e-5)
    assert np.ptp(six, axis=0).max() < 1e-5  # one rotation, one input
    axis_angle, _ = model.frame_features(p, dataclasses.replace(cfg, rotation="axis_angle"))
    assert (
        np.ptp(np.asarray(axis_angle[:, 6:9]), axis=0).max() > 4.0
    )  # the sign flips: 2 pi / sqrt 2
    z = model.embed(model.init_params(cfg, jax.random.PRNGKey(0)), p, cfg)
    assert z.shape == (t, 8) and np.all(np.isfinite(np.asarray(z)))
