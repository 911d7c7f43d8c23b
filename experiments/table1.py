"""Table I of the paper in simulation: BC, CQL-CLS, CQL-CASA, CQL-ours and CIA (0/1/2 iterations).

python -m experiments.table1 [--tasks grasp,wipe,...] [--trials 30] [--quick] [--workdir DIR]
       [--seed 0]

Per task, in `DIR/TASK` (the layout of `python -m experiments.run TASK --workdir DIR/TASK`, so
an earlier run's IAAformer and TrajGAN checkpoints are reused; missing ones are trained):
1. learning (`experiments.pipeline.learn_stage`): IAAformer, TrajGAN, directions;
2. baselines (`DIR/TASK/baselines/`): a CASA encoder (`cia_jax.align.peers` "casa"), the
   offline data set of MuJoCo rollouts of TrajGAN samples (`cia_jax.baselines.offline`,
   cached as `offline.npz`), the CLS classifier (human priors vs those robot rollouts), BC on
   the action priors, and CQL with the three reward sources;
3. evaluation: every method on the same `trials` novel layouts (the seed stream
   "novel_layouts" of `cia_jax.seeds`), each on its own `SimRobot` adapter (same per-scene
   perturbations); CIA through the one trial runner `experiments.trials.run_trials` with its
   own execution log (resumable), or the rows of a finished `experiments.run` of the same
   config in `DIR/TASK/results.json`.

Every method's trajectories go through the same feasibility filter before the shared safety
checks: `cia_jax.adapt.feasible.feasible_plans` at `dt = substeps * sim.model.TIMESTEP` (the
joint path the controller can command within the speed limits, mapped back to tcp poses).
CIA and the ablations get it from `TrialRunner(plan_dt=dt)` in `experiments.trials`, as
`experiments.run`'s adapt stage does; the baselines' open-loop trajectories are
filtered here (`evaluate_makers`), and the offline data set the CQL baselines learn from is
made of feasible plans too. The JSON records, per baseline, how many raw trajectories the
safety checks would have refused, how many plans they refused, and why (`safety`).

Writes `DIR/table1[_quick].json`, `.md` and `.png` with the paper's numbers alongside.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from cia_jax import seeds
from experiments.tables import (
    Context,
    learn,
    log_safety,
    parse_args,
    parser,
    run_cia,
    safety_summary,
    say,
    task_configs,
    write_table,
)
from experiments.trials import novel_layout, plan_dt
from experiments.workdir import WorkdirError

# Table I of the CIA paper, success rates out of 30 trials (real robot).
_PAPER_TASKS = ("grasp", "open_drawer", "open_fridge", "wipe", "close_drawer", "close_fridge")
_PAPER_ROWS = {
    "bc": (0.40, 0.33, 0.23, 0.53, 0.47, 0.40),
    "cql_cls": (0.37, 0.20, 0.17, 0.47, 0.33, 0.37),
    "cql_casa": (0.47, 0.27, 0.20, 0.47, 0.50, 0.43),
    "cql_ours": (0.57, 0.40, 0.27, 0.57, 0.57, 0.53),
    "no_iteration": (0.43, 0.37, 0.33, 0.50, 0.67, 0.63),
    "iteration_1": (0.77, 0.63, 0.57, 0.73, 0.83, 0.87),
    "iteration_2": (0.90, 0.87, 0.73, 0.93, 0.97, 0.93),
}
PAPER_TABLE_I = {m: dict(zip(_PAPER_TASKS, r, strict=True)) for m, r in _PAPER_ROWS.items()}
LABELS = {
    "bc": "BC",
    "cql_cls": "CQL-CLS",
    "cql_casa": "CQL-CASA",
    "cql_ours": "CQL-ours",
    "no_iteration": "CIA-w/o-Iter",
    "iteration_1": "CIA-w/-1Iter",
    "iteration_2": "CIA-w/-2Iter",
}
BASELINES = ("bc", "cql_cls", "cql_casa", "cql_ours")
SOURCES = {"cql_cls": "cls", "cql_casa": "casa", "cql_ours": "iaa"}


def offline_rollouts(ctx: Context):
    """The offline data set (cached in `baselines/offline.npz` with the config that made it)."""
    from cia_jax.baselines import offline
    from cia_jax.priors.format import Priors

    path = ctx.workdir / "baselines" / "offline.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    cfg, key = ctx.cfg, seeds.stream_key(ctx.cfg.seed, "offline_layouts")
    meta = json.dumps(
        {
            "data": dataclasses.asdict(ctx.bcfg.data),
            "seed": cfg.seed,
            "key": np.asarray(key).tolist(),
            "steps": cfg.gan.traj_steps,
            "substeps": cfg.sim.substeps,
            "plan_dt": plan_dt(cfg),
        }
    )
    keys = ("wrist_pos", "wrist_rot", "keypoints_2d", "contact", "object_box", "mask")
    if path.exists():
        z = np.load(path)
        if str(z["meta"]) == meta:
            pri = Priors(**{k: jnp.asarray(z["p_" + k]) for k in keys})
            return offline.Rollouts(z["trajs"], z["contacts"], pri, z["success"], z["scene"])
        say(f"  {path}: made by another config; collecting again")
    ro = offline.collect(
        ctx.cfg.task,
        ctx.learned.gan_params,
        ctx.learned.directions,
        ctx.bcfg.data,
        cfg.sim.substeps,
        ctx.contact,
        key,
        say,
        plan_dt=plan_dt(cfg),
    )
    arrays = {"p_" + k: np.asarray(getattr(ro.priors, k)) for k in keys}
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp,
        trajs=ro.trajs,
        contacts=ro.contacts,
        success=ro.success,
        scene=ro.scene,
        meta=meta,
        **arrays,
    )
    os.replace(tmp, path)
    return ro


def casa_encoder(ctx: Context):
    """CASA-trained encoder (`peers` method "casa") on the same videos; `(params, mcfg, z, mask)`."""
    from cia_jax.adapt.reward import embed_batch
    from cia_jax.align import peers
    from cia_jax.align import train as align_train
    from cia_jax.priors.format import pad_batch

    cfg = ctx.cfg
    seed = seeds.stream_seed(cfg.seed, "align")
    acfg = align_train.get_config(quick=cfg.quick, task=cfg.task, seed=seed, method="casa")
    acfg = dataclasses.replace(acfg, epochs=max(1, cfg.align.train_steps // acfg.steps_per_epoch))
    state = align_train.train(acfg, ctx.workdir / "baselines" / "casa", ctx.priors)
    mcfg = peers.get_method("casa").model_config(acfg.model)
    batch = pad_batch(ctx.priors)
    return state.params, mcfg, embed_batch(state.params, batch, mcfg), batch.mask


def classifier(ctx: Context):
    """The CLS classifier: human priors (1) vs the offline robot rollouts (0);
    `(params, report)` with the held-out accuracy (`cls.train_on_videos`)."""
    from cia_jax.baselines import cls
    from cia_jax.priors.format import pad_batch

    human = pad_batch(ctx.priors)
    return cls.train_on_videos(
        ctx.bcfg.cls, human, ctx.rollouts.priors, seeds.stream_key(ctx.cfg.seed, "cls")
    )


def prepare_sources(ctx: Context, need: tuple[str, ...]) -> None:
    """Fills `ctx.rollouts`, `ctx.cls_params` and `ctx.sources[name]` for `need` (cls/casa/iaa)."""
    from cia_jax.baselines import rewards

    t0 = time.time()
    if ctx.rollouts is None:
        ctx.rollouts = offline_rollouts(ctx)
        say(
            f"[{ctx.cfg.task}] offline data: {len(ctx.rollouts.trajs)} rollouts, "
            f"success {np.mean(ctx.rollouts.success):.2f}"
        )
    lr, n = ctx.learned, ctx.cfg.adapt.reward_demos
    if "cls" in need and "cls" not in ctx.sources:
        ctx.cls_params, rep = classifier(ctx)
        ctx.sources["cls"] = rewards.cls_source(ctx.cls_params)
        from cia_jax.baselines import cls as cls_mod
        from cia_jax.priors.format import pad_batch

        ph = np.asarray(cls_mod.p_human(ctx.cls_params, pad_batch(ctx.priors)))
        pr = np.asarray(cls_mod.p_human(ctx.cls_params, ctx.rollouts.priors))
        lo = np.asarray(cls_mod.log_odds(ctx.cls_params, ctx.rollouts.priors))
        ok = np.asarray(ctx.rollouts.success, bool)
        ctx.cls_report = {
            **rep,
            "mean_p_human_on_human": float(ph.mean()),
            "mean_p_human_on_rollouts": float(pr.mean()),
            "rollout_log_odds_min_max": [float(lo.min()), float(lo.max())],
            "mean_log_odds_successful_rollouts": float(lo[ok].mean()) if ok.any() else None,
            "mean_log_odds_failed_rollouts": float(lo[~ok].mean()) if (~ok).any() else None,
        }
        say(
            f"[{ctx.cfg.task}] CLS classifier: held-out accuracy {rep['val_accuracy']:.2f} "
            f"({rep['n_holdout']} videos, stopped at step {rep['best_step']:.0f}); mean p(human) "
            f"{ph.mean():.2f} on human videos, {pr.mean():.2f} on rollouts; rollout log-odds "
            f"{lo.min():.2f}..{lo.max():.2f}"
        )
    if "casa" in need and "casa" not in ctx.sources:
        params, mcfg, z, m = casa_encoder(ctx)
        ctx.sources["casa"] = rewards.alignment_source("casa", params, mcfg, z, m, n)
    if "iaa" in need and "iaa" not in ctx.sources:
        ctx.sources["iaa"] = rewards.alignment_source(
            "iaa", lr.iaa_params, lr.iaa_config, lr.z_human, lr.mask_human, n
        )
    ctx.times["baselines_prep_s"] = ctx.times.get("baselines_prep_s", 0.0) + time.time() - t0


def train_baselines(ctx: Context) -> dict:
    """`{"bc": fn(contact) -> traj, "cql_*": ...}` open-loop trajectory makers."""
    from cia_jax.baselines import bc, offline

    prepare_sources(ctx, ("cls", "casa", "iaa"))
    t0 = time.time()
    steps, seed = ctx.cfg.gan.traj_steps, ctx.cfg.seed
    bcp = bc.train_from_priors(ctx.bcfg.bc, ctx.priors, steps, seeds.stream_key(seed, "bc"))
    makers = {"bc": lambda c: np.asarray(bc.rollout(bcp, jnp.asarray(c, jnp.float32), steps))}
    for i, (name, src) in enumerate(SOURCES.items()):
        frames = ctx.sources[src].frames(
            ctx.rollouts.priors, seeds.stream_key(seed, "frame_rewards")
        )
        pol, m = offline.train_policy(
            ctx.bcfg.cql, ctx.rollouts, frames, seeds.stream_key(seed, "cql", i)
        )
        say(
            f"[{ctx.cfg.task}] {LABELS[name]}: mean frame reward {frames.mean():.3f}; "
            + ", ".join(f"{k} {v:.3f}" for k, v in m.items())
        )
        makers[name] = lambda c, p=pol: np.asarray(
            offline.rollout(p, jnp.asarray(c, jnp.float32), steps)
        )
    ctx.times["baselines_train_s"] = time.time() - t0
    return makers


def evaluate_makers(ctx: Context, makers: dict) -> list[dict]:
    """Executes every maker's trajectory on every novel layout (one SimRobot per method), after
    the feasibility filter every method gets (`feasible_plans`, see module). Per trial and
    method the row holds the success, `{name}_raw_unsafe` (the safety checks' reasons for the
    unfiltered trajectory, None when it would pass) and `{name}_rejected` (the reasons the
    filtered plan was refused, None when it was executed)."""
    from cia_jax.adapt.feasible import feasible_plans_and_starts
    from cia_jax.hardware.base import SafetyError
    from cia_jax.hardware.sim_robot import SimRobot
    from cia_jax.tasks import robot_command

    cfg = ctx.cfg
    dt = plan_dt(cfg)
    rows = [{"trial": t} for t in range(cfg.trials)]
    t0, total, done = time.time(), cfg.trials * len(makers), 0
    for name, make in makers.items():
        robot_seed = seeds.stream_seed(cfg.seed, "robot")
        with SimRobot(cfg.task, substeps=cfg.sim.substeps, seed=robot_seed) as robot:
            for t in range(cfg.trials):
                layout = novel_layout(cfg, t)
                raw = make(np.asarray(ctx.contact(layout)))
                check = robot.validate(robot_command(cfg.task, raw))
                rows[t][name + "_raw_unsafe"] = None if check.ok else "; ".join(check.reasons)[:300]
                plan, start = (
                    np.asarray(x[0])
                    for x in feasible_plans_and_starts(jnp.asarray(raw, jnp.float32)[None], dt)
                )
                rows[t][name + "_plan_shift_m"] = float(
                    np.linalg.norm(plan[:, :3] - raw[:, :3], axis=1).max()
                )
                try:
                    ex = robot.execute(
                        robot_command(cfg.task, plan),
                        layout=layout,
                        start_q=start,
                        execution_id=f"{name}/t{t:03d}",
                    )
                    rows[t][name], rows[t][name + "_rejected"] = bool(ex.success), None
                except SafetyError as e:
                    rows[t][name], rows[t][name + "_rejected"] = False, str(e)[:300]
                done += 1
                eta = (time.time() - t0) / done * (total - done)
                rate = np.mean([r[name] for r in rows[: t + 1]])
                r = rows[t]
                status = (
                    "raw "
                    + ("ok" if r[name + "_raw_unsafe"] is None else "unsafe")
                    + ", plan "
                    + (
                        "executed"
                        if r[name + "_rejected"] is None
                        else "rejected: " + r[name + "_rejected"][:120]
                    )
                )
                say(
                    f"[{cfg.task}] {LABELS.get(name, name)} trial {t + 1}/{cfg.trials}: success rate {rate:.2f} "
                    f"({status}; ETA {eta:.0f} s)"
                )
    ctx.times["baselines_eval_s"] = time.time() - t0
    return rows


def main(argv: list[str] | None = None) -> int:
    args, tasks = parse_args(parser("python -m experiments.table1", __doc__), argv)
    return run(task_configs(args, tasks), args.workdir)


def run(task_cfgs: list, workdir: Path) -> int:
    """Table I over the tasks of `task_cfgs` (one `RunConfig` each), in `workdir/TASK`."""
    from experiments.pipeline import enable_compilation_cache

    enable_compilation_cache()
    t_start = time.time()
    ours, trials, per_task, times, safety, cls_reports = {}, {}, {}, {}, {}, {}
    for ti, cfg in enumerate(task_cfgs):
        t0, task = time.time(), cfg.task
        try:
            ctx = learn(cfg, workdir)
        except WorkdirError as e:  # another process writes this task's workdir
            print(f"error: {e}", file=sys.stderr)
            return 2
        rows = evaluate_makers(ctx, train_baselines(ctx))
        cia = run_cia(ctx, "cia")
        cia_rows = ["no_iteration"] + [f"iteration_{i}" for i in range(1, cfg.adapt.iterations + 1)]
        for r, c in zip(rows, cia, strict=True):
            r.update({k: bool(c.get(k, False)) for k in cia_rows})
            r["cia_rejected_by_inversion"] = bool(c.get("rejected", False))
        methods = list(BASELINES) + cia_rows
        ours[task] = {m: float(np.mean([r[m] for r in rows])) for m in methods}
        trials[task], per_task[task] = cfg.trials, rows
        safety[task] = {**safety_summary(rows, BASELINES), "cia": log_safety(ctx.logs["cia"])}
        cls_reports[task] = ctx.cls_report
        times[task] = {
            k: round(v, 1) for k, v in {**ctx.times, "task_total_s": time.time() - t0}.items()
        }
        eta = (time.time() - t_start) / (ti + 1) * (len(task_cfgs) - ti - 1)
        say(
            f"[table1] {task} done in {time.time() - t0:.0f} s: "
            + ", ".join(f"{LABELS.get(m, m)} {v:.2f}" for m, v in ours[task].items())
            + f" (ETA {eta:.0f} s)"
        )
    quick, seed = task_cfgs[0].quick, task_cfgs[0].seed
    name = "table1_quick" if quick else "table1"
    labels = {**LABELS, **{f"iteration_{i}": f"CIA-w/-{i}Iter" for i in range(1, 10)}}
    write_table(
        workdir / name,
        "Table I: comparison with baselines",
        methods,
        labels,
        ours,
        PAPER_TABLE_I,
        trials,
        {
            "wall_time_s": times,
            "total_s": round(time.time() - t_start, 1),
            "safety": safety,
            "cls_classifier": cls_reports,
            "per_trial": per_task,
            "quick": quick,
            "seed": seed,
        },
    )
    say(f"[table1] wrote {workdir / name}.json/.md/.png in {time.time() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
