"""Table V of the paper in simulation: ablations of the Inversion-Interaction method.

python -m experiments.table5 [--tasks grasp,open_drawer,...] [--trials 30] [--quick] [--workdir DIR]
       [--seed 0]

Rows (`cia_jax.baselines.ablations`): CIA-w/o-inversion (TS-CEM from a random latent),
CIA-w/o-interactions (the inverted trajectory alone: the `no_iteration` row of the CIA run),
CIA-w/o-IAAformer (TS-CEM ranked by the CLS classifier's p(human)), CIA (2 iterations). The
paper reports Grasp and Open drawer; every task can be run. Same workdir layout, novel layouts,
simulated robot and reuse of learned artefacts and execution logs as `experiments.table1` (a
finished `table1` run shares its CIA executions with this one). Every run passes
`plan_dt = substeps * sim.model.TIMESTEP` to `TrialRunner`, exactly as
`experiments.pipeline.adapt_stage` does, so every variant's trajectories go through the same
feasibility filter (`cia_jax.adapt.feasible`) before the shared safety checks. Writes
`DIR/table5[_quick].json` (with each run's executions and safety rejections, and the CLS
classifier's held-out accuracy), `.md` and `.png` with the paper's numbers alongside.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from cia_jax.baselines import ablations
from experiments import table1
from experiments.workdir import WorkdirError

# Table V of the CIA paper, success rates (30 trials).
PAPER_TABLE_V = {
    "no_inversion": {"grasp": 0.27, "open_drawer": 0.17},
    "no_interactions": {"grasp": 0.43, "open_drawer": 0.37},
    "no_iaaformer": {"grasp": 0.37, "open_drawer": 0.43},
    "cia": {"grasp": 0.90, "open_drawer": 0.87},
}


def main(argv: list[str] | None = None) -> int:
    args, tasks = table1.parse_args(table1.parser("python -m experiments.table5", __doc__), argv)
    from experiments.run import enable_compilation_cache

    enable_compilation_cache()
    bcfg = table1.BaselineConfig.get(args.quick)
    t_start = time.time()
    ours, trials, per_task, times, safety, cls_reports = {}, {}, {}, {}, {}, {}
    for ti, task in enumerate(tasks):
        t0 = time.time()
        try:
            ctx = table1.learn(task, args, bcfg)
        except WorkdirError as e:  # another process writes this task's workdir
            print(f"error: {e}", file=sys.stderr)
            return 2
        iters = ctx.cfg.cem_iterations
        runs = {
            run: table1.run_cia(ctx, run)
            for run in dict.fromkeys(ablations.RUNS[v] for v in ablations.VARIANTS)
        }
        rows = []
        for t in range(ctx.cfg.trials):
            row = {"trial": t}
            for v in ablations.VARIANTS:
                r = runs[ablations.RUNS[v]][t]
                row[v] = ablations.row_value(v, r, iters)
                row[v + "_inversion_error_m"] = r.get("inversion_error_m")
            rows.append(row)
        ours[task] = {v: float(np.mean([r[v] for r in rows])) for v in ablations.VARIANTS}
        safety[task] = {run: table1.log_safety(path) for run, path in ctx.logs.items()}
        cls_reports[task] = ctx.cls_report
        trials[task], per_task[task] = ctx.cfg.trials, rows
        times[task] = {
            k: round(v, 1) for k, v in {**ctx.times, "task_total_s": time.time() - t0}.items()
        }
        eta = (time.time() - t_start) / (ti + 1) * (len(tasks) - ti - 1)
        table1.say(f"[table5] {task} done in {time.time() - t0:.0f} s: "
                   + ", ".join(f"{ablations.LABELS[v]} {x:.2f}" for v, x in ours[task].items()) + f" (ETA {eta:.0f} s)")  # fmt: skip
    name = "table5_quick" if args.quick else "table5"
    table1.write_table(args.workdir / name, "Table V: ablations of Inversion-Interaction", list(ablations.VARIANTS),
                       ablations.LABELS, ours, PAPER_TABLE_V, trials,
                       {"wall_time_s": times, "total_s": round(time.time() - t_start, 1), "safety": safety,
                        "cls_classifier": cls_reports, "per_trial": per_task,
                        "quick": args.quick, "seed": args.seed})  # fmt: skip
    table1.say(
        f"[table5] wrote {args.workdir / name}.json/.md/.png in {time.time() - t_start:.0f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
