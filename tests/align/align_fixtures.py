"""Small Priors fixtures for the alignment tests (no synthetic-generator compile)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from cia_jax.priors import kinematics as kin
from cia_jax.priors.format import Priors

A_TRUE = np.array([[0.0, -1.2, 0.1], [0.2, 0.0, -1.1]])  # weak-perspective map of the fixture


def make_video(
    rng: np.random.Generator, length: int, body: bool = True, keypoints: int = 3
) -> Priors:
    """A video whose wrist priors come from a smoothly moving SMPL-X arm (kinematics.retarget),
    whose 2D wrist is an exact affine image of the wrist position, with 4 ordered phases."""
    t = np.linspace(0, 1, length)[:, None, None]
    pose = np.zeros((length, 21, 3))
    s = t[:, 0]
    for row in (13, 16, 18, 20):  # right collar, shoulder, elbow, wrist (joint - 1)
        pose[:, row] = (
            rng.normal(size=3) * 0.3
            + rng.normal(size=3) * 0.5 * s
            + rng.normal(size=3) * 0.3 * np.sin(2 * np.pi * s)
        )
    pose += rng.normal(size=pose.shape) * 0.01
    pose = jnp.asarray(pose, jnp.float32)
    go = jnp.zeros((length, 3), jnp.float32)
    # Retargeted at a padded length (multiples of 64 frames) and cropped: one compile of the
    # jitted `retarget_sequence` serves every length (eagerly, each length compiled its ops
    # again: 25 s for six videos in a fresh process).
    pad = -(-length // 64) * 64
    padded = np.zeros((pad, 21, 3), np.float32)
    padded[:length] = pose
    pos, rot = kin.retarget_sequence(jnp.zeros((pad, 3)), jnp.asarray(padded), kin.rest_offsets())
    pos, rot = pos[:length], rot[:length]
    kp = np.clip(rng.uniform(0.3, 0.7, size=(length, keypoints, 2)), 0, 1)
    kp[:, 0] = 0.5 + np.asarray(pos) @ A_TRUE.T * 0.5
    box0 = np.array([0.4, 0.4, 0.5, 0.5]) + rng.uniform(-0.1, 0.1)
    box = box0[None] + np.linspace(0, 0.1, length)[:, None] * np.array([1, 1, 1, 1])
    phase = np.minimum((t[:, 0, 0] * 4).astype(np.int32), 3)
    contact = ((phase == 1) | (phase == 2)).astype(np.float32)
    return Priors(
        wrist_pos=pos,
        wrist_rot=rot,
        keypoints_2d=jnp.asarray(kp, jnp.float32),
        contact=jnp.asarray(contact),
        object_box=jnp.asarray(box, jnp.float32),
        mask=jnp.ones(length, bool),
        body_pose=pose if body else None,
        global_orient=go if body else None,
        phase=jnp.asarray(phase),
    )
