import numpy as np
import pytest

from cia_jax.priors.format import load_folder
from cia_jax.priors.synthetic import TASKS, generate_arrays
from cia_jax.tasks import LAYOUT_RANGES
from experiments import make_data


def test_make_data_writes_valid_files_for_all_tasks(tmp_path):
    for task in TASKS:
        assert make_data.main([task, "--n", "3", "--out", str(tmp_path / task), "--plot"]) == 0
        priors, metas, paths = load_folder(tmp_path / task)  # validates every file
        assert len(priors) == 3 and all(m["task"] == task for m in metas)
        assert (tmp_path / task / f"{task}_trajectories.png").stat().st_size > 10_000
        for p in priors:
            assert p.keypoints_2d.shape[1] == 22 and p.body_pose is not None
            assert set(np.unique(np.asarray(p.phase))) == {0, 1, 2, 3}


def test_deterministic_and_prefix_stable():
    a = generate_arrays("open_drawer", 3, seed=5)
    b = generate_arrays("open_drawer", 2, seed=5)
    for x, y in zip(a[:2], b, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    c = generate_arrays("open_drawer", 1, seed=6)
    assert not np.allclose(a[0]["wrist_pos"][:10], c[0]["wrist_pos"][:10])


@pytest.mark.parametrize("task", ["grasp", "open_fridge", "wipe"])
def test_contact_happens_at_the_target(task):
    """The wrist is at the planned contact pose when contact starts (within extraction noise),
    and that pose is the hand's grasp pose on the task's target (a few cm from it)."""
    videos = generate_arrays(task, 6, seed=1)
    errs = []
    for v in videos:
        onset = int(np.argmax(v["phase"] == 2))  # manipulation starts in contact
        errs.append(np.linalg.norm(v["wrist_pos"][onset] - v["contact_point"]))
        assert np.linalg.norm(v["contact_point"] - v["target"]) < 0.2
        assert v["contact"][onset : onset + 10].mean() > 0.6  # smoothed step
    assert np.median(errs) < 0.03, errs


def test_layouts_and_viewpoints_vary():
    videos = generate_arrays("grasp", 8, seed=2)
    targets = np.stack([v["target"] for v in videos])
    lo, hi = LAYOUT_RANGES["grasp"]["object_x"]
    assert targets[:, 0].min() >= lo and targets[:, 0].max() <= hi and targets[:, 0].std() > 0.02
    lengths = {len(v["contact"]) for v in videos}
    assert len(lengths) > 4  # time warps and pauses
    # keypoint 0 is the right wrist, 1 the pelvis: their 2D offset depends on the viewpoint ...
    d = np.stack([v["keypoints_2d"][0, 0] - v["keypoints_2d"][0, 1] for v in videos])
    assert np.std(np.arctan2(d[:, 1], d[:, 0])) > 0.2
    wrist = np.stack([v["wrist_pos"][0] for v in videos])
    assert wrist.std(axis=0).max() < 0.05  # ... but not the anchor-relative 3D start


def test_close_fridge_demonstrator_goes_round_the_open_door():
    """The rest pose is on the open door's inner side and the door is closed from the handle's
    outer side: the demonstrated approach goes round the door's free edge, clear of the edge
    and the handle (the straight approach passed 0.4-3.9 cm from them, median 1.6 cm over
    these 8 layouts; a robot following it runs into the handle and swings the door open: 0 of
    30 scripted closings succeed after a straight approach, 21 of 30 after this one)."""
    import jax

    from cia_jax.kinematics.rotations import rot_z
    from cia_jax.priors.synthetic import video_on_layout
    from cia_jax.tasks import get

    t, clear = get("close_fridge"), []
    for i in range(8):
        lay = t.sample_layout(jax.random.PRNGKey(i))
        p = video_on_layout("close_fridge", lay, jax.random.PRNGKey(100 + i))
        wrist = np.asarray(p.wrist_pos)[np.asarray(p.phase) == 0]
        along = np.array([0.0, float(lay.door_width) + 0.03, 0.0])
        edge = np.asarray(t.hinge_pos(lay)) + np.asarray(rot_z(lay.angle)) @ along
        clear.append(
            min(np.linalg.norm((wrist - x)[:, :2], axis=1).min() for x in (lay.target, edge))
        )
    assert min(clear) > 0.02 and np.median(clear) > 0.03, np.round(clear, 3)
