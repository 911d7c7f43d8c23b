"""Rollouts: MJX against MuJoCo C, robot priors, scripted references succeed, shifted ones fail.

MJX compiles slowly on the CPU (about 40-110 s per scene), so the default suite runs MJX
against MuJoCo C on one scene (open_drawer, 20 rows x 10 substeps = 200 physics steps) and the
other five scenes are `slow` (`pytest -m slow tests/sim/test_rollout.py -k mjx_matches -s`
prints the deviations); the scripted-reference checks run on the MuJoCo C twin (same model,
same float32 controller).
"""

import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.sim import camera, model, reference, rollout, scenes
from cia_jax.tasks import TASKS
from tests.sim import mjx_proc

STEPS, SUBSTEPS = mjx_proc.STEPS, mjx_proc.SUBSTEPS  # 20 rows x 10 substeps: 200 physics steps
# MJX vs MuJoCo C on the same model, layout and controls, rows 40-60 of the reference (the
# contact-rich part: closing on the object / handle / board and moving it), 200 physics steps.
# The controller is open loop in the commanded joints, so q_cmd is identical by construction
# (checked to 1e-5); what differs is float32 (MJX) against float64 (C) physics. Measured maxima
# over the 200 steps (seed 1000 layouts, CPU, MuJoCo / MJX 3.x in .venv):
#   scene         |tcp| m   |q| rad   |object| m  |progress|
#   open_drawer   1.5e-6    2.6e-6    2.1e-7      2.1e-7 m
#   close_drawer  4.7e-6    8.3e-6    1.8e-7      1.9e-7 m
#   open_fridge   4.6e-6    8.5e-6    -           2.6e-6 rad
#   close_fridge  1.8e-4    4.9e-4    -           1.2e-4 rad
#   grasp         1.1e-4    1.1e-4    5.0e-4      3.0e-4 m
#   wipe          2.1e-7    2.4e-7    0 (static)  0 (same marks erased)
# (`object` is the task body's position: the free object, the drawer; the door body sits on the
# hinge and the board is fixed, so for those the object state is the progress: hinge angle,
# erased fraction.) Divergence grows with contact: the arm and a hinge / slide only jitter, but
# a grasped object's hold is statically indeterminate, so rounding differences pick slightly
# different contact forces and its pose drifts; the tolerances are about 4x the measured maxima
# so that a real disagreement (a missing contact pair, a different solver setting) fails while
# rounding does not. (Before `scenes._refresh_bounds`, C culled hand contacts with resized
# spheres / capsules by their stale `geom_rbound` while MJX kept them: 2.8 cm of lift
# difference on this capsule layout, which an earlier 4 cm tolerance let pass.)
TOL_TCP = 1e-3  # m
TOL_Q = 2e-3  # rad
TOL_OBJ = {"grasp": 2e-3}  # m
TOL_OBJ_DEFAULT = 1e-4  # m
TOL_PROGRESS = {"grasp": 2e-3, "open_fridge": 1e-3, "close_fridge": 1e-3, "wipe": 1e-6}
TOL_PROGRESS_DEFAULT = 1e-4  # m of drawer travel
# Image coordinates (normalised) through the recording camera, about 2 m away with a focal
# length near 1: a tcp / object deviation of 1 mm moves them by about 5e-4. open_drawer passes
# at 1e-3 (default suite); the grasp bound follows its larger object drift (the five slow
# scenes were not rerun when the recording camera came in).
TOL_IMAGE = {"grasp": 3e-3}
TOL_IMAGE_DEFAULT = 1e-3
MAX_CONTACT_ROWS_DIFFERENT = 1  # the contact flag may flip one row earlier / later (measured 0)
# Closing a drawer or a door is a push: any part of the hand does it, so a shifted hand may
# still succeed; those two are not contact-critical.
CONTACT_CRITICAL = ("grasp", "open_drawer", "open_fridge", "wipe")
REF_STEPS = 100  # 4 s at 10 substeps


_layout_and_traj = mjx_proc.layout_and_traj


def _mjx_rollout(task, readme_task=False):
    """The MJX rollout of `_check_mjx_vs_c`, run by `tests.sim.mjx_proc` in a subprocess (its
    compile kept in the test subprocesses' persistent cache): a namespace with the fields of
    a `RolloutResult` the checks read, `cache_size` and `seconds`."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "mjx.npz"
        cmd = [sys.executable, "-m", "tests.sim.mjx_proc", str(out), task]
        r = subprocess.run(
            cmd + (["--readme-task"] if readme_task else []),
            capture_output=True,
            text=True,
            timeout=900,
            cwd=Path(__file__).resolve().parents[2],
        )
        assert r.returncode == 0, r.stderr[-3000:]
        with np.load(out) as z:
            a = {k: z[k] for k in z.files}
    priors = SimpleNamespace(
        **{k: a.pop(k) for k in ("wrist_pos", "wrist_rot", "keypoints_2d", "object_box", "contact")}
    )
    return SimpleNamespace(priors=priors, **a)


def _check_mjx_vs_c(task, like=None, readme_task=False):
    """MJX vs MuJoCo C on rows 40-60 of the 100-row reference (closing on the object / handle /
    board and moving it): 20 rows x 10 substeps = 200 physics steps; the tolerances of task
    `like` (default `task`: a variant takes those of the task it varies). The MJX side runs
    in a subprocess (`_mjx_rollout`; `readme_task`: the README's variant registered there)."""
    like = task if like is None else like
    lay, traj = mjx_proc.window(task, 0)
    t0 = time.time()
    r = _mjx_rollout(task, readme_task)
    t_mjx = time.time() - t0
    t0 = time.time()
    rc = rollout.rollout_c(task, lay, traj, SUBSTEPS)
    t_c = time.time() - t0
    dev = {
        "tcp": np.abs(np.asarray(r.priors.wrist_pos) - np.asarray(rc.priors.wrist_pos)).max(),
        "q": np.abs(np.asarray(r.q) - np.asarray(rc.q)).max(),
        "obj": np.abs(np.asarray(r.object_pos) - np.asarray(rc.object_pos)).max(),
        "progress": np.abs(np.asarray(r.progress) - np.asarray(rc.progress)).max(),
        "contact_rows": np.abs(np.asarray(r.priors.contact) - np.asarray(rc.priors.contact)).sum(),
        # the recording camera's image of the tcp and the object box (normalised units)
        "image": max(
            np.abs(np.asarray(r.priors.keypoints_2d) - np.asarray(rc.priors.keypoints_2d)).max(),
            np.abs(np.asarray(r.priors.object_box) - np.asarray(rc.priors.object_box)).max(),
        ),
    }
    print(
        f"\nMJX vs C {task}: max |tcp| {dev['tcp']:.2e} m, |q| {dev['q']:.2e} rad, "
        f"|object| {dev['obj']:.2e} m, |progress| {dev['progress']:.2e}, contact flag differs "
        f"in {dev['contact_rows']:.0f}/{STEPS} rows, |image| {dev['image']:.2e}; MJX {t_mjx:.1f} s "
        f"(process; rollout {float(r.seconds):.1f} s incl. compile or cache read), "
        f"C {t_c:.1f} s"
    )
    np.testing.assert_allclose(r.q_cmd, rc.q_cmd, atol=1e-5)  # the same controls
    assert dev["tcp"] < TOL_TCP, dev
    assert dev["q"] < TOL_Q, dev
    assert dev["obj"] < TOL_OBJ.get(like, TOL_OBJ_DEFAULT), dev
    assert dev["progress"] < TOL_PROGRESS.get(like, TOL_PROGRESS_DEFAULT), dev
    assert dev["contact_rows"] <= MAX_CONTACT_ROWS_DIFFERENT, dev
    assert dev["image"] < TOL_IMAGE.get(like, TOL_IMAGE_DEFAULT), dev
    return r, lay, traj


def test_mjx_matches_mujoco_c_and_priors_are_valid():
    r, lay, traj = _check_mjx_vs_c("open_drawer")
    p = r.priors
    assert p.wrist_pos.shape == (STEPS, 3) and p.keypoints_2d.shape == (STEPS, 1, 2)
    assert p.object_box.shape == (STEPS, 4) and p.contact.shape == (STEPS,)
    for x in (p.wrist_pos, p.wrist_rot, p.keypoints_2d, p.object_box, r.progress):
        assert np.all(np.isfinite(np.asarray(x)))
    assert np.all((np.asarray(p.keypoints_2d) >= 0) & (np.asarray(p.keypoints_2d) <= 1))
    box = np.asarray(p.object_box)
    assert np.all((box >= 0) & (box <= 1)) and np.all(box[:, 2:] >= box[:, :2])
    assert set(np.unique(np.asarray(p.contact))) <= {0.0, 1.0} and p.contact.max() == 1.0
    assert float(r.progress[-1]) > 0.02  # the drawer moved
    # the robot prior tracks the commanded trajectory
    assert np.abs(np.asarray(p.wrist_pos) - np.asarray(traj[:, :3])).max() < 0.02
    # a second call with new values (layout seed 1001) compiles nothing
    assert int(r.cache_size) == 1


@pytest.mark.slow
@pytest.mark.parametrize("task", [t for t in TASKS if t != "open_drawer"])
def test_mjx_matches_mujoco_c_every_scene(task):
    """The other five scenes (grasp, close_drawer, open_fridge, close_fridge, wipe), each 200
    physics steps in MJX and MuJoCo C; tolerances at the top of this module."""
    _check_mjx_vs_c(task)


@pytest.mark.slow
def test_batched_mjx_rollout_with_domain_randomisation():
    task, n = "grasp", 4
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    lays = jax.vmap(lambda k: scenes.sample_layout(task, k))(keys)
    trajs = jax.vmap(lambda lay_: reference.reference_trajectory(task, lay_, REF_STEPS))(lays)
    fn = rollout.make_batched_rollout(task, REF_STEPS, SUBSTEPS, domain_rand=True)
    r = fn(lays, trajs, keys)
    assert r.success.shape == (n,) and r.priors.wrist_pos.shape == (n, REF_STEPS, 3)
    assert np.all(np.isfinite(np.asarray(r.priors.wrist_pos)))


def _check_scripted_reference(task, seeds, shifted_fails):
    """In MuJoCo C, the scripted reference succeeds on the layouts of `seeds`, within the joint
    limits and with bounded tracking lag; with `shifted_fails`, shifted by the task's offset it
    fails."""
    for seed in seeds:
        lay, traj = _layout_and_traj(task, seed, REF_STEPS)
        r = rollout.rollout_c(task, lay, traj, SUBSTEPS)
        assert bool(r.success), (task, seed, np.asarray(r.progress)[-1])
        if shifted_fails:
            shift = TASKS[task].offset
            bad = rollout.rollout_c(task, lay, reference.shifted(traj, shift), SUBSTEPS)
            assert not bool(bad.success), (task, seed, np.asarray(bad.progress)[-1])
        # Joint lag under contact (pushing a door shut): 0.21 rad measured on close_fridge seed 0.
        assert float(r.track_err.max()) < 0.25
        lim = np.asarray(model.rm65.JOINT_LIMIT) + 0.01  # soft limits: 10 mrad slack measured
        assert np.all(np.asarray(r.joint_max) <= lim) and np.all(np.asarray(r.joint_min) >= -lim)


@pytest.mark.parametrize("task", TASKS)
def test_scripted_reference_succeeds_and_shifted_fails(task):
    """Fast version of the 100-draw check (`-m slow` runs 100): two draws per task."""
    _check_scripted_reference(task, (0, 1) if task != "grasp" else (0, 2), task in CONTACT_CRITICAL)


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_scripted_reference_success_rate_100_draws(task):
    ok = [
        bool(rollout.rollout_c(task, *_layout_and_traj(task, s, REF_STEPS), SUBSTEPS).success)
        for s in range(100)
    ]
    rate = float(np.mean(ok))
    print(f"{task}: reference success {rate:.2f} over 100 draws")
    assert rate >= 0.95, rate  # acceptance criterion; measured: see benchmarks/results


def test_contact_target_is_a_point_the_reference_closes_on():
    for task in TASKS:
        lay, traj = _layout_and_traj(task, 0, REF_STEPS)
        tgt = np.asarray(scenes.contact_target(task, lay))
        dmin = np.linalg.norm(np.asarray(traj[:, :3]) - tgt, axis=1).min()
        assert dmin < 0.25, (task, dmin)
    assert jnp.asarray(tgt).shape == (3,)


def test_batched_mujoco_c_simulator_stacks_rollout_c():
    """The CPU host's batched simulator (`make_batched_rollout_c`) is `rollout_c` per item,
    stacked as the MJX batch is; `auto` picks it on a machine without an accelerator."""
    task = "grasp"
    lay, traj = _layout_and_traj(task, 0, REF_STEPS)
    trajs = jnp.stack([traj, reference.shifted(traj, TASKS[task].offset)])
    lays = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), lay)
    sim = rollout.make_batched_rollout_c(task, REF_STEPS, SUBSTEPS)
    res = sim(lays, trajs)
    assert res.success.tolist() == [True, False]
    assert res.priors.wrist_pos.shape == (2, REF_STEPS, 3)
    one = rollout.rollout_c(task, lay, trajs[1], SUBSTEPS)
    np.testing.assert_array_equal(
        np.asarray(res.priors.wrist_pos[1]), np.asarray(one.priors.wrist_pos)
    )
    np.testing.assert_array_equal(np.asarray(res.progress[1]), np.asarray(one.progress))
    # the observer films through each scene's recording camera, or through the camera given
    cam = camera.recording_camera(lay)
    kp = camera.project(res.priors.wrist_pos[0], cam)
    np.testing.assert_allclose(
        np.asarray(res.priors.keypoints_2d[0, :, 0]), np.asarray(kp), atol=1e-6
    )
    heads = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), camera.head_camera())
    on_head = sim(lays, trajs, None, heads)
    np.testing.assert_array_equal(
        np.asarray(on_head.priors.wrist_pos), np.asarray(res.priors.wrist_pos)
    )
    kp_head = camera.project(on_head.priors.wrist_pos[0])
    np.testing.assert_allclose(
        np.asarray(on_head.priors.keypoints_2d[0, :, 0]), np.asarray(kp_head), atol=1e-6
    )
    assert (
        np.abs(np.asarray(on_head.priors.object_box) - np.asarray(res.priors.object_box)).max()
        > 0.05
    )
    with pytest.raises(ValueError, match=r"trajs must be \[B, 100, 7\]"):
        sim(lays, trajs[:, :50])
    assert rollout.default_rollouts() == ("mjx" if jax.default_backend() == "gpu" else "c")
    auto = rollout.make_batched_simulator(task, REF_STEPS, SUBSTEPS, "auto")
    assert auto.__qualname__.startswith("make_batched_rollout_c") or jax.default_backend() == "gpu"
    with pytest.raises(ValueError, match="rollouts must be"):
        rollout.make_batched_simulator(task, REF_STEPS, SUBSTEPS, "warp")


def test_scripted_executions_hold_and_shift_the_reference():
    lay, ref = _layout_and_traj("open_drawer", 0, 64)
    ex = reference.scripted_executions("open_drawer", lay, 64)
    assert set(ex) == set(reference.SCRIPTED) and all(v.shape == (64, 7) for v in ex.values())
    np.testing.assert_array_equal(ex["reference"], ref)
    assert np.ptp(np.asarray(ex["static"]), axis=0).max() == 0.0
    on = round(TASKS["open_drawer"].phase_times[0] * 63)
    np.testing.assert_array_equal(ex["reach_hold"][:on], ref[:on])
    assert np.ptp(np.asarray(ex["reach_hold"][on:]), axis=0).max() == 0.0
    np.testing.assert_allclose(
        ex["offset"][:, :3] - ref[:, :3],
        np.broadcast_to(TASKS["open_drawer"].offset, (64, 3)),
        atol=1e-6,
    )


@pytest.mark.parametrize("accelerator", [False, True])
def test_mjx_simulator_batches_segments_on_an_accelerator_only(monkeypatch, accelerator):
    """The host's MJX simulator: on the CPU each segment is its own call (rows bit for bit what
    that segment alone gives); on an accelerator all rows run in one call, padded to a power
    of two with copies of row 0 that never shrinks (one compile for a run's shapes), and the
    rows given come back. The MJX program is replaced by a row-wise stand-in that records its
    batch sizes."""
    seen = []

    def fake_batched_rollout(task, steps, substeps):
        def run(lays, trajs, q0s=None, cams=None):
            seen.append(int(trajs.shape[0]))
            return {"x": trajs.sum((1, 2)) + lays.target[:, 0], "q": q0s * 2.0}

        return run

    monkeypatch.setattr(rollout, "make_batched_rollout", fake_batched_rollout)
    monkeypatch.setattr(rollout, "default_rollouts", lambda: "mjx" if accelerator else "c")
    sim = rollout.make_batched_simulator("grasp", 4, 2, "mjx")
    keys = jax.random.split(jax.random.PRNGKey(0), 5)
    lays = jax.vmap(lambda k: scenes.sample_layout("grasp", k))(keys)
    trajs = jax.random.normal(jax.random.PRNGKey(1), (5, 4, 7))
    q0s = jax.random.normal(jax.random.PRNGKey(2), (5, 6))
    out = sim(lays, trajs, q0s, segments=[2, 3])
    assert seen == ([8] if accelerator else [2, 3])
    np.testing.assert_array_equal(
        np.asarray(out["x"]), np.asarray(trajs.sum((1, 2)) + lays.target[:, 0])
    )
    np.testing.assert_array_equal(np.asarray(out["q"]), np.asarray(q0s * 2.0))
    seen.clear()
    out1 = sim(*jax.tree.map(lambda x: x[:1], (lays, trajs, q0s)))
    assert seen == [8 if accelerator else 1] and out1["x"].shape == (1,)
    with pytest.raises(ValueError, match="segments"):
        sim(lays, trajs, q0s, segments=[2, 2])
