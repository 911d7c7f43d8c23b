"""The stages behind `python -m experiments.run` (thin glue over the library).

learn: IAAformer (`cia_jax.align.train`), TrajGAN (`cia_jax.trajgan.train`), semantic
directions; each resumes from / reuses its checkpoint in the workdir.
adapt: `experiments.trials.run_trials` over `trials` novel layouts (a seed stream disjoint
from the demonstrations'), on the config's hardware adapter; results as JSON, Markdown, PNG.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import jax
import numpy as np

from cia_jax import seeds
from experiments import configs
from experiments.workdir import check_stage_config


def _say(msg: str) -> None:
    print(msg, flush=True)


def load_or_generate_priors(cfg, data: Path | None) -> tuple[list, str]:
    """The task's human priors: every file of `data` validated first, else generated."""
    from cia_jax.priors.format import PriorsError, load_folder

    if data is not None:
        priors, metas, paths = load_folder(data)
        tasks = {m.get("task") for m in metas if "task" in m}
        if tasks and tasks != {cfg.task}:
            raise PriorsError(
                f"{data}: key 'task': files are for {sorted(tasks)}, not '{cfg.task}'"
            )
        return priors, f"{len(paths)} files from {data}"
    from cia_jax.priors.synthetic import generate_videos

    n, seed = cfg.data.videos, seeds.stream_seed(cfg.seed, "data")
    return generate_videos(cfg.task, n, seed), f"{n} synthetic demonstrations (seed {seed})"


def summarize(priors: list) -> str:
    lengths = np.array([p.length for p in priors])
    contact = np.array([float(np.asarray(p.contact).mean()) for p in priors])
    reach = np.array([float(np.linalg.norm(np.asarray(p.wrist_pos), axis=1).max()) for p in priors])
    return (
        f"videos {len(priors)}, frames {lengths.min()}-{lengths.max()} (mean {lengths.mean():.0f}), "
        f"contact fraction {contact.mean():.2f}, max wrist distance from anchor {reach.max():.2f} m"
    )


def enable_compilation_cache() -> None:
    """Persistent XLA cache: MJX and the generators compile slowly on a laptop CPU; a second
    run of the same config compiles nothing (override the folder with JAX_COMPILATION_CACHE_DIR).

    Every compile is kept, the small ones too: a run also compiles some 750 small functions
    (eager ops, per-shape helpers) under a second each, 60-80 s in all on 2 cores, which a
    second run reads back in ~12 s (tiny config, 2026-12-21: 181 s -> 110 s a warm run;
    the folder holds ~8 MB for it)."""
    path = os.environ.get("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/cia_jax/xla"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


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


def align_priors(cfg, priors: list) -> list:
    """The human videos as the IAAformer is trained on and the reward embeds them: resampled
    from the human fps (`priors.synthetic.FPS`) to the robot's row rate (`trials.plan_dt`)
    when `cfg.align.frame_rate == "robot"`, else as they are. TrajGAN keeps the originals."""
    if cfg.align.frame_rate != "robot":
        return list(priors)
    from cia_jax.priors.resample import resample_rate

    robot_hz, human_hz = _clocks(cfg)
    return [resample_rate(p, human_hz, robot_hz) for p in priors]


def reward_resample(cfg) -> tuple[float, float] | None:
    """`(robot_hz, human_hz)` with `cfg.align.frame_rate == "human"` (the reward resamples the
    robot's executions to the human fps before embedding them), else None
    (`AlignmentReward.resample`)."""
    return _clocks(cfg) if cfg.align.frame_rate == "human" else None


def _clocks(cfg) -> tuple[float, float]:
    """`(robot_hz, human_hz)`: the plan's row rate (`trials.plan_dt`) and the human videos' fps
    (`priors.synthetic.FPS`, also taken for a `--data` folder)."""
    from cia_jax.priors.synthetic import FPS
    from experiments.trials import plan_dt

    return 1.0 / plan_dt(cfg), FPS


def iaaformer_config(cfg, seed_offset: int = 0):
    """The IAAformer's `TrainConfig` of run config `cfg`; `seed_offset` k > 0 trains the same
    model from another seed (`experiments.rescore --seeds`: how much of the reward's ranking is
    the training seed)."""
    from cia_jax.align import train as align_train

    seed = (seeds.stream_seed(cfg.seed, "align") + seed_offset) % (2**31 - 1)
    acfg = align_train.get_config(quick=cfg.quick, task=cfg.task, seed=seed)
    acfg = dataclasses.replace(acfg, epochs=max(1, cfg.align.train_steps // acfg.steps_per_epoch))
    return dataclasses.replace(
        acfg,
        model=dataclasses.replace(acfg.model, rotation=cfg.align.rotation),
        aug=dataclasses.replace(acfg.aug, p_stall=cfg.align.stall),
    )


def iaaformer_stage(cfg, priors: list, workdir: Path):
    """Trains (or resumes) the IAAformer on the human videos `priors` alone (on the clock of
    `align_priors`), in `workdir/iaa`; returns `(params, IAAConfig)`. Nothing of the robot
    (rollouts, success labels, simulator state) enters: `priors` are the demonstrations of
    `--data` or the synthetic generator (`tests/test_human_only.py` checks it)."""
    from cia_jax.align import peers
    from cia_jax.align import train as align_train

    acfg = iaaformer_config(cfg)
    priors = align_priors(cfg, priors)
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
    steps = cfg.gan.traj_steps
    gcfg = (
        TrajGANConfig.quick(num_steps=cfg.gan.train_steps)
        if cfg.quick
        else TrajGANConfig(num_steps=cfg.gan.train_steps)
    )
    gcfg = dataclasses.replace(gcfg, steps=steps)
    data = trajectories_from_priors(priors, steps)
    _say(
        f"[learn] TrajGAN: {gcfg.num_steps} steps on {data.shape[0]} trajectories of {steps} steps"
    )
    check_stage_config(workdir / "trajgan" / "config.json", gan_config_dict(gcfg), "TrajGAN")
    from experiments import curves

    on_chunk = curves.TrajGANCurves(
        workdir / "trajgan" / "metrics.jsonl",
        gcfg,
        data,
        seeds.stream_key(cfg.seed, "trajgan_curves"),
    )
    key = seeds.stream_key(cfg.seed, "trajgan")
    gan = train_gan(gcfg, data, key, workdir=workdir / "trajgan", on_chunk=on_chunk)
    curves.write_tensorboard(workdir)
    dirs = tdir.semantic_directions(tdir.fc_matrix(gan), cfg.gan.directions)
    batch = pad_batch(align_priors(cfg, priors))
    z = embed_batch(iaa_params, batch, mcfg)
    t2 = time.time()
    learned = Learned(
        iaa_params=iaa_params,
        iaa_config=mcfg,
        gan_params=gan,
        directions=dirs,
        z_human=z,
        mask_human=batch.mask,
        reward_resample=reward_resample(cfg),
    )
    return learned, {"iaaformer_s": t1 - t0, "trajgan_s": t2 - t1}


def make_adapter(cfg):
    """The robot adapter of `cfg.hardware` (the simulated robot, or the Realman RM65)."""
    from experiments.trials import plan_dt

    hw = cfg.hardware
    if hw.kind == "sim":
        from cia_jax.hardware.sim_robot import SimRobot

        return SimRobot(
            cfg.task, substeps=cfg.sim.substeps, seed=seeds.stream_seed(cfg.seed, "robot")
        )
    from cia_jax.hardware.realman import RealmanRM65
    from cia_jax.priors.camera import from_calibration

    cam = None
    if hw.camera:
        c = [float(x) for x in hw.camera]
        cam = from_calibration(c[0:3], c[3:12], *c[12:18])
    else:
        _say(
            "[adapt] no --camera calibration: the real arm's priors are projected through the "
            "scene's nominal recording camera"
        )
    return RealmanRM65(
        ip=hw.ip, port=hw.port, dry_run=hw.kind == "dry-run", traj_dt=plan_dt(cfg), camera=cam
    )


def adapt_stage(cfg, learned, workdir: Path, on_trial=None) -> dict:
    """All trials on the config's adapter (`experiments.trials.run_trials`); returns the
    per-trial rows. `on_trial(partial)` is called after each trial with the same dict (so
    results on disk stay current during a long run)."""
    from experiments.trials import run_trials

    adapter = make_adapter(cfg)
    return run_trials(
        cfg, learned, adapter, workdir / "executions.jsonl", on_trial=on_trial, say=_say
    )


def write_results(cfg, workdir: Path, adapt: dict, times: dict, complete: bool = True) -> dict:
    """`results.json` (fsynced), `results.md` and `results.png` in the workdir (each atomically replaced;
    `complete` is False while trials are still running)."""
    rows, names = adapt["rows"], adapt["row_names"]
    rates = {k: float(np.mean([r[k] for r in rows])) for k in names}
    out = {
        "task": cfg.task,
        "trials": len(rows),
        "complete": complete,
        "hardware": cfg.hardware.kind,
        "rollouts": adapt.get("rollouts"),
        "success_rate": rates,
        "wall_time_s": {k: round(v, 1) for k, v in times.items()},
        "inversion_rejected": int(sum(bool(r.get("rejected")) for r in rows)),
        "per_trial": rows,
        "config": configs.to_dict(cfg),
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
    ax.set(
        ylim=(0, 1),
        ylabel="success rate",
        title=f"{cfg.task}: {len(rows)} trials ({cfg.hardware.kind})",
    )
    for i, v in enumerate(rates.values()):
        ax.text(i, v + 0.02, f"{v:.2f}", ha="center")
    fig.tight_layout()
    fig.savefig(workdir / "results.png.tmp", dpi=100, format="png")
    plt.close(fig)
    os.replace(workdir / "results.png.tmp", workdir / "results.png")
    return out


def run(
    cfg, priors: list, workdir: Path, stages: set, t_start: float, video: bool | int | None = True
) -> int:
    """Runs the requested stages of `cfg` on `priors`; returns the process exit code. `video`:
    after the adapt stage, render the policy executions of the first `video` trials (None or
    True: every trial; 0 or False: none)."""
    times = {"priors_s": time.time() - t_start}
    priors_stage(cfg, priors, workdir)
    if "learn" not in stages and "adapt" not in stages:
        _say(f"[done] {time.time() - t_start:.1f} s; workdir {workdir}")
        return 0
    learned, t = learn_stage(cfg, priors, workdir)
    times.update(t)
    if "adapt" in stages:

        def partial(a):
            write_results(cfg, workdir, a, {**times, "adapt_s": a["adapt_s"]}, complete=False)

        adapt = adapt_stage(cfg, learned, workdir, on_trial=partial)
        times["adapt_s"] = adapt["adapt_s"]
        n_video = cfg.trials if video is None or video is True else int(video)
        if n_video:
            from experiments import video as video_mod

            times["video_s"] = video_mod.write_videos(
                cfg, workdir, learned, priors, cfg.hardware.kind, _say, trials=n_video
            )
        times["total_s"] = time.time() - t_start
        res = write_results(cfg, workdir, adapt, times)
        from experiments import report

        report.write_report(workdir, _say)
        _say(
            "[results] "
            + ", ".join(f"{k} {v:.2f}" for k, v in res["success_rate"].items())
            + f" over {res['trials']} trials; {workdir / 'results.json'}"
        )
    _say(f"[done] {time.time() - t_start:.1f} s; workdir {workdir}")
    return 0


__all__ = [
    "run",
    "priors_stage",
    "iaaformer_stage",
    "align_priors",
    "learn_stage",
    "adapt_stage",
    "write_results",
    "make_adapter",
    "load_or_generate_priors",
    "summarize",
    "enable_compilation_cache",
]
