import numpy as np
import pytest

from cia_jax.priors.format import (
    PriorsError,
    load_folder,
    load_priors,
    pad_batch,
    save_priors,
    validate_arrays,
)


def _arrays(t=20, k=3, seed=0):
    rng = np.random.default_rng(seed)
    box = np.sort(rng.uniform(0.1, 0.9, (t, 2, 2)), axis=1).transpose(0, 2, 1).reshape(t, 4)
    box = box[:, [0, 1, 2, 3]]
    x1y1 = rng.uniform(0.1, 0.4, (t, 2))
    box = np.concatenate([x1y1, x1y1 + 0.2], axis=1)
    return {
        "wrist_pos": rng.normal(size=(t, 3)).astype(np.float32),
        "wrist_rot": rng.normal(size=(t, 3)).astype(np.float32),
        "keypoints_2d": rng.uniform(0, 1, (t, k, 2)).astype(np.float32),
        "contact": rng.uniform(0, 1, t).astype(np.float32),
        "object_box": box.astype(np.float32),
        "body_pose": rng.normal(size=(t, 21, 3)).astype(np.float32) * 0.1,
        "global_orient": rng.normal(size=(t, 3)).astype(np.float32),
        "phase": rng.integers(0, 4, t).astype(np.int32),
    }


def test_roundtrip(tmp_path):
    a = _arrays()
    path = save_priors(tmp_path / "v.npz", a, task="grasp", source="test", fps=30.0)
    p, meta = load_priors(path)
    np.testing.assert_array_equal(np.asarray(p.wrist_pos), a["wrist_pos"])
    np.testing.assert_array_equal(np.asarray(p.phase), a["phase"])
    assert meta == {"task": "grasp", "source": "test", "fps": 30.0}
    assert not list(tmp_path.glob("*.tmp"))


def _corrupt(name):
    a = _arrays()
    if name == "missing":
        del a["contact"]
    elif name == "shape":
        a["wrist_pos"] = a["wrist_pos"][:, :2]
    elif name == "dtype":
        a["contact"] = (a["contact"] > 0.5).astype(np.int64)
    elif name == "nan":
        a["wrist_rot"][5, 1] = np.nan
    elif name == "inf":
        a["keypoints_2d"][3, 0, 0] = np.inf
    elif name == "length":
        a["object_box"] = a["object_box"][:-1]
    elif name == "box_range":
        a["object_box"][2, 2] = 1.3
    elif name == "box_order":
        a["object_box"][4] = [0.6, 0.2, 0.5, 0.4]
    elif name == "contact_range":
        a["contact"][0] = -0.2
    elif name == "empty":
        a = {k: v[:0] for k, v in a.items()}
    return a


CASES = {
    "missing": ("contact", "missing"),
    "shape": ("wrist_pos", "shape [20, 2], expected [T,3]"),
    "dtype": ("contact", "expected a float dtype"),
    "nan": ("wrist_rot", "non-finite value (NaN or inf) at frame 5"),
    "inf": ("keypoints_2d", "non-finite value (NaN or inf) at frame 3"),
    "length": ("object_box", "length 19 differs from wrist_pos length 20"),
    "box_range": ("object_box", "values outside [0,1]"),
    "box_order": ("object_box", "x2 < x1 or y2 < y1 at frame 4"),
    "contact_range": ("contact", "values outside [0,1]"),
    "empty": ("wrist_pos", "empty sequence"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_corruption_is_refused_with_file_and_key(tmp_path, name):
    key, what = CASES[name]
    path = tmp_path / f"{name}.npz"
    np.savez(path, **_corrupt(name))  # written raw, bypassing save_priors' validation
    with pytest.raises(PriorsError) as e:
        load_priors(path)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: key '{key}': "), msg
    assert what in msg, msg


def test_save_refuses_bad_arrays_and_writes_nothing(tmp_path):
    with pytest.raises(PriorsError, match="key 'wrist_rot'"):
        save_priors(tmp_path / "bad.npz", _corrupt("nan"))
    assert list(tmp_path.iterdir()) == []


def test_unreadable_and_truncated(tmp_path):
    good = save_priors(tmp_path / "good.npz", _arrays())
    data = good.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.npz").write_bytes(b"not a zip file at all")
    for name in ("trunc.npz", "junk.npz"):
        with pytest.raises(PriorsError, match="unreadable or truncated npz") as e:
            load_priors(tmp_path / name)
        assert str(e.value).startswith(str(tmp_path / name))
    with pytest.raises(PriorsError, match="file not found"):
        load_priors(tmp_path / "absent.npz")


def test_load_folder_validates_every_file(tmp_path):
    save_priors(tmp_path / "a.npz", _arrays(seed=1))
    np.savez(tmp_path / "b.npz", **_corrupt("box_order"))
    with pytest.raises(PriorsError, match="b.npz: key 'object_box'"):
        load_folder(tmp_path)
    with pytest.raises(PriorsError, match="not a directory"):
        load_folder(tmp_path / "a.npz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(PriorsError, match="no .npz priors files"):
        load_folder(tmp_path / "empty")


def test_pad_batch_masks_and_refuses_mixed_optional_keys(tmp_path):
    from cia_jax.priors.format import priors_from_arrays

    a = priors_from_arrays(_arrays(t=12, seed=1))
    b = priors_from_arrays(_arrays(t=20, seed=2))
    batch = pad_batch([a, b])
    assert batch.wrist_pos.shape == (2, 20, 3)
    np.testing.assert_array_equal(np.asarray(batch.mask).sum(1), [12, 20])
    np.testing.assert_array_equal(np.asarray(batch.phase[0, 12:]), -1)
    np.testing.assert_array_equal(np.asarray(batch.wrist_pos[0, :12]), np.asarray(a.wrist_pos))
    c = priors_from_arrays({k: v for k, v in _arrays(t=10).items() if k != "body_pose"})
    with pytest.raises(PriorsError, match="key 'body_pose': present in some videos but not all"):
        pad_batch([a, c])


def test_validate_returns_length():
    assert validate_arrays(_arrays(t=7)) == 7
