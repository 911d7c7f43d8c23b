"""Trajectories for the hardware tests: short, safe, starting at the default start pose."""

import jax.numpy as jnp
import numpy as np

from cia_jax.hardware import safety
from cia_jax.kinematics import rm65, rotations

STEPS = 8  # one trajectory length everywhere, so the IK compiles once per test session


def start_pose():
    """Anchor-frame tcp `(pos [3], rotation [3, 3])` at `safety.DEFAULT_START_Q`."""
    p, r = rm65.tcp_pose_in_origin(jnp.asarray(safety.DEFAULT_START_Q, jnp.float32))
    return np.asarray(p, float), np.asarray(r, float)


def safe_traj(steps=STEPS, dx=0.012, close_at=4):
    """Moves the tcp `dx` metres forward at the start orientation; the hand closes at `close_at`."""
    p, r = start_pose()
    traj = np.zeros((steps, 7))
    traj[:, :3] = p + np.linspace(0.0, dx, steps)[:, None] * np.array([1.0, 0.0, 0.0])
    traj[:, 3:6] = rotations.matrix_to_axis_angle(r, np)
    traj[close_at:, 6] = 1.0
    return traj


def spin_traj(step_deg, steps=STEPS):
    """Rotates the tcp about its own z axis (= joint 6 axis) by `step_deg` per frame."""
    p, r = start_pose()
    traj = np.zeros((steps, 7))
    traj[:, :3] = p
    for i in range(steps):
        a = np.deg2rad(step_deg) * i
        traj[i, 3:6] = rotations.matrix_to_axis_angle(
            r @ rotations.axis_angle_to_matrix(np.array([0.0, 0.0, a]), np), np
        )
    return traj
