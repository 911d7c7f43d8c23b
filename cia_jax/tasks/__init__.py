"""The tasks: one module per task family, and the registry `TASKS` everything else reads.

A task is a `Task` record (`base.py`) whose methods give its layout sampling and application,
MJCF parts, model ids, progress and success, camera box, workspace and scripted reference /
human-demo plan; `grasp.py`, `drawer.py` (open / close), `fridge.py` (open / close) and
`wipe.py` define the six paper tasks. `TASKS` maps a name to its task in registration order;
iterating it or `in` treats it as the names. `register(task)` adds one (a variant of a family
is `dataclasses.replace(TASKS["grasp"], name=..., ranges=...)`), `unregister(name)` removes it.

The human demonstrations and the robot scenes draw layouts from the same ranges, so that the
relative motion of wrist and anchor transfers (Sec. 3.1). Evaluation layouts are fresh draws
from the same ranges on a random stream no demonstration uses (`cia_jax.seeds`, "novel_layouts").
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

from cia_jax.tasks.base import N_MARKS, Layout, ObjectIds, SceneIds, Task
from cia_jax.tasks.drawer import CLOSE_DRAWER, OPEN_DRAWER
from cia_jax.tasks.fridge import CLOSE_FRIDGE, OPEN_FRIDGE
from cia_jax.tasks.grasp import GRASP
from cia_jax.tasks.wipe import WIPE

__all__ = [
    "HOME_RANGES",
    "LAYOUT_RANGES",
    "N_MARKS",
    "TASKS",
    "Layout",
    "ObjectIds",
    "SceneIds",
    "Task",
    "check_task",
    "get",
    "register",
    "robot_command",
    "unregister",
]


class Registry(Mapping):
    """Task name -> `Task`, in registration order (a read-only mapping; change it with
    `register` / `unregister`)."""

    def __init__(self) -> None:
        self._tasks: dict[str, Task] = {}

    def __getitem__(self, name: str) -> Task:
        return self._tasks[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._tasks)

    def __len__(self) -> int:
        return len(self._tasks)

    def __repr__(self) -> str:
        return f"Registry({', '.join(self._tasks)})"


TASKS = Registry()


def register(task: Task) -> Task:
    """Adds `task` to `TASKS` under `task.name`; refuses a name already registered."""
    if not isinstance(task, Task):
        raise TypeError(f"register: task must be a cia_jax.tasks.Task, got {type(task).__name__}")
    if not task.name or not isinstance(task.name, str):
        raise ValueError(f"register: task.name must be a non-empty string, got {task.name!r}")
    if task.name in TASKS._tasks:
        raise ValueError(f"register: task '{task.name}' is already registered")
    TASKS._tasks[task.name] = task
    return task


def unregister(name: str) -> Task:
    """Removes task `name` from `TASKS` and returns it."""
    return TASKS._tasks.pop(check_task(name))


def check_task(name: str) -> str:
    """Returns `name` if it is a task, else raises a one-line ValueError listing the valid ones."""
    if not isinstance(name, str) or name not in TASKS:
        raise ValueError(f"unknown task '{name}'; valid tasks: {', '.join(TASKS)}")
    return name


def get(name: str) -> Task:
    """`TASKS[name]`, with `check_task`'s one-line error for an unknown name."""
    return TASKS[check_task(name)]


class _RangesView(Mapping):
    """`LAYOUT_RANGES[name]` is `TASKS[name].ranges` (a live view of the registry)."""

    def __getitem__(self, name: str):
        return TASKS[name].ranges

    def __iter__(self) -> Iterator[str]:
        return iter(TASKS)

    def __len__(self) -> int:
        return len(TASKS)


LAYOUT_RANGES = _RangesView()

# Where every demonstration starts and the robot's trajectories begin: the hand in front of
# the right hip, palm down, fingers forward (anchor frame, metres).
HOME_RANGES = {"x": (0.16, 0.22), "y": (-0.30, -0.24), "z": (0.02, 0.08)}


def robot_command(task: str, traj):
    """The trajectory the robot receives for `traj [..., steps, 7]`: the same, except that
    for open-hand tasks (wiping, `Task.open_hand`) the hand command is held open (0)."""
    if get(task).open_hand:
        return traj.at[..., 6].set(0.0) if hasattr(traj, "at") else _np_open(traj)
    return traj


def _np_open(traj):
    out = traj.copy()
    out[..., 6] = 0.0
    return out


for _task in (GRASP, OPEN_DRAWER, CLOSE_DRAWER, OPEN_FRIDGE, CLOSE_FRIDGE, WIPE):
    register(_task)
del _task
