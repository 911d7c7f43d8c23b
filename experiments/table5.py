"""Table V of the paper in simulation: ablations of the Inversion-Interaction method.

python -m experiments.table5 [--tasks grasp,open_drawer,...] [--trials 30] [--quick] [--workdir DIR]
       [--seed 0]

Rows (`cia_jax.baselines.ablations`): CIA-w/o-inversion (TS-CEM from a random latent),
CIA-w/o-interactions (the inverted trajectory alone: the `no_iteration` row of the CIA run),
CIA-w/o-IAAformer (TS-CEM ranked by the CLS classifier's p(human)), CIA (2 iterations). The
paper reports Grasp and Open drawer; every task can be run. Same workdir layout, novel layouts,
simulated robot and reuse of learned artefacts and execution logs as `experiments.table1` (a
finished `table1` run shares its CIA executions with this one). Every run goes through the one
trial runner `experiments.trials.run_trials`, as `experiments.run`'s adapt stage does
(`plan_dt = substeps * sim.model.TIMESTEP`), so every variant's trajectories go through the same
feasibility filter (`cia_jax.adapt.feasible`) before the shared safety checks. Writes
`DIR/table5[_quick].json` (with each run's executions and safety rejections, and the CLS
classifier's held-out accuracy), `.md` and `.png` with the paper's numbers alongside.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from cia_jax.baselines import ablations
from experiments import table1, tables
from experiments.workdir import WorkdirError

# Table V of the CIA paper, success rates (30 trials).
PAPER_TABLE_V = {
    "no_inversion": {"grasp": 0.27, "open_drawer": 0.17},
    "no_interactions": {"grasp": 0.43, "open_drawer": 0.37},
    "no_iaaformer": {"grasp": 0.37, "open_drawer": 0.43},
    "cia": {"grasp": 0.90, "open_drawer": 0.87},
}


def main(argv: list[str] | None = None) -> int:
    args, tasks = tables.parse_args(tables.parser("python -m experiments.table5", __doc__), argv)
    return run(tables.task_configs(args, tasks), args.workdir)


def run(task_cfgs: list, workdir: Path) -> int:
    """Table V over the tasks of `task_cfgs` (one `RunConfig` each), in `workdir/TASK`."""
    from experiments.pipeline import enable_compilation_cache

    enable_compilation_cache()
    t_start = time.time()
    ours, trials, per_task, times, safety, cls_reports = {}, {}, {}, {}, {}, {}
    for ti, cfg in enumerate(task_cfgs):
        t0, task = time.time(), cfg.task
        try:
            ctx = tables.learn(cfg, workdir)
        except WorkdirError as e:  # another process writes this task's workdir
            print(f"error: {e}", file=sys.stderr)
            return 2
        runs = {}
        for run_name in dict.fromkeys(ablations.RUNS[v] for v in ablations.VARIANTS):
            cls_fitness = None
            if run_name == "no_iaaformer":  # ranked by the CLS classifier's p(human)
                table1.prepare_sources(ctx, ("cls",))
                cls_fitness = ctx.sources["cls"].fitness
            runs[run_name] = tables.run_cia(ctx, run_name, cls_fitness)
        rows = []
        for t in range(cfg.trials):
            row = {"trial": t}
            for v in ablations.VARIANTS:
                r = runs[ablations.RUNS[v]][t]
                row[v] = ablations.row_value(v, r, cfg.adapt.iterations)
                row[v + "_inversion_error_m"] = r.get("inversion_error_m")
            rows.append(row)
        ours[task] = {v: float(np.mean([r[v] for r in rows])) for v in ablations.VARIANTS}
        safety[task] = {run: tables.log_safety(path) for run, path in ctx.logs.items()}
        cls_reports[task] = ctx.cls_report
        trials[task], per_task[task] = cfg.trials, rows
        times[task] = {
            k: round(v, 1) for k, v in {**ctx.times, "task_total_s": time.time() - t0}.items()
        }
        eta = (time.time() - t_start) / (ti + 1) * (len(task_cfgs) - ti - 1)
        tables.say(
            f"[table5] {task} done in {time.time() - t0:.0f} s: "
            + ", ".join(f"{ablations.LABELS[v]} {x:.2f}" for v, x in ours[task].items())
            + f" (ETA {eta:.0f} s)"
        )
    quick, seed = task_cfgs[0].quick, task_cfgs[0].seed
    name = "table5_quick" if quick else "table5"
    tables.write_table(
        workdir / name,
        "Table V: ablations of Inversion-Interaction",
        list(ablations.VARIANTS),
        ablations.LABELS,
        ours,
        PAPER_TABLE_V,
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
    tables.say(f"[table5] wrote {workdir / name}.json/.md/.png in {time.time() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
