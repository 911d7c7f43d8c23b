import numpy as np

from cia_jax.priors.format import pad_batch, priors_from_arrays
from cia_jax.priors.resample import resample_batch, resample_rate, resampled_length


def _video(t: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    f = lambda *s: np.cumsum(rng.normal(size=(t, *s)) * 0.01, axis=0).astype(np.float32)
    return priors_from_arrays(
        {
            "wrist_pos": f(3),
            "wrist_rot": f(3),
            "keypoints_2d": np.clip(0.5 + f(2, 2), 0, 1),
            "contact": (np.arange(t) > t // 2).astype(np.float32),
            "object_box": np.clip(0.5 + np.concatenate([f(2) - 0.1, f(2) + 0.1], 1), 0, 1),
            "phase": (np.arange(t) * 4 // t).astype(np.int32),
        }
    )


def test_resample_matches_np_interp_channel_by_channel():
    """30 fps -> 12.5 Hz against numpy's interpolation at the output times (seconds)."""
    v = _video(62)
    out = resample_rate(v, 30.0, 12.5)
    n = resampled_length(62, 30.0, 12.5)
    assert n == 26 and out.length == n and bool(np.all(np.asarray(out.mask)))
    t_src, t_dst = np.arange(62) / 30.0, np.arange(n) / 12.5
    for name in ("wrist_pos", "wrist_rot", "keypoints_2d", "contact", "object_box"):
        src = np.asarray(getattr(v, name)).reshape(62, -1)
        ref = np.stack([np.interp(t_dst, t_src, src[:, c]) for c in range(src.shape[1])], 1)
        got = np.asarray(getattr(out, name)).reshape(n, -1)
        np.testing.assert_allclose(got, ref, atol=2e-6, err_msg=name)
    nearest = np.asarray(v.phase)[np.rint(t_dst * 30.0).astype(int)]
    np.testing.assert_array_equal(np.asarray(out.phase), nearest)


def test_same_rate_is_identity_and_upsampling_keeps_the_ends():
    v = _video(40, 1)
    same = resample_rate(v, 12.5, 12.5)
    np.testing.assert_allclose(np.asarray(same.wrist_pos), np.asarray(v.wrist_pos), atol=1e-7)
    assert resampled_length(40, 12.5, 30.0) == 94  # 3.12 s: the last frame at 3.10 s
    v = _video(26, 1)
    up = resample_rate(v, 12.5, 30.0)  # 26 rows at 12.5 Hz (2 s) -> 61 frames at 30 fps
    assert up.length == 61
    np.testing.assert_allclose(np.asarray(up.wrist_pos)[[0, -1]], np.asarray(v.wrist_pos)[[0, -1]])


def test_padding_stays_padding():
    """A padded batch resamples each real prefix only; later frames are masked padding."""
    a, b = _video(30, 2), _video(50, 3)
    out = resample_batch(pad_batch([a, b]), 30.0, 12.5)
    for i, v in enumerate((a, b)):
        alone = resample_rate(v, 30.0, 12.5)
        k = alone.length
        mask = np.asarray(out.mask[i])
        assert int(mask.sum()) == k and not mask[k:].any()
        np.testing.assert_allclose(np.asarray(out.wrist_pos[i, :k]), np.asarray(alone.wrist_pos))
        assert (np.asarray(out.phase[i, k:]) == -1).all()
