"""The one trial runner: `run_trials(config, learned, adapter, log_path)` adapts to `trials`
novel layouts, for `experiments.run`'s adapt stage, `experiments.table1`'s CIA rows and
`experiments.table5`'s ablations alike.

It builds, from the config alone, what every caller needs the same way: the candidates'
batched simulator (`simulate`, MJX or MuJoCo C per `config.sim.rollouts`), the
`cia_jax.adapt.host.TrialRunner` (with the feasible-plan period `plan_dt`, and an ablation's
options from `cia_jax.baselines.ablations.runner_options`), the novel-layout stream and the
adaptation key (`cia_jax.seeds`), the execution log (a resumed run reads its recorded
executions back), and the per-trial progress line with its ETA.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from cia_jax import seeds


def novel_layout(cfg, trial: int):
    """The evaluation layout of `trial` (stream "novel_layouts": no demonstration uses it)."""
    from cia_jax.sim import scenes

    return scenes.sample_layout(cfg.task, seeds.stream_key(cfg.seed, "novel_layouts", trial))


def plan_dt(cfg) -> float:
    """Seconds per trajectory row: the feasible plans' control period (`TrialRunner(plan_dt)`)."""
    from cia_jax.sim import model as sim_model

    return cfg.sim.substeps * sim_model.TIMESTEP


def rollouts_kind(cfg) -> str:
    """Where the candidates are rolled out: "mjx" or "c" (`config.sim.rollouts`, "auto" resolved)."""
    from cia_jax.sim.rollout import default_rollouts

    return default_rollouts() if cfg.sim.rollouts == "auto" else cfg.sim.rollouts


def trials_together(cfg) -> bool:
    """Whether the trials advance together (`config.sim.trials_together`, "auto" resolved: on
    with an accelerator and the simulated robot; never on a real arm)."""
    mode = cfg.sim.trials_together
    if cfg.hardware.kind != "sim":
        return False
    if mode == "auto":
        return rollouts_kind(cfg) == "mjx" and jax.default_backend() != "cpu"
    return mode == "on"


def make_simulate(cfg) -> Callable:
    """`fn(layouts [B], trajs [B, steps, 7], starts [B, 6] | None) -> (Priors, success)`, the
    batched rollout `TrialRunner` ranks candidates with."""
    from cia_jax.sim.rollout import make_batched_simulator

    batched = make_batched_simulator(
        cfg.task, cfg.gan.traj_steps, cfg.sim.substeps, rollouts_kind(cfg)
    )

    def simulate(layouts, trajs, starts=None, segments=None):
        res = batched(layouts, trajs, starts, segments=segments)
        return res.priors, res.success

    return simulate


def run_trials(
    cfg,
    learned,
    adapter,
    log_path: Path,
    *,
    run: str = "cia",
    cls_fitness=None,
    label: str = "[adapt]",
    say: Callable[[str], None] = print,
    progress: Callable[[str], None] | None = None,
    on_trial=None,
) -> dict:
    """Every trial of `cfg` on `adapter` (entered here); the per-trial rows.

    Args:
      cfg: the `RunConfig`.
      learned: the learning phase's `cia_jax.adapt.host.Learned`.
      adapter: the robot adapter the elites execute on (a context manager).
      log_path: the execution log (`ExecutionLog`; resumed if it holds records).
      run: "cia", or an ablation run of `cia_jax.baselines.ablations` ("no_inversion",
        "no_iaaformer", the latter with `cls_fitness`).
      label: the start of the per-trial progress line.
      say: where this function's lines go; `progress`: the `TrialRunner`'s (default `say`).
      on_trial: `fn(partial)` after every trial but the last, with the dict returned at the end.

    Returns:
      `{"rows": [per-trial dict], "row_names", "adapt_s", "rollouts"}`.
    """
    from cia_jax.adapt.host import TrialRunner
    from cia_jax.adapt.log import ExecutionLog
    from cia_jax.baselines.ablations import runner_options
    from cia_jax.priors.synthetic import contact_tcp

    kind = rollouts_kind(cfg)
    say(
        f"{label} candidates are rolled out in {'MJX (batched)' if kind == 'mjx' else 'MuJoCo C'}"
        f" on {jax.default_backend()}"
    )
    simulate = make_simulate(cfg)
    log = ExecutionLog(log_path)
    if len(log):
        say(f"{label} resuming: {len(log)} executions already recorded in {log.path}")
    options = runner_options(run, cls_fitness, int(learned.directions.shape[1]))
    runner = TrialRunner(
        cfg.task,
        learned,
        cfg.adapt,
        simulate,
        adapter,
        lambda lay: contact_tcp(cfg.task, lay),
        log,
        progress or say,
        plan_dt=plan_dt(cfg),
        **options,
    )
    key = seeds.stream_key(cfg.seed, "adapt")
    rows, t0 = [], time.time()

    def result() -> dict:
        return {
            "rows": rows,
            "row_names": runner.row_names(),
            "adapt_s": time.time() - t0,
            "rollouts": kind,
        }

    with adapter:
        if trials_together(cfg):
            say(f"{label} {cfg.trials} trials advance together")
            rows.extend(
                runner.run_together([(t, novel_layout(cfg, t)) for t in range(cfg.trials)], key)
            )
            rates = {k: np.mean([r[k] for r in rows]) for k in runner.row_names()}
            say(
                f"{label} trials {cfg.trials}/{cfg.trials}: "
                + ", ".join(f"{k} {v:.2f}" for k, v in rates.items())
            )
            return result()
        for trial in range(cfg.trials):
            rows.append(runner.run_trial(trial, novel_layout(cfg, trial), key))
            done = trial + 1
            eta = (time.time() - t0) / done * (cfg.trials - done)
            rates = {k: np.mean([r[k] for r in rows]) for k in runner.row_names()}
            say(
                f"{label} trial {done}/{cfg.trials}: "
                + ", ".join(f"{k} {v:.2f}" for k, v in rates.items())
                + f" (ETA {eta:.0f} s)"
            )
            if on_trial is not None and done < cfg.trials:
                on_trial(result())
    return result()


__all__ = [
    "run_trials",
    "novel_layout",
    "plan_dt",
    "rollouts_kind",
    "trials_together",
    "make_simulate",
]
