"""The closed-form IK branches of the RM65 against its forward kinematics.

`rm65.tcp_pose_in_origin` is the chain checked against the vendor's DH table
(`tests/kinematics/test_rm65.py`); every branch must reproduce the pose it was solved for, and
the joints a pose was made from must be one of the eight (joint angles compared on the circle).
"""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from cia_jax.kinematics import branches, rm65

_solve = jax.jit(jax.vmap(branches.ik_branches))
_fk = jax.jit(jax.vmap(jax.vmap(rm65.tcp_pose_in_origin)))


def _random_joints(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-0.95, 0.95, (n, 6)) * rm65.JOINT_LIMIT
    q[:, 5] = rng.uniform(-np.pi, np.pi, n)  # joint 6's 360-degree twins are one pose
    q[:, 4] = np.sign(q[:, 4]) * np.maximum(np.abs(q[:, 4]), 0.05)  # off the wrist singularity
    return q.astype(np.float32)


def test_every_branch_reaches_the_pose_and_one_is_the_source():
    q = _random_joints(256, 0)
    pos, rot = jax.vmap(rm65.tcp_pose_in_origin)(jnp.asarray(q))
    sols = np.asarray(_solve(pos, rot))
    assert sols.shape == (256, branches.N_BRANCHES, 6)
    p_b, r_b = (np.asarray(x, np.float64) for x in _fk(jnp.asarray(sols)))
    pos, rot = np.asarray(pos, np.float64), np.asarray(rot, np.float64)
    assert np.abs(p_b - pos[:, None]).max() < 2e-5
    # rotation error of each branch, measured with scipy
    rel = np.einsum("bij,bkjl->bkil", rot, np.swapaxes(r_b, -1, -2))
    ang = Rotation.from_matrix(rel.reshape(-1, 3, 3)).magnitude()
    assert ang.max() < 2e-3, ang.max()
    d = np.abs((sols - q[:, None] + np.pi) % (2 * np.pi) - np.pi).max(-1)
    assert d.min(1).max() < 2e-3, d.min(1).max()


def test_the_eight_branches_are_distinct_and_in_a_fixed_order():
    q = _random_joints(64, 1)
    sols = np.asarray(_solve(*jax.vmap(rm65.tcp_pose_in_origin)(jnp.asarray(q))))
    # shoulder front (first four) and back (last four) differ by pi in joint 1
    dq1 = (sols[:, 4:, 0] - sols[:, :4, 0] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(np.abs(dq1), np.pi, atol=1e-4)
    assert np.all(sols[:, [0, 1, 4, 5], 2] >= 0) and np.all(sols[:, [2, 3, 6, 7], 2] <= 0)
    assert np.all(sols[:, 0::2, 4] >= 0) and np.all(sols[:, 1::2, 4] <= 0)


def test_a_pose_out_of_reach_gives_the_stretched_arm():
    pos = jnp.asarray([2.0, 0.0, 0.6], jnp.float32)  # 2 m away, the arm reaches ~0.8 m
    sols = np.asarray(branches.ik_branches(pos, jnp.eye(3)))
    assert np.all(np.isfinite(sols))
    np.testing.assert_allclose(sols[:, 2], 0.0, atol=1e-3)  # elbow straight
