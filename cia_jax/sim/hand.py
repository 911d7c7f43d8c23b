"""Inspire-style five-finger hand from primitive geoms (capsules and one box), as MJCF text.

The hand frame is the RM65 flange frame: `z` is the approach axis (palm and fingers extend
along +z), the fingers curl toward `+x` (the palm normal), the thumb sits on the `+y` side.
Six actuated DoF as on the Inspire RH56 hand, in the SDK's order (docs/hardware.md): pinky, ring,
middle, index, thumb bend, thumb rotation. The distal joints follow the proximal ones through
joint equality constraints with the Inspire coupling ratios. The paper drives the hand with a
1-D open/close command `g` in [0, 1] (`hand_targets`), mapped through a closing synergy: the
thumb swings into opposition before it bends (see `SYNERGY_START`).

Lengths in metres, angles in radians, masses in kilograms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.tasks.motion import (  # the dimensions the tasks' scripted motions assume
    FINGER_BASE_Z,
    FINGERS,  # name, lateral offset y, proximal length, distal length, radius, coupling ratio
    PALM_HALF,  # box half-sizes (x normal, y width, z length)
)

PALM_CENTER_Z = 0.095  # palm box centre on the flange z axis; TCP (0.10) lies inside it
THUMB_BASE = (0.018, 0.026, 0.050)
THUMB_LENGTHS = (0.030, 0.025, 0.022)  # proximal, middle, distal
THUMB_RADIUS = 0.009
THUMB_MIDDLE_RATIO = 1.0
THUMB_DISTAL_RATIO = 1.13
# Actuated joints in Inspire SDK order and their open (g = 0) / closed (g = 1) targets.
ACTUATED = ("pinky_prox", "ring_prox", "middle_prox", "index_prox", "thumb_bend", "thumb_rot")
OPEN_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.2])
CLOSED_POSE = np.array([1.5, 1.5, 1.5, 1.5, 1.0, 1.6])
# Closing synergy of the 1-D command: actuator j moves from its open to its closed target while
# g runs over [SYNERGY_START[j], SYNERGY_END[j]]. The thumb swings into opposition first (over
# g in [0, 0.5], still unbent, so it passes above an object held against the palm) and bends
# last (g in [0.4, 1]); rotating and bending it together swept the bending thumb along the
# object and pushed long objects (capsules) out of the hand sideways.
SYNERGY_START = np.array([0.0, 0.0, 0.0, 0.0, 0.4, 0.0])
SYNERGY_END = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.5])
FINGER_KP = 1.5  # N m / rad
FINGER_ARMATURE = 0.002  # kg m^2, reflected rotor inertia of the linear actuators
FINGER_DAMPING = 0.05  # N m s / rad


def _capsule(name: str, length: float, radius: float, mass: float, axis: str = "z") -> str:
    end = {"z": f"0 0 {length}", "y": f"0 {length} 0"}[axis]
    return (
        f'<geom name="{name}" class="hand" type="capsule" fromto="0 0 0 {end}" '
        f'size="{radius}" mass="{mass}"/>'
    )


def _joint(name: str, axis: str, upper: float) -> str:
    return f'<joint name="{name}" class="finger" axis="{axis}" range="0 {upper}"/>'


def hand_body_xml() -> str:
    """MJCF `<body name="hand">` to nest in the flange body (`link6`), in the flange frame."""
    px, py, pz = PALM_HALF
    parts = [
        '<body name="hand" gravcomp="1">',
        '<geom name="hand_wrist" type="capsule" fromto="0 0 0 0 0 0.05" size="0.028" '
        'mass="0.15" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1"/>',
        f'<geom name="palm" class="hand" type="box" pos="0 0 {PALM_CENTER_Z}" '
        f'size="{px} {py} {pz}" mass="0.25"/>',
    ]
    for name, y, lp, ld, r, _ in FINGERS:
        parts += [
            f'<body name="{name}_prox" pos="0.004 {y} {FINGER_BASE_Z}" gravcomp="1">',
            _joint(f"{name}_prox", "0 1 0", 1.6),
            _capsule(f"{name}_prox", lp, r, 0.02),
            f'<body name="{name}_dist" pos="0 0 {lp}" gravcomp="1">',
            _joint(f"{name}_dist", "0 1 0", 1.9),
            _capsule(f"{name}_dist", ld, r * 0.95, 0.012),
            "</body></body>",
        ]
    l1, l2, l3 = THUMB_LENGTHS
    tx, ty, tz = THUMB_BASE
    # The thumb points along its local +y; rotation about -z swings it from lateral (+y) to
    # opposing (out of the palm, +x); bending about local x curls it toward the fingers (+z).
    parts += [
        f'<body name="thumb_base" pos="{tx} {ty} {tz}" gravcomp="1">',
        _joint("thumb_rot", "0 0 -1", 1.9),
        '<geom name="thumb_root" type="sphere" size="0.011" mass="0.02" contype="0" '
        'conaffinity="0" rgba="0.3 0.3 0.32 1"/>',
        '<body name="thumb_prox" gravcomp="1">',
        _joint("thumb_bend", "1 0 0", 1.0),
        _capsule("thumb_prox", l1, THUMB_RADIUS, 0.02, "y"),
        f'<body name="thumb_mid" pos="0 {l1} 0" gravcomp="1">',
        _joint("thumb_mid", "1 0 0", 1.0),
        _capsule("thumb_mid", l2, THUMB_RADIUS * 0.95, 0.012, "y"),
        f'<body name="thumb_dist" pos="0 {l2} 0" gravcomp="1">',
        _joint("thumb_dist", "1 0 0", 1.2),
        _capsule("thumb_dist", l3, THUMB_RADIUS * 0.9, 0.01, "y"),
        "</body></body></body></body>",
        "</body>",
    ]
    return "\n".join(parts)


def hand_default_xml() -> str:
    """MJCF `<default>` classes used by the hand body."""
    return (
        '<default class="hand"><geom contype="0" conaffinity="0" rgba="0.85 0.85 0.88 1"/>'
        "</default>"
        f'<default class="finger"><joint armature="{FINGER_ARMATURE}" '
        f'damping="{FINGER_DAMPING}" limited="true"/></default>'
    )


def hand_equality_xml() -> str:
    """Joint equality constraints coupling the distal joints to the proximal ones."""
    rows = [
        f'<joint joint1="{n}_dist" joint2="{n}_prox" polycoef="0 {ratio} 0 0 0"/>'
        for n, _, _, _, _, ratio in FINGERS
    ]
    rows.append(
        f'<joint joint1="thumb_mid" joint2="thumb_bend" polycoef="0 {THUMB_MIDDLE_RATIO} 0 0 0"/>'
    )
    rows.append(
        f'<joint joint1="thumb_dist" joint2="thumb_bend" polycoef="0 {THUMB_DISTAL_RATIO} 0 0 0"/>'
    )
    return "\n".join(rows)


def hand_actuator_xml() -> str:
    """Position actuators on the six actuated hand joints, in `ACTUATED` order."""
    rows = []
    for name in ACTUATED:
        hi = 1.9 if name == "thumb_rot" else (1.0 if name == "thumb_bend" else 1.6)
        rows.append(
            f'<position name="act_{name}" joint="{name}" kp="{FINGER_KP}" '
            f'ctrlrange="0 {hi}" ctrllimited="true"/>'
        )
    return "\n".join(rows)


def hand_geom_names() -> tuple[str, ...]:
    """Names of the hand geoms that take part in contacts (palm, phalanges)."""
    names = ["palm"]
    for n, *_ in FINGERS:
        names += [f"{n}_prox", f"{n}_dist"]
    return tuple(names + ["thumb_prox", "thumb_mid", "thumb_dist"])


def hand_targets(g: jax.Array) -> jax.Array:
    """Joint targets `[6]` (radians, `ACTUATED` order) for the 1-D command `g` in [0, 1].

    `OPEN_POSE` at g = 0, `CLOSED_POSE` at g = 1, each actuator linear over its synergy window
    (`SYNERGY_START`, `SYNERGY_END`) in between.
    """
    g = jnp.clip(jnp.asarray(g, jnp.float32), 0.0, 1.0)
    lo, hi = jnp.asarray(SYNERGY_START, jnp.float32), jnp.asarray(SYNERGY_END, jnp.float32)
    s = jnp.clip((g - lo) / (hi - lo), 0.0, 1.0)
    span = jnp.asarray(CLOSED_POSE - OPEN_POSE, jnp.float32)
    return jnp.asarray(OPEN_POSE, jnp.float32) + s * span
