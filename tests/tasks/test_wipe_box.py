"""Wiping's object box: the box of the marks not yet wiped, the same rule for the robot's
cameras and in the human videos."""

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax import seeds
from cia_jax.priors import synthetic
from cia_jax.priors.camera import project_points
from cia_jax.sim import camera, reference, rollout, scenes
from cia_jax.tasks import N_MARKS, robot_command
from cia_jax.tasks.wipe import MARK_RADIUS, marks_3d, remaining_marks_points


def test_points_bound_the_remaining_marks_and_collapse_when_all_are_wiped():
    rng = np.random.default_rng(0)
    marks = rng.uniform(-0.2, 0.2, (N_MARKS, 3)).astype(np.float32)
    for remaining in (np.ones(N_MARKS, bool), np.arange(N_MARKS) % 3 == 1, np.eye(N_MARKS)[5] > 0):
        pts = np.asarray(remaining_marks_points(jnp.asarray(marks), jnp.asarray(remaining)))
        kept = marks[remaining]
        lo = kept.min(0) - [MARK_RADIUS, MARK_RADIUS, 0]
        hi = kept.max(0) + [MARK_RADIUS, MARK_RADIUS, 0]
        np.testing.assert_allclose(pts.min(0), lo, atol=1e-7)
        np.testing.assert_allclose(pts.max(0), hi, atol=1e-7)
    pts = np.asarray(remaining_marks_points(jnp.asarray(marks), jnp.zeros(N_MARKS, bool)))
    np.testing.assert_allclose(pts, np.broadcast_to(marks.mean(0), pts.shape), atol=1e-7)


def test_robot_box_follows_the_erased_marks():
    """In MuJoCo C the reference's box starts as the box of all marks through the recording
    camera and ends as the zero-size box at their centroid; a static hand keeps the first."""
    lay = scenes.sample_layout("wipe", seeds.stream_key(0, "novel_layouts", 0))
    ex = reference.scripted_executions("wipe", lay, 64)
    names = ("reference", "static")
    lays = jax.tree_util.tree_map(lambda *x: jnp.stack(x), lay, lay)
    trajs = np.stack([np.asarray(robot_command("wipe", ex[n]), np.float32) for n in names])
    res = rollout.rollout_c_batch("wipe", lays, trajs, 20)
    assert [bool(s) for s in res.success] == [True, False]
    cam = camera.recording_camera(lay)
    full = np.asarray(
        camera.box_of(remaining_marks_points(marks_3d(lay), jnp.ones(N_MARKS, bool)), cam)
    )
    centre = np.asarray(jnp.clip(project_points(cam, marks_3d(lay).mean(0)), 0, 1))
    box = np.asarray(res.priors.object_box)
    np.testing.assert_allclose(box[0, 0], full, atol=1e-5)
    np.testing.assert_allclose(box[0, -1], np.concatenate([centre, centre]), atol=1e-5)
    np.testing.assert_allclose(box[1], np.broadcast_to(full, box[1].shape), atol=1e-5)
    area = (box[0, :, 2] - box[0, :, 0]) * (box[0, :, 3] - box[0, :, 1])
    assert np.all(np.diff(area) <= 1e-7)  # marks only ever disappear


def test_human_box_shrinks_as_the_demonstrator_wipes():
    """In the synthetic videos the box of the remaining marks shrinks to (nearly, extraction
    noise) nothing by the end; before this it was the box of fading marks, as wide at the end."""
    for v in synthetic.generate_arrays("wipe", 4, seed=3):
        b = v["object_box"]
        w = np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])
        assert w[:5].mean() > 0.03 and w[-5:].mean() < 0.3 * w[:5].mean(), w[[0, -1]]
