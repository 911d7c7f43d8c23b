"""The six tasks and their scene layouts, shared by the human-demo generator and the sim scenes.

Every position is in the anchor frame (x forward, y left, z up, metres): the pelvis for a
human, the robot origin for the robot (see `cia_jax/kinematics/rm65.py`). Ranges are `(low, high)`
of uniform draws. The human demonstrations and the robot scenes draw from the same ranges,
so that the relative motion of wrist and anchor transfers (Sec. 3.1). Evaluation layouts are
fresh draws from the same ranges on seeds no demonstration uses
(`experiments.pipeline.NOVEL_SEED_OFFSET`).
"""

from __future__ import annotations

TASKS = ("grasp", "open_drawer", "close_drawer", "open_fridge", "close_fridge", "wipe")

# Per task: ranges for the contact target (where the hand closes on the object / handle /
# board), and task-specific sizes.
LAYOUT_RANGES = {
    "grasp": {
        "object_x": (0.30, 0.45),
        "object_y": (-0.35, -0.12),
        "table_z": (-0.14, -0.04),  # table top height
        "object_half": (0.022, 0.035),  # half-size of the object (cube/sphere/capsule)
        "lift": (0.10, 0.16),  # how high the demonstrator lifts it
    },
    "open_drawer": {
        "handle_x": (0.40, 0.47),
        "handle_y": (-0.32, -0.15),
        "handle_z": (-0.02, 0.10),
        "travel": (0.12, 0.16),  # drawer slide travel (two drawer sizes in sim)
    },
    "close_drawer": {
        "handle_x": (0.28, 0.33),  # handle of the opened drawer
        "handle_y": (-0.32, -0.15),
        "handle_z": (-0.02, 0.10),
        "travel": (0.12, 0.16),
    },
    "open_fridge": {
        "handle_x": (0.42, 0.50),
        "handle_y": (-0.20, -0.08),
        "handle_z": (0.05, 0.22),
        "door_width": (0.28, 0.36),  # hinge at handle_y - door_width (right side)
        "angle": (1.15, 1.40),  # radians the demonstrator opens the door
    },
    "close_fridge": {
        "handle_x": (0.42, 0.50),  # handle position when the door is closed
        "handle_y": (-0.20, -0.08),
        "handle_z": (0.05, 0.22),
        "door_width": (0.28, 0.36),
        "angle": (1.15, 1.40),  # initial opening angle, radians
    },
    "wipe": {
        "board_x": (0.32, 0.44),
        "board_y": (-0.30, -0.12),
        "table_z": (-0.12, -0.04),
        "stroke": (0.08, 0.12),  # half-length of the wiping stroke along y
    },
}


def check_task(name: str) -> str:
    """Returns `name` if it is a task, else raises a one-line ValueError listing the valid ones."""
    if name not in TASKS:
        raise ValueError(f"unknown task '{name}'; valid tasks: {', '.join(TASKS)}")
    return name


# Where every demonstration starts and the robot's trajectories begin: the hand in front of
# the right hip, palm down, fingers forward (anchor frame, metres).
HOME_RANGES = {"x": (0.16, 0.22), "y": (-0.30, -0.24), "z": (0.02, 0.08)}


# Tasks whose contact is made with an open hand: the trajectory's 7th channel (the human
# contact state, Sec. 3.4) is then not a closing command for the robot hand.
OPEN_HAND_TASKS = ("wipe",)


def robot_command(task: str, traj):
    """The trajectory the robot receives for `traj [..., steps, 7]`: the same, except that
    for open-hand tasks (wiping) the hand command is held open (0)."""
    if task in OPEN_HAND_TASKS:
        return traj.at[..., 6].set(0.0) if hasattr(traj, "at") else _np_open(traj)
    return traj


def _np_open(traj):
    out = traj.copy()
    out[..., 6] = 0.0
    return out
