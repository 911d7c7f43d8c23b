import numpy as np
import pytest
from scipy.signal import savgol_filter

from cia_jax.priors import kinematics as kin
from cia_jax.priors.extracted import load_extracted
from cia_jax.priors.format import PriorsError
from cia_jax.priors.synthetic import generate_arrays


def _extracted(tmp_path, **over):
    v = generate_arrays("grasp", 1, seed=3)[0]
    t = len(v["contact"])
    arrays = dict(
        global_orient=v["global_orient"],
        body_pose=v["body_pose"],
        transl=np.tile([0.1, 0.2, 2.0], (t, 1)),
        object_box=v["object_box"],
        contact=v["contact"],
        height=np.array(1.7),
        task=np.array("grasp"),
    )
    arrays.update(over)
    path = tmp_path / "x.npz"
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path, arrays


def test_derived_keys_follow_the_chain_and_smoothing(tmp_path):
    import jax.numpy as jnp

    path, a = _extracted(tmp_path)
    p, meta = load_extracted(path)
    assert meta["task"] == "grasp"
    off = kin.rest_offsets(1.7)
    raw = np.stack(
        [
            np.asarray(kin.retarget(jnp.asarray(g), jnp.asarray(b), off)[0])
            for g, b in zip(a["global_orient"], a["body_pose"], strict=True)
        ]
    )
    ref = savgol_filter(raw.astype(np.float64), 9, 2, axis=0, mode="interp")
    np.testing.assert_allclose(np.asarray(p.wrist_pos), ref, atol=1e-5)
    assert p.keypoints_2d.shape == (len(a["contact"]), 22, 2)


@pytest.mark.parametrize(
    "over,key,what",
    [
        ({"body_pose": None}, "body_pose", "missing"),
        ({"global_orient": np.zeros((5, 4), np.float32)}, "global_orient", "shape"),
        ({"transl": np.zeros((3, 3), np.float32)}, "transl", "length 3 differs"),
        ({"contact": None}, "contact", "missing"),
        ({"height": np.array(7.0)}, "height", "plausible"),
    ],
)
def test_bad_extracted_files(tmp_path, over, key, what):
    path, _ = _extracted(tmp_path, **over)
    with pytest.raises(PriorsError, match=f"key '{key}': .*{what}"):
        load_extracted(path)


def test_nan_in_pose_is_refused(tmp_path):
    v = generate_arrays("grasp", 1, seed=3)[0]
    bp = v["body_pose"].copy()
    bp[4, 2, 1] = np.nan
    path, _ = _extracted(tmp_path, body_pose=bp)
    with pytest.raises(PriorsError, match="key 'body_pose': non-finite"):
        load_extracted(path)
