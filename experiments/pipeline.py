"""The stages behind `python -m experiments.run` (thin glue over the library).

learn: IAAformer (`cia_jax.align.train`), TrajGAN (`cia_jax.trajgan.train`), semantic
directions; each resumes from / reuses its checkpoint in the workdir.
adapt: `cia_jax.adapt.host.TrialRunner` over `trials` novel layouts (a seed stream disjoint
from the demonstrations'), on the chosen hardware adapter; results as JSON, Markdown, PNG.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import jax
import numpy as np

from experiments.workdir import check_stage_config

NOVEL_SEED_OFFSET = 1_000_003  # layouts of evaluation trials never come from the demo seeds


def _say(msg: str) -> None:
    print(msg, flush=True)


def priors_stage(cfg, priors: list, workdir: Path) -> dict:
    """Writes a per-video summary of the priors to `workdir/priors_summary.json`."""
    rows = [
        {
            "frames": int(p.length),
            "contact_fraction": float(np.asarray(p.contact).mean()),
            "wrist_start": np.asarray(p.wrist_pos[0]).round(4).tolist(),
            "wrist_end": np.asarray(p.wrist_pos[-1]).round(4).tolist(),
        }
        for p in priors
    ]
    out = {"task": cfg.task, "videos": len(priors), "per_video": rows}
    tmp = workdir / "priors_summary.json.tmp"
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, workdir / "priors_summary.json")
    return out


def iaaformer_stage(cfg, priors: list, workdir: Path):
    """Trains (or resumes) the IAAformer on the human videos `priors` alone, in
    `workdir/iaa`; returns `(params, IAAConfig)`. Nothing of the robot (rollouts, success
    labels, simulator state) enters: `priors` are the demonstrations of `--data` or the
    synthetic generator (`tests/test_human_only.py` checks it)."""
    from cia_jax.align import peers
    from cia_jax.align import train as align_train

    acfg = align_train.get_config(quick=cfg.quick, task=cfg.task, seed=cfg.seed)
    acfg = dataclasses.replace(acfg, epochs=max(1, cfg.align_steps // acfg.steps_per_epoch))
    _say(
        f"[learn] IAAformer: {acfg.epochs} epochs x {acfg.steps_per_epoch} steps on {len(priors)} videos"
    )
    check_stage_config(workdir / "iaa" / "config.json", acfg.to_dict(), "IAAformer")
    state = align_train.train(acfg, workdir / "iaa", priors)
    return state.params, peers.get_method(acfg.method).model_config(acfg.model)


def learn_stage(cfg, priors: list, workdir: Path):
    """IAAformer + TrajGAN + directions + human embeddings (`cia_jax.adapt.host.Learned`)."""
    from cia_jax.adapt.host import Learned
    from cia_jax.adapt.reward import embed_batch
    from cia_jax.priors.format import pad_batch
    from cia_jax.trajgan import directions as tdir
    from cia_jax.trajgan.data import trajectories_from_priors
    from cia_jax.trajgan.model import TrajGANConfig
    from cia_jax.trajgan.train import config_to_dict as gan_config_dict
    from cia_jax.trajgan.train import train as train_gan

    t0 = time.time()
    iaa_params, mcfg = iaaformer_stage(cfg, priors, workdir)
    t1 = time.time()
    gcfg = (
        TrajGANConfig.quick(num_steps=cfg.gan_steps)
        if cfg.quick
        else TrajGANConfig(num_steps=cfg.gan_steps)
    )
    gcfg = dataclasses.replace(gcfg, steps=cfg.traj_steps)
    data = trajectories_from_priors(priors, cfg.traj_steps)
    _say(
        f"[learn] TrajGAN: {gcfg.num_steps} steps on {data.shape[0]} trajectories of {cfg.traj_steps} steps"
    )
    check_stage_config(workdir / "trajgan" / "config.json", gan_config_dict(gcfg), "TrajGAN")
    from experiments import curves

    on_chunk = curves.TrajGANCurves(
        workdir / "trajgan" / "metrics.jsonl", gcfg, data, jax.random.PRNGKey(cfg.seed + 2)
    )
    gan = train_gan(
        gcfg, data, jax.random.PRNGKey(cfg.seed + 1), workdir=workdir / "trajgan", on_chunk=on_chunk
    )
    curves.write_tensorboard(workdir)
    dirs = tdir.semantic_directions(tdir.fc_matrix(gan), cfg.directions)
    batch = pad_batch(priors)
    z = embed_batch(iaa_params, batch, mcfg)
    t2 = time.time()
    learned = Learned(iaa_params=iaa_params, iaa_config=mcfg, gan_params=gan, directions=dirs, z_human=z,
                      mask_human=batch.mask)  # fmt: skip
    return learned, {"iaaformer_s": t1 - t0, "trajgan_s": t2 - t1}


def make_adapter(args, cfg, steps_dt: float):
    """The hardware adapter named by `--hardware`."""
    if args.hardware == "sim":
        from cia_jax.hardware.sim_robot import SimRobot

        return SimRobot(cfg.task, substeps=cfg.substeps, seed=cfg.seed)
    from cia_jax.hardware.realman import RealmanRM65
    from cia_jax.priors.camera import from_calibration

    cam = None
    if cfg.camera_calibration:
        c = [float(x) for x in cfg.camera_calibration]
        cam = from_calibration(c[0:3], c[3:12], *c[12:18])
    else:
        _say("[adapt] no --camera calibration: the real arm's priors are projected through the "
             "scene's nominal recording camera")  # fmt: skip
    return RealmanRM65(
        ip=args.robot_ip, port=args.robot_port, dry_run=args.hardware == "dry-run", traj_dt=steps_dt,
        camera=cam,
    )  # fmt: skip


def adapt_stage(cfg, learned, workdir: Path, args, on_trial=None) -> dict:
    """All trials; returns the per-trial rows. `on_trial(partial)` is called after each trial
    with the same dict (so results on disk stay current during a long run)."""
    from cia_jax.adapt.host import AdaptConfig, TrialRunner
    from cia_jax.adapt.log import ExecutionLog
    from cia_jax.priors.synthetic import contact_tcp
    from cia_jax.sim import model as sim_model
    from cia_jax.sim import scenes
    from cia_jax.sim.rollout import default_rollouts, make_batched_simulator

    acfg = AdaptConfig(population=cfg.cem_population, executions=cfg.cem_executions, elites=cfg.cem_elites,
                       iterations=cfg.cem_iterations, directions=cfg.directions, n_demos=cfg.reward_demos,
                       reward=cfg.reward)  # fmt: skip
    rollouts = getattr(args, "rollouts", "auto")
    kind = default_rollouts() if rollouts == "auto" else rollouts
    _say(f"[adapt] candidates are rolled out in {'MJX (batched)' if kind == 'mjx' else 'MuJoCo C'}"
         f" on {jax.default_backend()}")  # fmt: skip
    batched = make_batched_simulator(cfg.task, cfg.traj_steps, cfg.substeps, kind)

    def simulate(layouts, trajs, starts=None):
        res = batched(layouts, trajs, starts)
        return res.priors, res.success

    log = ExecutionLog(workdir / "executions.jsonl")
    if len(log):
        _say(f"[adapt] resuming: {len(log)} executions already recorded in {log.path}")
    dt = cfg.substeps * sim_model.TIMESTEP
    adapter = make_adapter(args, cfg, dt)
    runner = TrialRunner(cfg.task, learned, acfg, simulate, adapter, lambda lay: contact_tcp(cfg.task, lay), log, _say,
                         plan_dt=dt)  # fmt: skip
    rows = []
    t0 = time.time()
    novel = jax.random.PRNGKey(cfg.seed + NOVEL_SEED_OFFSET)
    with adapter:
        for trial in range(cfg.trials):
            layout = scenes.sample_layout(cfg.task, jax.random.fold_in(novel, trial))
            row = runner.run_trial(trial, layout, jax.random.PRNGKey(cfg.seed + 7))
            rows.append(row)
            done = trial + 1
            eta = (time.time() - t0) / done * (cfg.trials - done)
            rates = {k: np.mean([r[k] for r in rows]) for k in runner.row_names()}
            _say(f"[adapt] trial {done}/{cfg.trials}: " + ", ".join(f"{k} {v:.2f}" for k, v in rates.items())
                 + f" (ETA {eta:.0f} s)")  # fmt: skip
            if on_trial is not None and done < cfg.trials:
                on_trial({"rows": rows, "row_names": runner.row_names(), "adapt_s": time.time() - t0,
                          "rollouts": kind})  # fmt: skip
    return {
        "rows": rows,
        "row_names": runner.row_names(),
        "adapt_s": time.time() - t0,
        "rollouts": kind,
    }


def write_results(
    cfg, workdir: Path, adapt: dict, times: dict, hardware: str, complete: bool = True
) -> dict:
    """`results.json` (fsynced), `results.md` and `results.png` in the workdir (each atomically replaced;
    `complete` is False while trials are still running)."""
    rows, names = adapt["rows"], adapt["row_names"]
    rates = {k: float(np.mean([r[k] for r in rows])) for k in names}
    out = {
        "task": cfg.task,
        "trials": len(rows),
        "complete": complete,
        "hardware": hardware,
        "rollouts": adapt.get("rollouts"),
        "success_rate": rates,
        "wall_time_s": {k: round(v, 1) for k, v in times.items()},
        "inversion_rejected": int(sum(bool(r.get("rejected")) for r in rows)),
        "per_trial": rows,
        "config": dataclasses.asdict(cfg),
    }
    tmp = workdir / "results.json.tmp"
    with tmp.open("w") as f:  # durable before it replaces the last complete results
        f.write(json.dumps(out, indent=1))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, workdir / "results.json")
    labels = {
        "no_iteration": "CIA-w/o-Iter",
        "iteration_1": "CIA-w/-1Iter",
        "iteration_2": "CIA-w/-2Iter",
    }
    md = [f"| Method | {cfg.task} |", "| --- | --- |"]
    md += [f"| {labels.get(k, k)} | {v:.2f} |" for k, v in rates.items()]
    md += [f"| Trials | {len(rows)} |", ""]
    md += ["| stage | wall time (s) |", "| --- | --- |"] + [
        f"| {k} | {v:.1f} |" for k, v in times.items()
    ]
    tmp = workdir / "results.md.tmp"
    tmp.write_text("\n".join(md) + "\n")
    os.replace(tmp, workdir / "results.md")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.bar(
        [labels.get(k, k) for k in rates],
        list(rates.values()),
        color=["#999", "#69c", "#36a"][: len(rates)],
    )
    ax.set(ylim=(0, 1), ylabel="success rate", title=f"{cfg.task}: {len(rows)} trials ({hardware})")
    for i, v in enumerate(rates.values()):
        ax.text(i, v + 0.02, f"{v:.2f}", ha="center")
    fig.tight_layout()
    fig.savefig(workdir / "results.png.tmp", dpi=100, format="png")
    plt.close(fig)
    os.replace(workdir / "results.png.tmp", workdir / "results.png")
    return out


def run(cfg, priors: list, workdir: Path, stages: set, args, t_start: float) -> int:
    """Runs the requested stages; returns the process exit code."""
    times = {"priors_s": time.time() - t_start}
    priors_stage(cfg, priors, workdir)
    if "learn" not in stages and "adapt" not in stages:
        _say(f"[done] {time.time() - t_start:.1f} s; workdir {workdir}")
        return 0
    learned, t = learn_stage(cfg, priors, workdir)
    times.update(t)
    if "adapt" in stages:

        def partial(a):
            write_results(
                cfg, workdir, a, {**times, "adapt_s": a["adapt_s"]}, args.hardware, complete=False
            )

        adapt = adapt_stage(cfg, learned, workdir, args, on_trial=partial)
        times["adapt_s"] = adapt["adapt_s"]
        if not getattr(args, "no_video", False):
            from experiments import video

            times["video_s"] = video.write_videos(
                cfg, workdir, learned, priors, args.hardware, _say
            )
        times["total_s"] = time.time() - t_start
        res = write_results(cfg, workdir, adapt, times, args.hardware)
        from experiments import report

        report.write_report(workdir, _say)
        _say("[results] " + ", ".join(f"{k} {v:.2f}" for k, v in res["success_rate"].items())
             + f" over {res['trials']} trials; {workdir / 'results.json'}")  # fmt: skip
    _say(f"[done] {time.time() - t_start:.1f} s; workdir {workdir}")
    return 0


__all__ = ["run", "priors_stage", "iaaformer_stage", "learn_stage", "adapt_stage", "write_results"]
