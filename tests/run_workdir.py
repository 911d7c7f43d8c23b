"""A small real workdir of `experiments.run` for the video and report tests, in seconds instead
of a run's minutes: two synthetic demonstrations, an IAAformer at its initial parameters, and
the scripted reference trajectory of trial 0's layout executed on `SimRobot` through the host
loop's own `TrialRunner.execute` (so the log, the rewards and the perturbed scene are what a
run records), as `G(v_init)` and as the policies of iterations 1 and 2 (another actuation
delay each). Then the videos, `results.json` and the report, as `pipeline.run` writes them.

`python -m tests.run_workdir DIR` builds it in a process of its own, which keeps its compiles
in the persistent cache as `experiments.run` does (`tests/video/` uses it that way: the
fixture's 87-145 s in a fresh-clone CI run were almost all XLA compilation)."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

TASK = "grasp"


def config():
    from experiments import configs

    return configs.replace(
        configs.get_config(TASK, quick=True), trials=1, **{"adapt.reward_demos": 2}
    )


def build(workdir: Path) -> dict:
    from cia_jax.adapt.host import Learned, TrialRunner
    from cia_jax.adapt.log import ExecutionLog
    from cia_jax.adapt.reward import embed_batch
    from cia_jax.align import peers
    from cia_jax.align import train as align_train
    from cia_jax.priors.format import pad_batch
    from cia_jax.priors.synthetic import generate_videos
    from cia_jax.sim.reference import reference_trajectory
    from experiments import pipeline, report, video

    cfg = config()
    humans = generate_videos(TASK, 2, 0)
    acfg = align_train.get_config(quick=True, task=TASK, seed=0)
    params = align_train.init_state(acfg, jax.random.key(0)).params
    mcfg = peers.get_method(acfg.method).model_config(acfg.model)
    batch = pad_batch(humans)
    learned = Learned(
        iaa_params=params,
        iaa_config=mcfg,
        gan_params=None,
        directions=jnp.eye(6, 8),
        z_human=embed_batch(params, batch, mcfg),
        mask_human=batch.mask,
    )
    workdir.mkdir(parents=True, exist_ok=True)
    log = ExecutionLog(workdir / "executions.jsonl")
    robot = pipeline.make_adapter(cfg)
    runner = TrialRunner(TASK, learned, cfg.adapt, None, robot, None, log, lambda s: None)
    layout = video.trial_layout(TASK, cfg.seed, 0)
    traj = reference_trajectory(TASK, layout, cfg.gan.traj_steps)
    key = video.reward_key(cfg.seed, 0)
    row = {"trial": 0, "confidence": 1.0, "inversion_error_m": 0.0}
    for rec_id, it in (("t000/init", 0), ("t000/i1/policy", 1), ("t000/i2/policy", 2)):
        rec = runner.execute(
            rec_id, "policy", traj, layout, key, {"trial": 0, "iteration": it, "k": 0, "beta": 0.0}
        )
        row["no_iteration" if it == 0 else f"iteration_{it}"] = bool(rec["success"])
        if it == 0:  # one executed TS-CEM candidate in iteration 1, for the elite statistics
            runner.execute(
                "t000/i1/e000",
                "candidate",
                traj,
                layout,
                key,
                {
                    "trial": 0,
                    "iteration": 1,
                    "k": 2,
                    "beta": 0.25,
                    "sim_reward": -1.0,
                    "sim_success": True,
                },
            )
    row["executed_1"], row["executed_2"] = 1, 0
    render_s = video.write_videos(cfg, workdir, learned, humans, "sim", lambda s: None)
    names = ["no_iteration", "iteration_1", "iteration_2"]
    times = {"priors_s": 1.0, "adapt_s": 1.0, "video_s": render_s, "total_s": 2.0 + render_s}
    pipeline.write_results(
        cfg, workdir, {"rows": [row], "row_names": names, "rollouts": "c"}, times
    )
    page = report.write_report(workdir, lambda s: None)
    return {"cfg": cfg, "log": log, "page": page, "workdir": workdir}


if __name__ == "__main__":
    from experiments.pipeline import enable_compilation_cache

    enable_compilation_cache()
    build(Path(sys.argv[1]))
