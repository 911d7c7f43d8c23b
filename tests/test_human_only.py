"""The reward is learnt from human videos only: what `experiments.run` trains the IAAformer on
is the task's human priors, and nothing of the robot (rollouts, simulator, adapter) runs
before it is trained."""

from __future__ import annotations

import numpy as np
import pytest

from tests.priors.test_format import _arrays


class _Stop(Exception):
    pass


def test_iaaformer_training_data_holds_no_robot_priors(tmp_path, monkeypatch):
    from cia_jax.align import train as align_train
    from cia_jax.hardware import sim_robot
    from cia_jax.priors.format import save_priors
    from cia_jax.sim import rollout
    from experiments import run

    data = tmp_path / "data"
    data.mkdir()
    files = [_arrays(t=24, k=22, seed=s) for s in range(2)]  # human: 22 body keypoints
    for i, a in enumerate(files):
        save_priors(data / f"v{i}.npz", a, task="grasp", source="human-test", fps=30.0)
    seen = {}

    def fake_train(cfg, workdir, priors, *a, **k):
        seen["priors"] = list(priors)
        raise _Stop

    def robot_side(*a, **k):
        raise AssertionError("a robot rollout / execution ran before the IAAformer was trained")

    monkeypatch.setattr(align_train, "train", fake_train)
    for mod, name in (
        (rollout, "rollout_c_batch"),
        (rollout, "make_batched_simulator"),
        (rollout, "rollout"),
        (sim_robot.SimRobot, "execute"),
        (sim_robot.SimRobot, "execute_batch"),
    ):
        monkeypatch.setattr(mod, name, robot_side)
    with pytest.raises(_Stop):
        run.main(
            ["grasp", "--data", str(data), "--workdir", str(tmp_path / "w"), "--stages", "learn"]
        )
    got = seen["priors"]
    assert len(got) == len(files)
    for p in got:  # human videos: all 22 keypoints and a body pose; a robot's have K = 1, none
        assert p.keypoints_2d.shape[1] == 22 and p.body_pose is not None
    # exactly the files' streams, in some order, and nothing else
    by_len = sorted(np.asarray(p.wrist_pos).sum() for p in got)
    np.testing.assert_allclose(by_len, sorted(a["wrist_pos"].sum() for a in files), rtol=1e-6)
