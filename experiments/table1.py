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
3. evaluation: every method on the same `trials` novel layouts (the seed stream of
   `experiments.pipeline.NOVEL_SEED_OFFSET`), each on its own `SimRobot` adapter (same
   per-scene perturbations); CIA through `cia_jax.adapt.host.TrialRunner` with its own
   execution log (resumable), or the rows of a finished `experiments.run` of the same config
   in `DIR/TASK/results.json`.

Every method's trajectories go through the same feasibility filter before the shared safety
checks: `cia_jax.adapt.feasible.feasible_plans` at `dt = substeps * sim.model.TIMESTEP` (the
joint path the controller can command within the speed limits, mapped back to tcp poses).
CIA and the ablations get it from `TrialRunner(plan_dt=dt)`, exactly as
`experiments.pipeline.adapt_stage` passes it; the baselines' open-loop trajectories are
filtered here (`evaluate_makers`), and the offline data set the CQL baselines learn from is
made of feasible plans too. The JSON records, per baseline, how many raw trajectories the
safety checks would have refused, how many plans they refused, and why (`safety`).

Writes `DIR/table1[_quick].json`, `.md` and `.png` with the paper's numbers alongside.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.tasks import TASKS
from experiments.workdir import WorkdirError, lock

# Table I of the CIA paper, success rates out of 30 trials.
PAPER_TABLE_I = {
    "bc": {"grasp": 0.40, "open_drawer": 0.33, "open_fridge": 0.23, "wipe": 0.53, "close_drawer": 0.47, "close_fridge": 0.40},
    "cql_cls": {"grasp": 0.37, "open_drawer": 0.20, "open_fridge": 0.17, "wipe": 0.47, "close_drawer": 0.33, "close_fridge": 0.37},
    "cql_casa": {"grasp": 0.47, "open_drawer": 0.27, "open_fridge": 0.20, "wipe": 0.47, "close_drawer": 0.50, "close_fridge": 0.43},
    "cql_ours": {"grasp": 0.57, "open_drawer": 0.40, "open_fridge": 0.27, "wipe": 0.57, "close_drawer": 0.57, "close_fridge": 0.53},
    "no_iteration": {"grasp": 0.43, "open_drawer": 0.37, "open_fridge": 0.33, "wipe": 0.50, "close_drawer": 0.67, "close_fridge": 0.63},
    "iteration_1": {"grasp": 0.77, "open_drawer": 0.63, "open_fridge": 0.57, "wipe": 0.73, "close_drawer": 0.83, "close_fridge": 0.87},
    "iteration_2": {"grasp": 0.90, "open_drawer": 0.87, "open_fridge": 0.73, "wipe": 0.93, "close_drawer": 0.97, "close_fridge": 0.93},
}  # fmt: skip
LABELS = {"bc": "BC", "cql_cls": "CQL-CLS", "cql_casa": "CQL-CASA", "cql_ours": "CQL-ours",
          "no_iteration": "CIA-w/o-Iter", "iteration_1": "CIA-w/-1Iter", "iteration_2": "CIA-w/-2Iter"}  # fmt: skip
BASELINES = ("bc", "cql_cls", "cql_casa", "cql_ours")
SOURCES = {"cql_cls": "cls", "cql_casa": "casa", "cql_ours": "iaa"}


def say(msg: str) -> None:
    print(msg, flush=True)


def parser(prog: str, doc: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    ap.add_argument(
        "--tasks",
        default=",".join(TASKS),
        help=f"comma list of tasks (default all: {', '.join(TASKS)})",
    )
    ap.add_argument(
        "--trials",
        type=int,
        default=None,
        help="novel layouts per task (default: the config's, 30)",
    )
    ap.add_argument("--quick", action="store_true", help="tiny configs that run end to end")
    ap.add_argument(
        "--workdir",
        type=Path,
        default=Path("runs"),
        help="root of the per-task workdirs (default runs)",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    return ap


def parse_args(ap: argparse.ArgumentParser, argv) -> tuple[argparse.Namespace, list[str]]:
    args = ap.parse_args(argv)
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    bad = [t for t in tasks if t not in TASKS]
    if bad or not tasks:
        ap.exit(2, f"error: --tasks: unknown task(s) {bad}; valid tasks: {', '.join(TASKS)}\n")
    if args.trials is not None and args.trials < 1:
        ap.exit(2, f"error: --trials must be >= 1, got {args.trials}\n")
    return args, tasks


@dataclasses.dataclass(frozen=True)
class BaselineConfig:
    """Sizes of the baselines (quick: CPU smoke sizes)."""

    bc: object
    cql: object
    data: object
    cls: object

    @staticmethod
    def get(quick: bool) -> BaselineConfig:
        from cia_jax.baselines.bc import BCConfig
        from cia_jax.baselines.cls import ClassifierConfig
        from cia_jax.baselines.cql import CQLConfig
        from cia_jax.baselines.offline import DatasetConfig

        if quick:
            return BaselineConfig(BCConfig(steps=500), CQLConfig(hidden=(64, 64), steps=500),
                                  DatasetConfig(layouts=2, per_layout=6), ClassifierConfig(steps=300))  # fmt: skip
        return BaselineConfig(BCConfig(), CQLConfig(), DatasetConfig(), ClassifierConfig())


def run_config(task: str, args):
    from experiments.configs import get_config

    cfg = dataclasses.replace(get_config(task, args.quick), seed=args.seed)
    if args.trials is not None:
        cfg = dataclasses.replace(cfg, trials=args.trials)
    return cfg


def novel_layout(cfg, trial: int):
    """The evaluation layout of `trial` (the same stream as `experiments.pipeline.adapt_stage`)."""
    from cia_jax.sim import scenes
    from experiments.pipeline import NOVEL_SEED_OFFSET

    return scenes.sample_layout(
        cfg.task, jax.random.fold_in(jax.random.PRNGKey(cfg.seed + NOVEL_SEED_OFFSET), trial)
    )


@dataclasses.dataclass
class Context:
    """What one task's evaluation needs (host-side bundle)."""

    cfg: object
    bcfg: BaselineConfig
    workdir: Path
    priors: list
    learned: object
    contact: object  # fn(layout) -> [3]
    times: dict
    rollouts: object = None
    cls_params: object = None
    cls_report: dict = dataclasses.field(default_factory=dict)
    logs: dict = dataclasses.field(default_factory=dict)  # run -> its execution log path
    sources: dict = dataclasses.field(default_factory=dict)


def plan_dt(cfg) -> float:
    """Seconds per trajectory row (what `experiments.pipeline.adapt_stage` passes as
    `TrialRunner(plan_dt=...)`)."""
    from cia_jax.sim import model as sim_model

    return cfg.substeps * sim_model.TIMESTEP


def learn(task: str, args, bcfg: BaselineConfig) -> Context:
    """Priors and the learning stage (reusing `experiments.run` checkpoints in `DIR/TASK`)."""
    from cia_jax.priors.synthetic import contact_tcp
    from experiments import pipeline
    from experiments.run import load_or_generate_priors

    cfg = run_config(task, args)
    workdir = args.workdir / task
    lock(workdir)  # one writer per workdir (held until the process ends)
    t0 = time.time()
    priors, source = load_or_generate_priors(cfg, None)
    say(f"[{task}] priors: {source}")
    learned, times = pipeline.learn_stage(cfg, priors, workdir)
    times = {"priors_and_learn_s": time.time() - t0, **times}
    return Context(cfg, bcfg, workdir, priors, learned, lambda lay: contact_tcp(task, lay), times)


def offline_rollouts(ctx: Context):
    """The offline data set (cached in `baselines/offline.npz` with the config that made it)."""
    from cia_jax.baselines import offline
    from cia_jax.priors.format import Priors

    path = ctx.workdir / "baselines" / "offline.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = json.dumps({"data": dataclasses.asdict(ctx.bcfg.data), "seed": ctx.cfg.seed, "steps": ctx.cfg.traj_steps,
                       "substeps": ctx.cfg.substeps, "plan_dt": plan_dt(ctx.cfg)})  # fmt: skip
    keys = ("wrist_pos", "wrist_rot", "keypoints_2d", "contact", "object_box", "mask")
    if path.exists():
        z = np.load(path)
        if str(z["meta"]) == meta:
            pri = Priors(**{k: jnp.asarray(z["p_" + k]) for k in keys})
            return offline.Rollouts(z["trajs"], z["contacts"], pri, z["success"], z["scene"])
        say(f"  {path}: made by another config; collecting again")
    key = jax.random.PRNGKey(ctx.cfg.seed + offline.LAYOUT_SEED_OFFSET)
    ro = offline.collect(ctx.cfg.task, ctx.learned.gan_params, ctx.learned.directions, ctx.bcfg.data,
                         ctx.cfg.substeps, ctx.contact, key, say, plan_dt=plan_dt(ctx.cfg))  # fmt: skip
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
    acfg = align_train.get_config(quick=cfg.quick, task=cfg.task, seed=cfg.seed, method="casa")
    acfg = dataclasses.replace(acfg, epochs=max(1, cfg.align_steps // acfg.steps_per_epoch))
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
        ctx.bcfg.cls, human, ctx.rollouts.priors, jax.random.PRNGKey(ctx.cfg.seed + 11)
    )


def prepare_sources(ctx: Context, need: tuple[str, ...]) -> None:
    """Fills `ctx.rollouts`, `ctx.cls_params` and `ctx.sources[name]` for `need` (cls/casa/iaa)."""
    from cia_jax.baselines import rewards

    t0 = time.time()
    if ctx.rollouts is None:
        ctx.rollouts = offline_rollouts(ctx)
        say(f"[{ctx.cfg.task}] offline data: {len(ctx.rollouts.trajs)} rollouts, "
            f"success {np.mean(ctx.rollouts.success):.2f}")  # fmt: skip
    lr, n = ctx.learned, ctx.cfg.reward_demos
    if "cls" in need and "cls" not in ctx.sources:
        ctx.cls_params, rep = classifier(ctx)
        ctx.sources["cls"] = rewards.cls_source(ctx.cls_params)
        from cia_jax.baselines import cls as cls_mod
        from cia_jax.priors.format import pad_batch

        ph = np.asarray(cls_mod.p_human(ctx.cls_params, pad_batch(ctx.priors)))
        pr = np.asarray(cls_mod.p_human(ctx.cls_params, ctx.rollouts.priors))
        lo = np.asarray(cls_mod.log_odds(ctx.cls_params, ctx.rollouts.priors))
        ok = np.asarray(ctx.rollouts.success, bool)
        ctx.cls_report = {**rep, "mean_p_human_on_human": float(ph.mean()),
                          "mean_p_human_on_rollouts": float(pr.mean()),
                          "rollout_log_odds_min_max": [float(lo.min()), float(lo.max())],
                          "mean_log_odds_successful_rollouts": float(lo[ok].mean()) if ok.any() else None,
                          "mean_log_odds_failed_rollouts": float(lo[~ok].mean()) if (~ok).any() else None}  # fmt: skip
        say(f"[{ctx.cfg.task}] CLS classifier: held-out accuracy {rep['val_accuracy']:.2f} "
            f"({rep['n_holdout']} videos, stopped at step {rep['best_step']:.0f}); mean p(human) "
            f"{ph.mean():.2f} on human videos, {pr.mean():.2f} on rollouts; rollout log-odds "
            f"{lo.min():.2f}..{lo.max():.2f}")  # fmt: skip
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
    steps = ctx.cfg.traj_steps
    bcp = bc.train_from_priors(
        ctx.bcfg.bc, ctx.priors, steps, jax.random.PRNGKey(ctx.cfg.seed + 21)
    )
    makers = {"bc": lambda c: np.asarray(bc.rollout(bcp, jnp.asarray(c, jnp.float32), steps))}
    for i, (name, src) in enumerate(SOURCES.items()):
        frames = ctx.sources[src].frames(ctx.rollouts.priors, jax.random.PRNGKey(ctx.cfg.seed + 31))
        pol, m = offline.train_policy(
            ctx.bcfg.cql, ctx.rollouts, frames, jax.random.PRNGKey(ctx.cfg.seed + 41 + i)
        )
        say(f"[{ctx.cfg.task}] {LABELS[name]}: mean frame reward {frames.mean():.3f}; "
            + ", ".join(f"{k} {v:.3f}" for k, v in m.items()))  # fmt: skip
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
        with SimRobot(cfg.task, substeps=cfg.substeps, seed=cfg.seed) as robot:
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
                    ex = robot.execute(robot_command(cfg.task, plan), layout=layout, start_q=start,
                                       execution_id=f"{name}/t{t:03d}")  # fmt: skip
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
                say(f"[{cfg.task}] {LABELS.get(name, name)} trial {t + 1}/{cfg.trials}: success rate {rate:.2f} "
                    f"({status}; ETA {eta:.0f} s)")  # fmt: skip
    ctx.times["baselines_eval_s"] = time.time() - t0
    return rows


def adapt_config(cfg):
    from cia_jax.adapt.host import AdaptConfig

    return AdaptConfig(population=cfg.cem_population, executions=cfg.cem_executions, elites=cfg.cem_elites,
                       iterations=cfg.cem_iterations, directions=cfg.directions, n_demos=cfg.reward_demos,
                       reward=cfg.reward)  # fmt: skip


def pipeline_rows(ctx: Context):
    """The per-trial rows of a finished `experiments.run` of this exact config, else None."""
    path = ctx.workdir / "results.json"
    if not path.exists():
        return None
    res = json.loads(path.read_text())
    want = dataclasses.asdict(ctx.cfg)
    have = dict(res.get("config", {}))
    same = {k: v for k, v in have.items() if k != "trials"} == {
        k: v for k, v in want.items() if k != "trials"
    }
    if (
        res.get("complete")
        and same
        and res.get("hardware") == "sim"
        and len(res["per_trial"]) >= ctx.cfg.trials
    ):
        return res["per_trial"][: ctx.cfg.trials]
    return None


def run_cia(ctx: Context, run: str = "cia") -> list[dict]:
    """Trial rows of CIA or of an ablation run ("no_inversion", "no_iaaformer") on the novel
    layouts, with an execution log `baselines/{run}_executions.jsonl` (resumed if present)."""
    from cia_jax.adapt.log import ExecutionLog
    from cia_jax.baselines import ablations
    from cia_jax.hardware.sim_robot import SimRobot
    from cia_jax.sim.rollout import make_batched_simulator

    cfg = ctx.cfg
    if run == "cia":
        rows = pipeline_rows(ctx)
        if rows is not None:
            say(f"[{cfg.task}] CIA: reusing {len(rows)} trials of {ctx.workdir / 'results.json'}")
            ctx.logs[run] = ctx.workdir / "executions.jsonl"
            return rows
    cls_fit = None
    if run == "no_iaaformer":
        prepare_sources(ctx, ("cls",))
        cls_fit = ctx.sources["cls"].fitness
    batched = make_batched_simulator(
        cfg.task, cfg.traj_steps, cfg.substeps
    )  # MJX on a GPU, C on a CPU

    def simulate(layouts, trajs, starts=None):
        res = batched(layouts, trajs, starts)
        return res.priors, res.success

    # "_plan": executions of feasible plans (a log of an older, unfiltered run is not replayed)
    ctx.logs[run] = ctx.workdir / "baselines" / f"{run}_plan_executions.jsonl"
    log = ExecutionLog(ctx.logs[run])
    rows, t0 = [], time.time()
    with SimRobot(cfg.task, substeps=cfg.substeps, seed=cfg.seed) as robot:
        runner = ablations.make_runner(run, cfg.task, ctx.learned, adapt_config(cfg), simulate, robot, ctx.contact, log,
                                       lambda s: say(f"[{cfg.task}] {s.strip()}"), cls_fitness=cls_fit,
                                       plan_dt=plan_dt(cfg))  # fmt: skip
        for t in range(cfg.trials):
            rows.append(runner.run_trial(t, novel_layout(cfg, t), jax.random.PRNGKey(cfg.seed + 7)))
            eta = (time.time() - t0) / (t + 1) * (cfg.trials - t - 1)
            rates = ", ".join(
                f"{k} {np.mean([r[k] for r in rows]):.2f}" for k in runner.row_names()
            )
            say(f"[{cfg.task}] {run} trial {t + 1}/{cfg.trials}: {rates} (ETA {eta:.0f} s)")
    ctx.times[f"{run}_s"] = time.time() - t0
    return rows


def write_table(path: Path, title: str, methods: list[str], labels: dict, ours: dict, paper: dict, trials: dict,
                extra: dict) -> None:  # fmt: skip
    """`path.{json,md,png}`: our success rates beside the paper's, methods x tasks."""
    tasks = list(ours)
    out = {"title": title, "trials": trials, "success_rate": ours, "paper": paper, **extra}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, path.with_suffix(".json"))
    md = [f"# {title}", "", "Success rate in simulation (paper's real-robot number in parentheses).", "",
          "| Method | " + " | ".join(TASKS[t].label for t in tasks) + " |", "|---" * (len(tasks) + 1) + "|"]  # fmt: skip
    for m in methods:
        cells = []
        for t in tasks:
            p = paper.get(m, {}).get(t)
            cells.append(f"{ours[t][m]:.2f}" + (f" ({p:.2f})" if p is not None else ""))
        md.append(f"| {labels[m]} | " + " | ".join(cells) + " |")
    md.append("| Trials | " + " | ".join(str(trials[t]) for t in tasks) + " |")
    path.with_suffix(".md").write_text("\n".join(md) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(tasks), figsize=(2.2 + 2.4 * len(tasks), 3.6), squeeze=False, sharey=True
    )
    x = np.arange(len(methods))
    for ax, t in zip(axes[0], tasks, strict=True):
        ax.bar(x - 0.2, [ours[t][m] for m in methods], 0.4, label="this run (sim)", color="#36a")
        ax.bar(
            x + 0.2,
            [paper.get(m, {}).get(t, np.nan) for m in methods],
            0.4,
            label="paper",
            color="#bbb",
        )
        ax.set_xticks(x, [labels[m] for m in methods], rotation=60, ha="right", fontsize=7)
        ax.set(ylim=(0, 1), title=f"{TASKS[t].label} ({trials[t]} trials)")
    axes[0][0].set_ylabel("success rate")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path.with_suffix(".png"), dpi=100)
    plt.close(fig)


def _reason_kind(reason: str) -> str:
    """The first failed check of a safety message, without its numbers (for counting)."""
    text = reason.split(": ", 1)[-1] if "rejected before execution" in reason else reason
    first = text.split(";")[0]
    return " ".join(w for w in first.split() if not any(ch.isdigit() for ch in w))[:80]


def safety_summary(rows: list[dict], names) -> dict:
    """Per baseline: `raw_unsafe` / `plan_rejected` counts out of `trials` and the counted
    reasons (first failed check of each message)."""
    out = {}
    for n in names:
        raw = [r[n + "_raw_unsafe"] for r in rows if r.get(n + "_raw_unsafe")]
        rej = [r[n + "_rejected"] for r in rows if r.get(n + "_rejected")]
        count = lambda msgs: {
            k: sum(_reason_kind(m) == k for m in msgs) for k in {_reason_kind(m) for m in msgs}
        }
        out[n] = {"trials": len(rows), "raw_unsafe": len(raw), "raw_reasons": count(raw),
                  "plan_rejected": len(rej), "plan_reasons": count(rej),
                  "max_plan_shift_m": max(float(r.get(n + "_plan_shift_m", 0.0)) for r in rows)}  # fmt: skip
    return out


def log_safety(path: Path) -> dict:
    """Executions and safety rejections recorded in a `TrialRunner` execution log."""
    recs = (
        [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        if path.exists()
        else []
    )
    rej = [r["rejected"] for r in recs if r.get("rejected")]
    reasons = {}
    for m in rej:
        reasons[_reason_kind(m)] = reasons.get(_reason_kind(m), 0) + 1
    return {"log": str(path), "executions": len(recs), "rejected": len(rej), "reasons": reasons}


def main(argv: list[str] | None = None) -> int:
    args, tasks = parse_args(parser("python -m experiments.table1", __doc__), argv)
    from experiments.run import enable_compilation_cache

    enable_compilation_cache()
    bcfg = BaselineConfig.get(args.quick)
    t_start = time.time()
    ours, trials, per_task, times, safety, cls_reports = {}, {}, {}, {}, {}, {}
    for ti, task in enumerate(tasks):
        t0 = time.time()
        try:
            ctx = learn(task, args, bcfg)
        except WorkdirError as e:  # another process writes this task's workdir
            print(f"error: {e}", file=sys.stderr)
            return 2
        rows = evaluate_makers(ctx, train_baselines(ctx))
        cia = run_cia(ctx, "cia")
        iters = ctx.cfg.cem_iterations
        for r, c in zip(rows, cia, strict=True):
            r.update(
                {
                    k: bool(c.get(k, False))
                    for k in ["no_iteration"] + [f"iteration_{i}" for i in range(1, iters + 1)]
                }
            )
            r["cia_rejected_by_inversion"] = bool(c.get("rejected", False))
        methods = (
            list(BASELINES) + ["no_iteration"] + [f"iteration_{i}" for i in range(1, iters + 1)]
        )
        ours[task] = {m: float(np.mean([r[m] for r in rows])) for m in methods}
        trials[task], per_task[task] = ctx.cfg.trials, rows
        safety[task] = {**safety_summary(rows, BASELINES),
                        "cia": log_safety(ctx.logs["cia"])}  # fmt: skip
        cls_reports[task] = ctx.cls_report
        times[task] = {
            k: round(v, 1) for k, v in {**ctx.times, "task_total_s": time.time() - t0}.items()
        }
        done = ti + 1
        eta = (time.time() - t_start) / done * (len(tasks) - done)
        say(f"[table1] {task} done in {time.time() - t0:.0f} s: "
            + ", ".join(f"{LABELS.get(m, m)} {v:.2f}" for m, v in ours[task].items()) + f" (ETA {eta:.0f} s)")  # fmt: skip
    name = "table1_quick" if args.quick else "table1"
    labels = {**LABELS, **{f"iteration_{i}": f"CIA-w/-{i}Iter" for i in range(1, 10)}}
    write_table(args.workdir / name, "Table I: comparison with baselines", methods, labels, ours,
                PAPER_TABLE_I, trials, {"wall_time_s": times, "total_s": round(time.time() - t_start, 1),
                                        "safety": safety, "cls_classifier": cls_reports,
                                        "per_trial": per_task, "quick": args.quick, "seed": args.seed})  # fmt: skip
    say(f"[table1] wrote {args.workdir / name}.json/.md/.png in {time.time() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
