"""Hindsight augmentation: chain consistency, 2D consistency, masks, swap, object stream."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.align import augment
from cia_jax.align.augment import HindsightConfig
from cia_jax.kinematics import rotations
from cia_jax.priors import kinematics as kin
from cia_jax.priors.format import pad_priors
from tests.align.align_fixtures import A_TRUE

NO_SWAP = HindsightConfig(p_swap=0.0)


def test_zero_noise_is_identity(videos):
    cfg = dataclasses.replace(NO_SWAP, sigma_pose=0.0, sigma_pos=0.0, sigma_rot=0.0)
    for v in (videos[0], videos[0].replace(body_pose=None, global_orient=None)):
        out = augment.action_augment(jax.random.key(0), v, videos[1], cfg)
        np.testing.assert_allclose(out.wrist_pos, v.wrist_pos, atol=1e-6)
        np.testing.assert_allclose(out.wrist_rot, v.wrist_rot, atol=2e-5)
        np.testing.assert_allclose(out.keypoints_2d, v.keypoints_2d, atol=1e-6)


def test_body_noise_goes_through_the_chain(videos):
    v = videos[0]
    out = augment.action_augment(jax.random.key(1), v, videos[1], NO_SWAP)
    # Only the right-arm rows of the body pose changed.
    changed = np.abs(np.asarray(out.body_pose - v.body_pose)).max(axis=(0, 2)) > 0
    assert set(np.flatnonzero(changed)) == set(augment.RIGHT_ARM_POSE_ROWS)
    # The fixture's wrist priors are the chain's output, so the augmented ones must equal the
    # chain evaluated on the noisy pose.
    pos, rot = jax.vmap(kin.retarget, in_axes=(0, 0, None))(
        v.global_orient, out.body_pose, kin.rest_offsets()
    )
    np.testing.assert_allclose(out.wrist_pos, pos, atol=1e-5)
    r_out, r_ref = (
        rotations.axis_angle_to_matrix(out.wrist_rot),
        rotations.axis_angle_to_matrix(rot),
    )
    np.testing.assert_allclose(r_out, r_ref, atol=1e-4)
    shift = np.linalg.norm(np.asarray(out.wrist_pos - v.wrist_pos), axis=1)
    assert 0.01 < shift.mean() < 0.3  # centimetres to decimetres: a missed interaction
    # The 2D wrist moves with the 3D wrist through the fixture's affine camera (fitted from the
    # video's own motion, so exact up to the ridge and the motion's span: 5e-3 of the image).
    want_kp = np.clip(0.5 + np.asarray(out.wrist_pos) @ A_TRUE.T * 0.5, 0, 1)
    assert np.abs(np.asarray(out.keypoints_2d[:, 0] - v.keypoints_2d[:, 0])).mean() > 0.01
    np.testing.assert_allclose(out.keypoints_2d[:, 0], want_kp, atol=5e-3)
    np.testing.assert_array_equal(out.keypoints_2d[:, 1:], v.keypoints_2d[:, 1:])
    np.testing.assert_array_equal(out.contact, v.contact)
    np.testing.assert_array_equal(out.object_box, v.object_box)


def test_wrist_noise_without_body_respects_mask(videos):
    v = pad_priors(videos[0].replace(body_pose=None, global_orient=None), 64)
    out = augment.action_augment(jax.random.key(2), v, videos[1], NO_SWAP)
    real = np.asarray(v.mask)
    d = np.asarray(out.wrist_pos - v.wrist_pos)
    assert np.abs(d[real]).max() > 0.01
    np.testing.assert_array_equal(d[~real], 0.0)
    np.testing.assert_array_equal(out.wrist_rot[~real], v.wrist_rot[~real])
    # Smooth: consecutive-frame changes are much smaller than the offset itself.
    assert np.abs(np.diff(d[real], axis=0)).mean() < 0.3 * np.abs(d[real]).mean()


def test_swap_and_object_augmentation(videos):
    v, other = videos[0], videos[3]
    out = augment.action_augment(jax.random.key(3), v, other, HindsightConfig(p_swap=1.0))
    idx = np.round(np.arange(v.length) * (other.length - 1) / (v.length - 1)).astype(int)
    np.testing.assert_array_equal(out.wrist_pos, np.asarray(other.wrist_pos)[idx])
    np.testing.assert_array_equal(out.contact, np.asarray(other.contact)[idx])
    np.testing.assert_array_equal(out.object_box, v.object_box)
    obj = augment.object_augment(v, other)
    np.testing.assert_array_equal(
        obj.object_box, np.repeat(np.asarray(other.object_box[:1]), v.length, 0)
    )
    np.testing.assert_array_equal(obj.wrist_pos, v.wrist_pos)


def test_vmap_jit_no_recompile(videos):
    from cia_jax.priors.format import pad_batch

    batch = pad_batch(videos[:4], 60)
    others = pad_batch(videos[2:6], 60)
    f = jax.jit(jax.vmap(augment.hindsight, in_axes=(0, 0, 0)))
    a, o, neg = f(jax.random.split(jax.random.key(4), 4), batch, others)
    assert a.wrist_pos.shape == batch.wrist_pos.shape
    assert neg.shape == batch.mask.shape and not bool(jnp.any(neg & ~batch.mask))
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(a))
    f(jax.random.split(jax.random.key(5), 4), batch, others)
    assert f._cache_size() == 1


def test_stalled_object_copy_and_its_negative_frames(videos):
    """The stalled copy holds the box from a frame within the contact span; its negatives are
    the frames whose box has come apart from the video's by more than `stall_change` of the
    whole change (numpy reference); `p_stall` 0 / 1 picks the other video's first frame / it."""
    v = videos[1]
    box = np.asarray(v.object_box, np.float64)
    touch = np.flatnonzero(np.asarray(v.contact) > 0.5)
    assert touch.size > 0
    cfg = HindsightConfig()
    seen = set()
    for k in range(12):
        out, neg = augment.stall_object(jax.random.key(k), v, cfg)
        got = np.asarray(out.object_box, np.float64)
        s = int(np.flatnonzero(np.any(got != box, axis=1))[0]) - 1  # last frame still its own
        assert touch[0] <= s <= touch[-1]
        np.testing.assert_array_equal(got[: s + 1], box[: s + 1])
        np.testing.assert_array_equal(got[s:], np.repeat(box[s : s + 1], v.length - s, 0))
        apart = np.abs(box[np.minimum(np.arange(v.length), s)] - box).sum(1)
        want = apart > cfg.stall_change * np.abs(box[-1] - box[0]).sum()
        np.testing.assert_array_equal(np.asarray(neg), want)
        np.testing.assert_array_equal(out.wrist_pos, v.wrist_pos)
        seen.add(s)
    assert len(seen) > 3  # drawn, not fixed
    other = videos[3]
    never, all_real = augment.object_negatives(
        jax.random.key(0), v, other, HindsightConfig(p_stall=0.0)
    )
    np.testing.assert_array_equal(never.object_box, augment.object_augment(v, other).object_box)
    np.testing.assert_array_equal(all_real, v.mask)
    always, neg1 = augment.object_negatives(
        jax.random.key(0), v, other, HindsightConfig(p_stall=1.0)
    )
    assert not np.array_equal(np.asarray(always.object_box), np.asarray(never.object_box))
    assert 0 < int(np.sum(neg1)) < v.length
