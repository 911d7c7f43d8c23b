"""`cia_jax.kinematics.rotations` against scipy's `Rotation`, in JAX float32 and numpy float64."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cia_jax.kinematics import rotations as R


def _axis_angles(seed: int, n: int = 300) -> np.ndarray:
    """Random rotation vectors, with angles spread over [0, pi] and crowded near 0 and pi."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.0, np.pi, n)
    angle[:40] = 10.0 ** rng.uniform(-12, -2, 40)  # near 0
    angle[40:80] = np.pi - 10.0 ** rng.uniform(-9, -2, 40)  # near pi
    angle[80], angle[81] = 0.0, np.pi
    return axis * angle[:, None]


def _rot_dist(a, b):
    """Angle (radians) of `a b^T`, per matrix."""
    return np.linalg.norm(Rotation.from_matrix(a @ np.swapaxes(b, -1, -2)).as_rotvec(), axis=-1)


def test_axis_angle_to_matrix_matches_scipy():
    aa = _axis_angles(0)
    ref = Rotation.from_rotvec(aa).as_matrix()
    np.testing.assert_allclose(R.axis_angle_to_matrix(aa, np), ref, atol=1e-14)
    m32 = np.asarray(jax.jit(R.axis_angle_to_matrix)(jnp.asarray(aa, jnp.float32)))
    np.testing.assert_allclose(m32, ref, atol=2e-6)
    # smooth at exactly zero: a finite gradient
    g = jax.grad(lambda x: R.axis_angle_to_matrix(x).sum())(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(g)))


def test_matrix_to_axis_angle_matches_scipy_near_zero_and_pi():
    aa = _axis_angles(1)
    mats = Rotation.from_rotvec(aa).as_matrix()
    ref = Rotation.from_matrix(mats).as_rotvec()
    got = R.matrix_to_axis_angle(mats, np)
    # Away from pi the vector itself is unique; at pi, v and -v are the same rotation.
    away = np.linalg.norm(ref, axis=1) < np.pi - 1e-6
    np.testing.assert_allclose(got[away], ref[away], atol=1e-12)
    np.testing.assert_allclose(R.axis_angle_to_matrix(got, np), mats, atol=1e-12)
    assert np.all(np.linalg.norm(got, axis=1) <= np.pi + 1e-12)
    got32 = np.asarray(jax.jit(R.matrix_to_axis_angle)(jnp.asarray(mats, jnp.float32)))
    assert _rot_dist(Rotation.from_rotvec(got32).as_matrix(), mats).max() < 1e-5


def test_acos_log_agrees_away_from_pi_and_vanishes_at_pi():
    aa = _axis_angles(2)
    mats = Rotation.from_rotvec(aa).as_matrix().astype(np.float32)
    angle = np.linalg.norm(aa, axis=1)
    got = np.asarray(jax.jit(jax.vmap(R.matrix_to_axis_angle_acos))(jnp.asarray(mats)))
    away = angle < np.pi - 0.1
    np.testing.assert_allclose(got[away], aa[away], atol=2e-4)
    # its documented blind spot: at pi the antisymmetric part, and so the result, is ~0
    at_pi = R.matrix_to_axis_angle_acos(
        jnp.asarray(Rotation.from_rotvec([0, 0, np.pi]).as_matrix(), jnp.float32)
    )
    assert np.linalg.norm(np.asarray(at_pi)) < 1e-3


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_elementary_rotations_match_scipy(axis):
    fn = {"x": R.rot_x, "y": R.rot_y, "z": R.rot_z}[axis]
    for a in np.linspace(-7.0, 7.0, 29):
        ref = Rotation.from_euler(axis, a).as_matrix()
        np.testing.assert_allclose(fn(a, np), ref, atol=1e-15)
        np.testing.assert_allclose(np.asarray(fn(jnp.float32(a))), ref, atol=2e-6)


def test_euler_xyz_matches_scipy_fixed_axes():
    rng = np.random.default_rng(3)
    e = rng.uniform(-np.pi, np.pi, (200, 3)) * np.array([1.0, 0.49, 1.0])  # |ry| < 90 deg
    ref = Rotation.from_euler("xyz", e).as_matrix()  # lowercase: fixed axes, R = Rz Ry Rx
    got = np.stack([R.euler_xyz_to_matrix(v, np) for v in e])
    np.testing.assert_allclose(got, ref, atol=1e-14)
    np.testing.assert_allclose(np.stack([R.matrix_to_euler_xyz(m, np) for m in ref]), e, atol=1e-12)
    got32 = np.asarray(jax.vmap(R.euler_xyz_to_matrix)(jnp.asarray(e, jnp.float32)))
    np.testing.assert_allclose(got32, ref, atol=2e-6)


def test_axis_angle_to_6d_is_the_first_two_columns():
    aa = _axis_angles(4)
    ref = Rotation.from_rotvec(aa).as_matrix()[:, :, :2].reshape(-1, 6)
    np.testing.assert_allclose(
        np.asarray(R.axis_angle_to_6d(jnp.asarray(aa, jnp.float32))), ref, atol=2e-6
    )


def test_look_at_points_the_camera_z_row_at_the_target():
    rng = np.random.default_rng(5)
    for _ in range(50):
        eye, target = rng.normal(size=3), rng.normal(size=3)
        up = np.array([0.0, 0.0, 1.0])
        rows = R.look_at(eye, target, up, np)
        np.testing.assert_allclose(rows @ rows.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(rows) == pytest.approx(1.0)
        d = (target - eye) / np.linalg.norm(target - eye)
        np.testing.assert_allclose(rows[2], d, atol=1e-12)
        assert rows[1] @ up < 0.0 and abs(rows[0] @ up) < 1e-12  # y down, x level
        rows32 = R.look_at(*(jnp.asarray(v, jnp.float32) for v in (eye, target, up)))
        np.testing.assert_allclose(np.asarray(rows32), rows, atol=1e-5)


def test_unwrap_axis_angle_is_continuous_and_the_same_rotations():
    # a rotation about a fixed axis sweeping through pi: `matrix_to_axis_angle` flips sign there
    n = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    angles = np.linspace(2.8, 3.6, 40)
    mats = Rotation.from_rotvec(n * angles[:, None]).as_matrix()
    wrapped = np.asarray(R.matrix_to_axis_angle(jnp.asarray(mats, jnp.float32)))
    assert np.abs(np.diff(wrapped, axis=0)).max() > 1.0  # the flip
    out = np.asarray(R.unwrap_axis_angle(jnp.asarray(wrapped)))
    assert np.abs(np.diff(out, axis=0)).max() < 0.05
    assert _rot_dist(Rotation.from_rotvec(out).as_matrix(), mats).max() < 1e-5
