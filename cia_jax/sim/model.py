"""MJCF of the RM65-B arm with the Inspire-style hand, generated from the DH constants in `rm65`.

The world frame of every generated model is the anchor (robot origin) frame: x forward, y left,
z up, metres. `base_link` is mounted at `rm65.BASE_POS_IN_ORIGIN` with `rm65.BASE_ROT_IN_ORIGIN`
(horizontally on the chassis side). Body i (`link1`..`link6`) is DH frame i, so joint i rotates
about the body's z axis and the `flange` site is the origin of `link6`. Link masses are Realman's
URDF values; inertias follow from the capsule geoms that carry them. Joint position limits are
the vendor's; joint speed limits are enforced by the Cartesian controller (`control.py`).

Physics options follow the MJX guidance: Newton solver with few iterations and line-search
iterations, Euler integration with `eulerdamp` disabled, and contacts only through explicit
`<pair>` elements (every geom has contype = conaffinity = 0).
"""

from __future__ import annotations

import mujoco
import numpy as np

from cia_jax.kinematics import rm65, rotations
from cia_jax.sim import hand

LINK_MASS = (1.862, 1.51, 1.653, 0.726, 0.671, 0.647, 0.104)  # base_link, link1..link6 (kg)
ARM_KP = (600.0, 600.0, 500.0, 200.0, 200.0, 100.0)  # N m / rad
ARM_ARMATURE = (0.1, 0.1, 0.08, 0.04, 0.04, 0.02)  # kg m^2 reflected rotor inertia
ARM_DAMPING = (30.0, 30.0, 25.0, 8.0, 8.0, 4.0)  # N m s / rad
LINK_RADIUS = (0.05, 0.045, 0.04, 0.035, 0.035, 0.03, 0.03)
TIMESTEP = 0.004  # s
SOLVER_ITERATIONS = 4
LS_ITERATIONS = 8
HOME_Q = np.array(
    [1.591, 0.882, 1.75, -1.553, -1.561, -1.061]
)  # radians; tcp (0.25, -0.22, 0.05), palm down


def _mat_to_quat(r: np.ndarray) -> str:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(r, np.float64).reshape(9))
    return " ".join(f"{v:.12g}" for v in q)


def _fmt(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in v)


def dh_body_frames() -> list[tuple[np.ndarray, np.ndarray]]:
    """Per joint i = 1..6 the body frame relative to its parent at q = 0: `(pos [3], rot [3,3])`.

    Modified DH: `RotX(alpha) TransX(a) RotZ(q + offset) TransZ(d)`; RotZ(q) and TransZ(d)
    commute, so the fixed part is `RotX(alpha) TransX(a) RotZ(offset) TransZ(d)` and the joint
    is a hinge about the body z axis.
    """
    frames = []
    for i in range(6):
        rx = rotations.rot_x(rm65.DH_ALPHA[i], np)
        rot = rx @ rotations.rot_z(rm65.DH_OFFSET[i], np)
        pos = rx @ np.array([rm65.DH_A[i], 0.0, 0.0]) + rot @ np.array([0.0, 0.0, rm65.DH_D[i]])
        frames.append((pos, rot))
    return frames


def _link_geom(i: int, frames) -> str:
    """Capsule of link i (0 = base) from its origin toward the next joint, carrying its mass."""
    if i == 0:
        a, b = np.zeros(3), np.array([0.0, 0.0, 0.12])
    elif i < 6:
        a, b = np.zeros(3), frames[i][0]
        if np.linalg.norm(b) < 1e-3:
            a, b = np.array([0.0, 0.0, -0.04]), np.array([0.0, 0.0, 0.04])
    else:
        a, b = np.array([0.0, 0.0, -0.03]), np.zeros(3)
    if i in (1, 4):  # the d offsets (0.2405, 0.210) sit before the joint: draw them too
        a = np.array([0.0, 0.0, -rm65.DH_D[i - 1] + LINK_RADIUS[i]])
    name = "base_link" if i == 0 else f"link{i}"
    return (
        f'<geom name="{name}_geom" type="capsule" fromto="{_fmt(a)} {_fmt(b)}" '
        f'size="{LINK_RADIUS[i]}" mass="{LINK_MASS[i]}" contype="0" conaffinity="0" '
        f'rgba="0.92 0.92 0.94 1"/>'
    )


def arm_body_xml() -> str:
    """MJCF of `base_link` with the six links and the hand, placed in the anchor frame."""
    frames = dh_body_frames()
    lim = rm65.JOINT_LIMIT
    parts = [
        f'<body name="base_link" pos="{_fmt(rm65.BASE_POS_IN_ORIGIN)}" '
        f'quat="{_mat_to_quat(rm65.BASE_ROT_IN_ORIGIN)}">',
        _link_geom(0, frames),
    ]
    for i, (pos, rot) in enumerate(frames):
        parts += [
            f'<body name="link{i + 1}" pos="{_fmt(pos)}" quat="{_mat_to_quat(rot)}" gravcomp="1">',
            f'<joint name="joint{i + 1}" axis="0 0 1" range="{-lim[i]:.12g} {lim[i]:.12g}" '
            f'armature="{ARM_ARMATURE[i]}" damping="{ARM_DAMPING[i]}" limited="true"/>',
            _link_geom(i + 1, frames),
        ]
    parts += [
        '<site name="flange" pos="0 0 0" size="0.006" rgba="1 0 0 1"/>',
        f'<site name="tcp" pos="{_fmt(rm65.TCP_IN_FLANGE)}" size="0.006" rgba="0 1 0 1"/>',
        hand.hand_body_xml(),
    ]
    parts += ["</body>"] * 6 + ["</body>"]
    return "\n".join(parts)


def arm_actuator_xml() -> str:
    """Position actuators on joint1..joint6 (ctrl = joint target, radians)."""
    lim = rm65.JOINT_LIMIT
    return "\n".join(
        f'<position name="act_joint{i + 1}" joint="joint{i + 1}" kp="{ARM_KP[i]}" '
        f'ctrlrange="{-lim[i]:.12g} {lim[i]:.12g}" ctrllimited="true"/>'
        for i in range(6)
    )


def mjcf(
    worldbody: str = "",
    contact: str = "",
    extra_equality: str = "",
    extra_default: str = "",
    name: str = "rm65_inspire",
) -> str:
    """Full MJCF: arm + hand + chassis + camera, with task bodies and contact pairs spliced in.

    Args:
      worldbody: extra `<worldbody>` children (task bodies), anchor frame.
      contact: `<pair>` elements (the only contacts in the model).
      extra_equality: extra `<equality>` children.
      extra_default: extra `<default>` children.
      name: model name.

    Returns:
      MJCF text; compile with `mujoco.MjModel.from_xml_string`.
    """
    from cia_jax.sim import camera  # local: camera imports nothing from here

    return f"""<mujoco model="{name}">
<compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>
<option timestep="{TIMESTEP}" integrator="Euler" solver="Newton"
  iterations="{SOLVER_ITERATIONS}" ls_iterations="{LS_ITERATIONS}" cone="pyramidal">
  <flag eulerdamp="disable"/>
</option>
<visual><global offwidth="640" offheight="480"/><quality shadowsize="2048"/></visual>
<default>
  <geom contype="0" conaffinity="0"/>
  {hand.hand_default_xml()}
  {extra_default}
</default>
<asset>
  <texture name="grid" type="2d" builtin="checker" width="256" height="256"
    rgb1="0.55 0.55 0.58" rgb2="0.5 0.5 0.53"/>
  <material name="floor" texture="grid" texrepeat="8 8"/>
</asset>
<worldbody>
  <light pos="0.3 0 1.5" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
  <light pos="-0.5 0.5 1.0" dir="0.5 -0.5 -1" diffuse="0.3 0.3 0.3"/>
  <geom name="floor" type="plane" pos="0 0 -0.9" size="3 3 0.1" material="floor"/>
  <geom name="chassis" type="box" pos="-0.05 0 -0.3" size="0.22 0.2 0.6"
    rgba="0.25 0.27 0.3 1"/>
  <camera name="scene_cam" pos="{_fmt(camera.CAMERA_POS)}"
    xyaxes="{_fmt(camera.CAMERA_ROT[:, 0])} {_fmt(camera.CAMERA_ROT[:, 1])}"
    fovy="{camera.FOVY_DEG}"/>
  {arm_body_xml()}
  {worldbody}
</worldbody>
<contact>
  {contact}
</contact>
<equality>
  {hand.hand_equality_xml()}
  {extra_equality}
</equality>
<actuator>
  {arm_actuator_xml()}
  {hand.hand_actuator_xml()}
</actuator>
</mujoco>
"""


def arm_model() -> mujoco.MjModel:
    """The arm + hand alone (no task bodies), for kinematics checks and the asset file."""
    return mujoco.MjModel.from_xml_string(mjcf())


ASSET = "assets/rm65_inspire.xml"


def write_asset(path: str | None = None) -> str:
    """Writes the arm + hand MJCF (no task bodies) to `cia_jax/sim/assets/`; returns the path.

    The file is generated; `mjcf()` stays the one home of the DH constants (a test checks the
    file is current).
    """
    import os

    path = path or os.path.join(os.path.dirname(__file__), ASSET)
    with open(path, "w") as f:
        f.write(mjcf())
    return path


if __name__ == "__main__":
    print(write_asset())
