"""How well the reward ranks executions: a run's own logs, or a scripted check without one.

python -m experiments.reward_auc LOG.jsonl [LOG.jsonl ...]
python -m experiments.reward_auc --scripted [TASK ...] [--layouts N] [--quick] [--out DIR]
    [--rotation axis_angle|6d] [--frame-rate native|robot] [--no-head]

For each `cia_jax.adapt.log.ExecutionLog` file (an `experiments.run` workdir's
`executions.jsonl`, or a table run's `baselines/*_plan_executions.jsonl`): the ROC AUC of the
recorded reward against the recorded success within each trial (averaged over the trials that
have both outcomes; 0.5 is chance), how often the best-rewarded TS-CEM candidate of a trial
succeeded, and the candidates' success rate. Executions refused by the safety checks (reward
None) are left out. Prints a Markdown table.

`--scripted` needs no adaptation run. Per task it trains (or reuses, in `OUT/TASK/iaa`) the
IAAformer exactly as `experiments.run` does (`pipeline.iaaformer_stage` on the task's
synthetic human demonstrations, nothing of the robot), draws `N` novel layouts from the trial
stream ("novel_layouts" of `cia_jax.seeds`), and rolls out in MuJoCo C, per layout, a human replay
(`priors.synthetic.video_on_layout` resampled to the plan's 64 rows) and the scripted
executions of `sim.reference.scripted_executions` (reference, static, reach_hold, partial,
offset). Labels are the simulator's success flags. Every execution is filmed by the head
camera (unless `--no-head`) and by the scene's recording camera (`sim.camera`), and scored
with the one-sided (paper), the two-sided and (recording camera) the outcome reward
(`adapt.reward.DISTANCES`), 4 demonstrations drawn with one key per layout as a trial draws
them, and (unless `align.frame_rate` is "robot") also with the recording
camera's executions resampled to the human fps before the reward (`priors.resample`): with
"human", the run's default, those `/robot_at_human_fps` columns are the run's reward.
`--rotation` and `--frame-rate` override `align.rotation` / `align.frame_rate` (a different
IAAformer: use another `--out`). Reported per task and variant: the ROC AUC of the reward
against success within each layout (mean over layouts with both outcomes) and pooled over all
layouts; the JSON also holds every execution's name, success and rewards. Writes
`OUT/scripted_auc.json` and `OUT/scripted_auc.md`.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score


def reward_ranking(records: list[dict]) -> dict:
    """`{"auc", "auc_trials", "top_candidate_success", "trials_with_candidates",
    "trials_with_success", "candidate_success", "executions"}` of a list of execution records.

    `trials_with_success` counts the trials in which any scored execution succeeded: what a
    perfect reward could have made the final policy on these executions (the policy of an
    iteration is the best-rewarded execution so far), the ceiling the reward's ranking works
    under."""
    scored = [r for r in records if r.get("reward") is not None]
    aucs, top, with_cand, with_success = [], 0, 0, 0
    for t in sorted({r["trial"] for r in scored}):
        rs = [r for r in scored if r["trial"] == t]
        y = [bool(r["success"]) for r in rs]
        with_success += any(y)
        if 0 < sum(y) < len(y):
            aucs.append(roc_auc_score(y, [r["reward"] for r in rs]))
        cand = [r for r in rs if r["kind"] == "candidate"]
        if cand:
            with_cand += 1
            top += bool(max(cand, key=lambda r: r["reward"])["success"])
    cand = [bool(r["success"]) for r in scored if r["kind"] == "candidate"]
    return {
        "auc": float(np.mean(aucs)) if aucs else float("nan"),
        "auc_trials": len(aucs),
        "top_candidate_success": top,
        "trials_with_candidates": with_cand,
        "trials_with_success": with_success,
        "candidate_success": float(np.mean(cand)) if cand else float("nan"),
        "executions": len(records),
    }


# (camera, reward distance, robot resampled to the human fps before the reward)
VARIANTS = (
    ("head", "one_sided", False),
    ("head", "two_sided", False),
    ("recording", "one_sided", False),
    ("recording", "two_sided", False),
    ("recording", "outcome", False),
    ("recording", "one_sided", True),
    ("recording", "two_sided", True),
    ("recording", "outcome", True),
)


def _name(camera: str, distance: str, human_fps: bool = False) -> str:
    rate = "/robot_at_human_fps" if human_fps else ""
    return f"{camera}/{distance}{rate}"


def auc_within_and_pooled(groups: list[np.ndarray], rewards: list[np.ndarray]) -> dict:
    """`{"within", "layouts", "pooled"}`: the mean ROC AUC over the groups (layouts) that have
    both outcomes, their count, and the AUC of all executions pooled."""
    aucs = [
        roc_auc_score(y, r) for y, r in zip(groups, rewards, strict=True) if 0 < y.sum() < len(y)
    ]
    y_all, r_all = np.concatenate(groups), np.concatenate(rewards)
    pooled = roc_auc_score(y_all, r_all) if 0 < y_all.sum() < len(y_all) else float("nan")
    return {
        "within": float(np.mean(aucs)) if aucs else float("nan"),
        "layouts": len(aucs),
        "pooled": float(pooled),
    }


def scripted_check(
    task: str,
    n_layouts: int,
    out: Path,
    quick: bool = False,
    seed: int = 0,
    rotation: str | None = None,
    frame_rate: str | None = None,
    head_camera: bool = True,
) -> dict:
    """The scripted check of one task (see the module docstring); returns its JSON row.
    `rotation` / `frame_rate` override `align.rotation` / `align.frame_rate` of the config;
    `head_camera=False` rolls out the recording camera's variants only."""
    import jax
    import jax.numpy as jnp

    from cia_jax import seeds
    from cia_jax.adapt.reward import alignment_fitness, embed_batch
    from cia_jax.kinematics.rotations import unwrap_axis_angle
    from cia_jax.priors import synthetic
    from cia_jax.priors.format import pad_batch
    from cia_jax.priors.resample import resample_batch
    from cia_jax.sim import camera, reference, rollout, scenes
    from cia_jax.tasks import robot_command
    from cia_jax.trajgan.data import trajectories_from_priors
    from experiments import pipeline
    from experiments.configs import get_config, replace
    from experiments.trials import plan_dt

    cfg = get_config(task, quick)
    cfg = dataclasses.replace(cfg, seed=seed)
    if rotation is not None:
        cfg = replace(cfg, **{"align.rotation": rotation})
    if frame_rate is not None:
        cfg = replace(cfg, **{"align.frame_rate": frame_rate})
    humans = synthetic.generate_videos(task, cfg.data.videos, seeds.stream_seed(cfg.seed, "data"))
    (out / task).mkdir(parents=True, exist_ok=True)
    params, mcfg = pipeline.iaaformer_stage(cfg, humans, out / task)
    batch = pad_batch(pipeline.align_priors(cfg, humans))
    z_h, m_h = embed_batch(params, batch, mcfg), batch.mask
    steps, substeps = cfg.gan.traj_steps, cfg.sim.substeps
    lays, trajs, names = [], [], []
    for i in range(n_layouts):
        lay = scenes.sample_layout(task, seeds.stream_key(cfg.seed, "novel_layouts", i))
        ex = reference.scripted_executions(task, lay, steps)
        demo_key = seeds.stream_key(cfg.seed, "novel_layouts", 10_000 + i)
        demo = synthetic.video_on_layout(task, lay, demo_key)
        ex = {"replay": trajectories_from_priors([demo], steps)[0], **ex}
        for name, tr in ex.items():
            lays.append(lay)
            trajs.append(np.asarray(robot_command(task, tr), np.float32))
            names.append(name)
    lays = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *lays)
    trajs = np.stack(trajs)
    head = jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(x, (len(names), *x.shape)), camera.head_camera()
    )
    res = {"recording": rollout.rollout_c_batch(task, lays, trajs, substeps)}
    if head_camera:
        res["head"] = rollout.rollout_c_batch(task, lays, trajs, substeps, cams=head)
    success = np.asarray(res["recording"].success)
    if head_camera:  # the camera moves nothing
        assert np.array_equal(success, np.asarray(res["head"].success))
    per = len(names) // n_layouts
    groups = [success[i * per : (i + 1) * per] for i in range(n_layouts)]
    row = {
        "task": task,
        "layouts": n_layouts,
        "executions": len(names),
        "quick": quick,
        "align": {"rotation": cfg.align.rotation, "frame_rate": cfg.align.frame_rate},
        "execution_names": names,
        "execution_success": success.astype(int).tolist(),
        "success_by_execution": {
            n: float(np.mean([s for s, k in zip(success, names, strict=True) if k == n]))
            for n in dict.fromkeys(names)
        },
    }
    k_trial = seeds.stream_key(cfg.seed, "adapt")
    variants = [
        v for v in VARIANTS if v[0] in res and not (v[2] and cfg.align.frame_rate == "robot")
    ]
    for cam, distance, to_human in variants:
        p = res[cam].priors
        p = p.replace(wrist_rot=jax.vmap(unwrap_axis_angle)(p.wrist_rot))
        if to_human:
            p = resample_batch(p, 1.0 / plan_dt(cfg), synthetic.FPS)
        rewards = []
        for i in range(n_layouts):
            sl = jax.tree_util.tree_map(lambda x, i=i: x[i * per : (i + 1) * per], p)
            key = jax.random.fold_in(k_trial, i)  # one reward key per layout, as per trial
            rewards.append(
                np.asarray(
                    alignment_fitness(
                        params, sl, z_h, m_h, key, mcfg, cfg.adapt.reward_demos, distance
                    )
                )
            )
        name = _name(cam, distance, to_human)
        row[name] = auc_within_and_pooled(groups, rewards)
        row[name]["rewards"] = np.concatenate(rewards).round(5).tolist()
        row[name]["mean_reward"] = {
            n: float(
                np.mean([r for r, k in zip(np.concatenate(rewards), names, strict=True) if k == n])
            )
            for n in dict.fromkeys(names)
        }
    return row


def scripted_markdown(rows: list[dict]) -> str:
    """One line per task: within-layout AUC (pooled AUC) per camera / reward variant ("-"
    where a row lacks the variant)."""
    names = [_name(*v) for v in VARIANTS]
    head = " | ".join(names)
    lines = [
        f"| task | layouts (mixed) | success: replay, reference | {head} |",
        "|---|---|---|" + "---|" * len(VARIANTS),
    ]
    cell = lambda m: f"{m['within']:.2f} ({m['pooled']:.2f})" if m else "-"
    for r in rows:
        s = r["success_by_execution"]
        cells = " | ".join(cell(r.get(_name(*v))) for v in VARIANTS)
        lines.append(
            f"| {r['task']} | {r['layouts']} ({next(r[n] for n in names if n in r)['layouts']}) "
            f"| {s['replay']:.2f}, {s['reference']:.2f} | {cells} |"
        )
    return "\n".join(lines) + "\n"


def scripted_main(argv: list[str]) -> int:
    import argparse

    from cia_jax.tasks import TASKS
    from experiments.configs import FRAME_RATES, ROTATIONS

    ap = argparse.ArgumentParser(prog="python -m experiments.reward_auc --scripted")
    ap.add_argument(
        "tasks", nargs="*", default=list(TASKS), help=f"tasks (default all: {', '.join(TASKS)})"
    )
    ap.add_argument("--layouts", type=int, default=8, help="novel layouts per task")
    ap.add_argument(
        "--quick", action="store_true", help="the quick IAAformer config of experiments.run --quick"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--rotation", choices=ROTATIONS, default=None, help="align.rotation (default: the config's)"
    )
    ap.add_argument(
        "--frame-rate",
        choices=FRAME_RATES,
        default=None,
        help="align.frame_rate (default: the config's)",
    )
    ap.add_argument(
        "--no-head", action="store_true", help="the recording camera's variants only (faster)"
    )
    ap.add_argument("--out", type=Path, default=Path("runs/reward_auc"))
    args = ap.parse_args(argv)
    bad = [t for t in args.tasks if t not in TASKS]
    if bad:
        sys.stderr.write(f"error: unknown task '{bad[0]}'; valid tasks: {', '.join(TASKS)}\n")
        return 2
    if args.layouts < 1:
        sys.stderr.write(f"error: --layouts must be >= 1, got {args.layouts}\n")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for task in args.tasks:
        rows.append(
            scripted_check(
                task,
                args.layouts,
                args.out,
                args.quick,
                args.seed,
                args.rotation,
                args.frame_rate,
                not args.no_head,
            )
        )
        (args.out / "scripted_auc.json").write_text(json.dumps(rows, indent=1))
        md = scripted_markdown(rows)
        (args.out / "scripted_auc.md").write_text(md)
        print(md.splitlines()[-1], flush=True)
    print(scripted_markdown(rows), end="")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--scripted":
        return scripted_main(argv[1:])
    paths = [Path(a) for a in argv]
    if not paths:
        sys.stderr.write(
            "usage: python -m experiments.reward_auc LOG.jsonl [LOG.jsonl ...] | --scripted [TASK ...]\n"
        )
        return 2
    print(
        "| log | within-trial AUC (trials) | best-rewarded candidate succeeds "
        "| trials with a successful execution | candidate success | executions |"
    )
    print("|---|---|---|---|---|---|")
    for p in paths:
        if not p.exists():
            sys.stderr.write(f"error: {p}: no such execution log\n")
            return 2
        recs = [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
        m = reward_ranking(recs)
        print(
            f"| {p} | {m['auc']:.2f} ({m['auc_trials']}) "
            f"| {m['top_candidate_success']}/{m['trials_with_candidates']} "
            f"| {m['trials_with_success']}/{len({r['trial'] for r in recs})} "
            f"| {m['candidate_success']:.2f} | {m['executions']} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
