"""The JAX chain against an independent float64 numpy / scipy implementation."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from cia_jax.priors import kinematics as kin


def _numpy_fk(global_orient, body_pose, offsets, transl):
    """Recursive float64 FK: R_j = R_parent R_local_j, p_j = p_parent + R_parent o_j."""
    local = Rotation.from_rotvec(np.concatenate([global_orient[None], body_pose])).as_matrix()
    pos, rot = np.zeros((22, 3)), np.zeros((22, 3, 3))
    pos[0], rot[0] = transl, local[0]
    for j in range(1, 22):
        p = kin.PARENTS[j]
        pos[j] = pos[p] + rot[p] @ offsets[j]
        rot[j] = rot[p] @ local[j]
    return pos, rot


def test_parents_are_smplx_body_tree():
    assert len(kin.JOINT_NAMES) == 22 and kin.PARENTS[0] == -1
    assert kin.JOINT_NAMES[kin.PARENTS[kin.R_WRIST]] == "right_elbow"
    assert kin.JOINT_NAMES[kin.PARENTS[kin.R_ELBOW]] == "right_shoulder"
    assert all(p < j for j, p in enumerate(kin.PARENTS) if j)


def test_forward_kinematics_matches_numpy():
    rng = np.random.default_rng(0)
    offsets = np.asarray(kin.rest_offsets(1.8, 1.05), np.float64)
    fk = jax.jit(kin.forward_kinematics)
    for _ in range(20):
        go, bp, tr = rng.normal(size=3), rng.normal(size=(21, 3)) * 0.6, rng.normal(size=3)
        ref_p, ref_r = _numpy_fk(go, bp, offsets, tr)
        p, r = fk(*(jnp.asarray(x, jnp.float32) for x in (go, bp, offsets, tr)))
        np.testing.assert_allclose(np.asarray(p), ref_p, atol=2e-5)
        np.testing.assert_allclose(np.asarray(r), ref_r, atol=2e-5)


def test_rest_offsets_follow_height():
    a, b = np.asarray(kin.rest_offsets(1.6)), np.asarray(kin.rest_offsets(1.8))
    np.testing.assert_allclose(b, a * 1.8 / 1.6, rtol=1e-6)
    arm = np.linalg.norm(a[kin.R_ELBOW]) + np.linalg.norm(a[kin.R_WRIST])
    np.testing.assert_allclose(arm, (0.186 + 0.146) * 1.6, rtol=1e-6)  # Winter's proportions


def test_retarget_invariant_to_global_orientation_and_camera():
    """Root-zeroed wrist = wrist in the pelvis frame, whatever the root rotation / camera."""
    rng = np.random.default_rng(1)
    offsets = np.asarray(kin.rest_offsets(1.7), np.float64)
    c = kin.SMPL_TO_ANCHOR
    retarget = jax.jit(kin.retarget)
    bp = rng.normal(size=(21, 3)) * 0.5
    first = None
    for _ in range(10):
        go = Rotation.random(
            random_state=rng.integers(1 << 30)
        ).as_rotvec()  # random root / viewpoint
        tr = rng.normal(size=3) * 2
        pos, rot = _numpy_fk(go, bp, offsets, tr)
        root = rot[0]
        ref_pos = c @ root.T @ (pos[21] - pos[0])
        ref_rot = c @ (root.T @ rot[21]) @ c.T @ kin.WRIST_TO_TOOL
        p, aa = retarget(
            jnp.asarray(go, jnp.float32),
            jnp.asarray(bp, jnp.float32),
            jnp.asarray(offsets, jnp.float32),
        )
        np.testing.assert_allclose(np.asarray(p), ref_pos, atol=2e-5)
        np.testing.assert_allclose(
            Rotation.from_rotvec(np.asarray(aa)).as_matrix(), ref_rot, atol=5e-5
        )
        first = np.asarray(p) if first is None else first
        np.testing.assert_allclose(np.asarray(p), first, atol=2e-5)


def test_projection_matches_pinhole():
    rng = np.random.default_rng(3)
    pts = rng.uniform([-1, -1, 1], [1, 1, 4], (50, 3))
    f, c = np.array([1.1, 1.0]), np.array([0.5, 0.48])
    ref = pts[:, :2] / pts[:, 2:] * f + c
    np.testing.assert_allclose(
        np.asarray(kin.project(jnp.asarray(pts, jnp.float32), f, c)), ref, rtol=1e-5
    )
