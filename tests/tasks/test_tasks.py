"""The task registry: what every registered task provides, and a seventh task in a few lines.

The per-task physics checks live in `tests/sim` (layouts and their application in
`test_scenes.py`, the scripted references in MuJoCo C and MJX against C in `test_rollout.py`),
parameterised over `TASKS`; the checks here hold for any registered task without knowing it.
`test_a_seventh_task_...` runs the README's "Add a task" block as written (it registers a
variant of `open_drawer`), then the checks below, the scripted reference in MuJoCo C and the
MJX-vs-C comparison of `tests/sim/test_rollout.py` on it.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax import tasks
from cia_jax.hardware import safety
from cia_jax.sim import reference, scenes
from cia_jax.tasks import LAYOUT_RANGES, TASKS
from tests.sim.mjx_proc import readme_block
from tests.sim.test_rollout import _check_mjx_vs_c, _check_scripted_reference

PAPER_TASKS = ("grasp", "open_drawer", "close_drawer", "open_fridge", "close_fridge", "wipe")


def test_registry_maps_names_to_tasks_and_refuses_bad_registrations():
    assert tuple(TASKS) == PAPER_TASKS and len(TASKS) == 6 and "wipe" in TASKS
    assert ", ".join(TASKS) == ", ".join(PAPER_TASKS)  # callers that treat it as names
    assert {TASKS[t].family for t in TASKS} == {"grasp", "drawer", "fridge", "wipe"}
    assert all(TASKS[t].name == t and LAYOUT_RANGES[t] is TASKS[t].ranges for t in TASKS)
    assert [t for t in TASKS if TASKS[t].open_hand] == ["wipe"]
    with pytest.raises(ValueError, match=r"^register: task 'grasp' is already registered$"):
        tasks.register(dataclasses.replace(TASKS["grasp"]))
    with pytest.raises(TypeError, match="register: task must be a cia_jax.tasks.Task, got dict"):
        tasks.register({"name": "x"})
    with pytest.raises(ValueError, match="register: task.name must be a non-empty string"):
        tasks.register(dataclasses.replace(TASKS["grasp"], name=""))
    with pytest.raises(ValueError, match=r"^unknown task 'nope'; valid tasks: grasp, open_drawer"):
        tasks.check_task("nope")
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        scenes.sample_layout("nope", jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        tasks.unregister("nope")
    with pytest.raises(dataclasses.FrozenInstanceError):
        TASKS["grasp"].name = "x"

    @dataclasses.dataclass(frozen=True, eq=False)
    class Unfinished(tasks.Task):  # a family that forgot most of its methods
        def sample_layout(self, key):
            return TASKS["grasp"].sample_layout(key)

    with pytest.raises(TypeError, match="abstract method.*apply_layout"):
        Unfinished(name="u", ranges={}, label="U", phase_times=(0.2, 0.8), offset=(0, 0, 0.05))
    assert tuple(TASKS) == PAPER_TASKS  # nothing above changed the registry


def _check_task_is_complete(task: str):
    """What every registered task provides, checked without knowing the task."""
    t = TASKS[task]
    keys = jax.random.split(jax.random.PRNGKey(4), 32)
    lays = jax.vmap(t.sample_layout)(keys)
    # the same fields, shapes and dtypes as every other task's layouts (batches stack)
    other = scenes.sample_layout("wipe", keys[0])
    for a, b in zip(jax.tree_util.tree_leaves(lays), jax.tree_util.tree_leaves(other), strict=True):
        assert a.shape[1:] == b.shape and a.dtype == b.dtype
    # the safety checks' workspace box holds the workspace it contributes and every target
    ws = np.asarray(t.workspace())
    lo, hi = (np.asarray(b) for b in safety.default_workspace())
    assert np.all(ws[:, 0] <= ws[:, 1]) and np.all(lo <= ws[:, 0]) and np.all(ws[:, 1] <= hi)
    tgt = np.asarray(lays.target)
    assert np.all((tgt >= lo) & (tgt <= hi)), (task, lo, hi)
    # ids: a frozen record; the hand can touch every object geom through an explicit pair
    i, mj = scenes.ids(task), scenes.mj_model(task)
    with pytest.raises(dataclasses.FrozenInstanceError):
        i.tcp = 0
    pairs = {frozenset(p) for p in zip(mj.pair_geom1.tolist(), mj.pair_geom2.tolist(), strict=True)}
    for g in i.obj.geoms:
        assert all(frozenset((int(h), int(g))) in pairs for h in i.hand_geoms), (task, g)
    assert 0 <= i.obj.body < mj.nbody
    gid, ext = t.box_geom(i, jnp.asarray(mj.geom_size, jnp.float32), lays_at(lays, 0))
    assert 0 <= int(gid) < mj.ngeom and np.all(np.asarray(ext) > 0)
    # the scripted reference and the demonstrator's plan
    ref = jax.vmap(lambda lay: reference.reference_trajectory(task, lay, 50))(lays)
    assert ref.shape == (32, 50, 7) and np.all(np.isfinite(np.asarray(ref)))
    assert np.all((np.asarray(ref[..., 6]) >= 0) & (np.asarray(ref[..., 6]) <= 1))
    contact = np.asarray(jax.vmap(t.demo_contact)(ref))
    assert np.all(contact.max(axis=1) == 1.0) and np.all(contact[:, 0] == 0.0)
    obj = t.demo_object(lays_at(lays, 0))
    assert obj["corners"].shape == (8, 3) and obj["marks"].shape == (tasks.N_MARKS, 3)
    on, end = t.phase_times
    assert 0.0 < on < end < 1.0 and np.linalg.norm(t.offset) > 0.0


def lays_at(lays, b):
    return jax.tree_util.tree_map(lambda x: x[b], lays)


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_every_task_is_complete(task):
    _check_task_is_complete(task)


def test_a_seventh_task_is_a_few_lines_and_runs_in_mjx_and_c(capsys):
    """The README's variant: registered in a few lines, it samples, lays out and runs like the
    six; its scripted reference succeeds in MuJoCo C (shifted, it fails) and MJX agrees with C
    within the tolerances of the task it varies."""
    block = readme_block("Add a task")
    assert len(block.strip().splitlines()) <= 20
    try:
        exec(compile(block, "README.md", "exec"), {})
        assert capsys.readouterr().out.split() == ["True"]
        task = "open_low_drawer"
        assert tuple(TASKS) == (*PAPER_TASKS, task) and TASKS[task].family == "drawer"
        keys = jax.random.split(jax.random.PRNGKey(0), 64)
        z = np.asarray(jax.vmap(lambda k: scenes.sample_layout(task, k).target[2])(keys))
        assert np.all((z >= -0.08) & (z <= -0.04))  # below the paper drawers' lowest (-0.02)
        _check_task_is_complete(task)
        _check_scripted_reference(task, (0, 1), shifted_fails=True)
        _check_mjx_vs_c(task, like="open_drawer", readme_task=True)
    finally:
        if "open_low_drawer" in TASKS:
            tasks.unregister("open_low_drawer")
    assert tuple(TASKS) == PAPER_TASKS
