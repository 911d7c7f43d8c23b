"""What `experiments.table1` and `experiments.table5` share: the flags (a list of tasks, each
a `RunConfig`), the per-task learning (`learn`, the `experiments.run` workdir layout), the CIA
and ablation rows (`run_cia`, through the one trial runner `experiments.trials.run_trials`),
the safety summaries and the table files (`write_table`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from cia_jax.tasks import TASKS
from experiments import configs
from experiments.workdir import differing_keys, lock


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
    ap.add_argument(
        "--seed", type=int, default=None, help="root seed of every random stream (default 0)"
    )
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


def task_configs(args: argparse.Namespace, tasks: list[str]) -> list:
    """One `RunConfig` per task: `get_config(task, --quick)` with `--seed` and `--trials`."""
    flags = {k: v for k, v in (("seed", args.seed), ("trials", args.trials)) if v is not None}
    return [dataclasses.replace(configs.get_config(t, args.quick), **flags) for t in tasks]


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
            return BaselineConfig(
                BCConfig(steps=500),
                CQLConfig(hidden=(64, 64), steps=500),
                DatasetConfig(layouts=2, per_layout=6),
                ClassifierConfig(steps=300),
            )
        return BaselineConfig(BCConfig(), CQLConfig(), DatasetConfig(), ClassifierConfig())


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


def learn(cfg, workdir: Path) -> Context:
    """Priors and the learning stage of `cfg` in `workdir / cfg.task` (reusing the checkpoints of
    an `experiments.run` there; `BaselineConfig.get(cfg.quick)` for the baselines)."""
    from cia_jax.priors.synthetic import contact_tcp
    from experiments import pipeline

    task, workdir = cfg.task, Path(workdir) / cfg.task
    lock(workdir)  # one writer per workdir (held until the process ends)
    t0 = time.time()
    priors, source = pipeline.load_or_generate_priors(cfg, None)
    say(f"[{task}] priors: {source}")
    learned, times = pipeline.learn_stage(cfg, priors, workdir)
    times = {"priors_and_learn_s": time.time() - t0, **times}
    bcfg = BaselineConfig.get(cfg.quick)
    return Context(cfg, bcfg, workdir, priors, learned, lambda lay: contact_tcp(task, lay), times)


def pipeline_rows(ctx: Context):
    """The per-trial rows of a finished `experiments.run` of this exact config, else None."""
    path = ctx.workdir / "results.json"
    if not path.exists():
        return None
    res = json.loads(path.read_text())
    same = not differing_keys(res.get("config", {}), configs.to_dict(ctx.cfg))
    if (
        res.get("complete")
        and same
        and res.get("hardware") == "sim"
        and len(res["per_trial"]) >= ctx.cfg.trials
    ):
        return res["per_trial"][: ctx.cfg.trials]
    return None


def run_cia(ctx: Context, run: str = "cia", cls_fitness=None) -> list[dict]:
    """Trial rows of CIA or of an ablation run ("no_inversion", "no_iaaformer" with the CLS
    classifier's `cls_fitness`) on the novel layouts, on a `SimRobot`, with an execution log
    `baselines/{run}_plan_executions.jsonl` (resumed if present); CIA's rows are those of a
    finished `experiments.run` of the same config when there is one."""
    from experiments.pipeline import make_adapter
    from experiments.trials import run_trials

    cfg = ctx.cfg
    if run == "cia":
        rows = pipeline_rows(ctx)
        if rows is not None:
            say(f"[{cfg.task}] CIA: reusing {len(rows)} trials of {ctx.workdir / 'results.json'}")
            ctx.logs[run] = ctx.workdir / "executions.jsonl"
            return rows
    # "_plan": executions of feasible plans (a log of an older, unfiltered run is not replayed)
    ctx.logs[run] = ctx.workdir / "baselines" / f"{run}_plan_executions.jsonl"
    robot = make_adapter(cfg)  # the tables' configs are "sim": the SimRobot of experiments.run
    res = run_trials(
        cfg,
        ctx.learned,
        robot,
        ctx.logs[run],
        run=run,
        cls_fitness=cls_fitness,
        label=f"[{cfg.task}] {run}",
        say=say,
        progress=lambda s: say(f"[{cfg.task}] {s.strip()}"),
    )
    ctx.times[f"{run}_s"] = res["adapt_s"]
    return res["rows"]


def write_table(
    path: Path,
    title: str,
    methods: list[str],
    labels: dict,
    ours: dict,
    paper: dict,
    trials: dict,
    extra: dict,
) -> None:
    """`path.{json,md,png}`: our success rates beside the paper's, methods x tasks (a task's
    column title is its `Task.label`)."""
    columns = {t: TASKS[t].label for t in ours}
    tasks = list(ours)
    out = {"title": title, "trials": trials, "success_rate": ours, "paper": paper, **extra}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, path.with_suffix(".json"))
    md = [
        f"# {title}",
        "",
        "Success rate in simulation (paper's real-robot number in parentheses).",
        "",
        "| Method | " + " | ".join(columns[t] for t in tasks) + " |",
        "|---" * (len(tasks) + 1) + "|",
    ]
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
        ax.set(ylim=(0, 1), title=f"{columns[t]} ({trials[t]} trials)")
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
        out[n] = {
            "trials": len(rows),
            "raw_unsafe": len(raw),
            "raw_reasons": count(raw),
            "plan_rejected": len(rej),
            "plan_reasons": count(rej),
            "max_plan_shift_m": max(float(r.get(n + "_plan_shift_m", 0.0)) for r in rows),
        }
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
