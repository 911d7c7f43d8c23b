"""Human kinematic chain (SMPL-X body, 22 joints), retargeting to the pelvis anchor, projection.

Pure JAX; the rotation helpers are `cia_jax.kinematics.rotations`. SMPL-X's canonical frame
has x to the body's left, y up, z forward; the anchor frame used everywhere else in cia-jax
has x forward, y left, z up (`SMPL_TO_ANCHOR`). Rest-pose
offsets are built from published anthropometric segment proportions (Winter, *Biomechanics and
Motor Control of Human Movement*, segment lengths as fractions of body height H), in the SMPL-X
T-pose: arms horizontal, palms down.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics.rotations import axis_angle_to_matrix, matrix_to_axis_angle

JOINT_NAMES = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)
PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
PELVIS, R_SHOULDER, R_ELBOW, R_WRIST = 0, 17, 19, 21
ARM_JOINTS = (13, 14, 16, 17, 18, 19, 20, 21)  # collars, shoulders, elbows, wrists

# Maps SMPL-X canonical coordinates (x left, y up, z forward) to the anchor frame.
SMPL_TO_ANCHOR = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# The tool frame of the hand, shared with the robot TCP (`cia_jax/sim/hand.py`): x is the palm
# normal, z points along the fingers, y = z cross x (the thumb side). In the T-pose the right
# hand's fingers point to the body's right and the palm faces down; this matrix holds the tool
# axes (columns) in the wrist joint's frame, in anchor coordinates. `wrist_rot` in the priors
# is the tool frame's rotation.
WRIST_TO_TOOL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])

# Offsets from the parent joint as fractions of body height, SMPL-X frame (x left, y up, z fwd).
# Vertical landmarks (Winter): hip joint 0.53 H, shoulder 0.818 H, chin/neck 0.87 H; segment
# lengths: upper arm 0.186 H, forearm 0.146 H, thigh 0.245 H, shank 0.246 H, foot height
# 0.039 H; shoulder (biacromial) width 0.259 H, hip-joint spacing ~0.10 H.
_OFFSETS_H = np.array(
    [
        [0.0, 0.0, 0.0],  # pelvis (root)
        [0.050, -0.030, 0.0],  # left_hip
        [-0.050, -0.030, 0.0],  # right_hip
        [0.0, 0.060, -0.005],  # spine1
        [0.0, -0.245, 0.0],  # left_knee
        [0.0, -0.245, 0.0],  # right_knee
        [0.0, 0.080, 0.005],  # spine2
        [0.0, -0.246, 0.0],  # left_ankle
        [0.0, -0.246, 0.0],  # right_ankle
        [0.0, 0.035, 0.0],  # spine3
        [0.0, -0.039, 0.070],  # left_foot
        [0.0, -0.039, 0.070],  # right_foot
        [0.0, 0.145, 0.0],  # neck
        [0.045, 0.070, 0.0],  # left_collar
        [-0.045, 0.070, 0.0],  # right_collar
        [0.0, 0.050, 0.010],  # head
        [0.085, 0.018, 0.0],  # left_shoulder
        [-0.085, 0.018, 0.0],  # right_shoulder
        [0.186, 0.0, 0.0],  # left_elbow
        [-0.186, 0.0, 0.0],  # right_elbow
        [0.146, 0.0, 0.0],  # left_wrist
        [-0.146, 0.0, 0.0],  # right_wrist
    ]
)


def rest_offsets(height: float | jax.Array = 1.7, arm_scale: float | jax.Array = 1.0) -> jax.Array:
    """`[22, 3]` rest-pose offsets (metres, SMPL-X frame) for a body of `height` metres.

    `arm_scale` scales the upper-arm and forearm segments (embodiment variation).
    """
    scale = jnp.ones((22, 1)).at[jnp.array([18, 19, 20, 21])].set(arm_scale)
    return jnp.asarray(_OFFSETS_H, jnp.float32) * height * scale


def forward_kinematics(
    global_orient: jax.Array,
    body_pose: jax.Array,
    offsets: jax.Array,
    transl: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Forward kinematics of the 22-joint SMPL-X body for one frame.

    Args:
      global_orient: `[3]` root (pelvis) rotation, axis-angle, camera/world frame.
      body_pose: `[21, 3]` local rotations of joints 1..21 relative to their parents.
      offsets: `[22, 3]` rest offsets from `rest_offsets` (metres, SMPL-X frame).
      transl: optional `[3]` root translation (metres).

    Returns:
      `(joint_pos [22, 3], joint_rot [22, 3, 3])`: global positions and rotations.
    """
    local = axis_angle_to_matrix(jnp.concatenate([global_orient[None], body_pose], axis=0))
    root = jnp.zeros(3, offsets.dtype) if transl is None else transl
    pos, rot = [root], [local[0]]
    for j in range(1, 22):
        p = PARENTS[j]
        pos.append(pos[p] + rot[p] @ offsets[j])
        rot.append(rot[p] @ local[j])
    return jnp.stack(pos), jnp.stack(rot)


def retarget(
    global_orient: jax.Array, body_pose: jax.Array, offsets: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Action priors of one frame (Sec. 3.1): right wrist relative to the pelvis anchor.

    The root rotation is set to zero (which removes the viewpoint), the chain is evaluated,
    and the right-wrist position and rotation relative to the pelvis are expressed in the
    anchor frame (x forward, y left, z up).

    Args:
      global_orient: `[3]` root rotation; ignored by construction (kept for a uniform API).
      body_pose: `[21, 3]` body pose, axis-angle.
      offsets: `[22, 3]` rest offsets.

    Returns:
      `(wrist_pos [3] metres, wrist_rot [3] axis-angle of the tool frame, `WRIST_TO_TOOL`)`
      in the anchor frame.
    """
    del global_orient  # root rotation zeroed, Sec. 3.1
    pos, rot = forward_kinematics(jnp.zeros(3, body_pose.dtype), body_pose, offsets)
    c = jnp.asarray(SMPL_TO_ANCHOR, body_pose.dtype)
    wrist_pos = c @ (pos[R_WRIST] - pos[PELVIS])
    tool = jnp.asarray(WRIST_TO_TOOL, body_pose.dtype)
    wrist_rot = matrix_to_axis_angle(c @ rot[R_WRIST] @ c.T @ tool)
    return wrist_pos, wrist_rot


def project(points_cam: jax.Array, focal: jax.Array, center: jax.Array) -> jax.Array:
    """Pinhole projection of camera-frame points (x right, y down, z forward, metres).

    Args:
      points_cam: `[..., 3]`.
      focal: `[2]` focal lengths in image-size units (normalised coordinates).
      center: `[2]` principal point, normalised.

    Returns:
      `[..., 2]` normalised image coordinates (0..1 inside the image).
    """
    z = jnp.maximum(points_cam[..., 2:3], 1e-3)
    return points_cam[..., :2] / z * focal + center


retarget_sequence = jax.jit(jax.vmap(retarget, in_axes=(0, 0, None)))
