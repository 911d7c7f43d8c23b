"""A finished run's executions scored again by other rewards, and how well each ranks them.

python -m experiments.rescore WORKDIR [WORKDIR ...] [--data DIR] [--seeds K] [--out FILE.json]

For each `experiments.run` workdir (its `config.json`, the trained IAAformer in `iaa/`, the
execution log `executions.jsonl`, `results.json` of a finished run) the human demonstrations
are made again as the run made them (the config's synthetic stream, or `--data` for a run on
recorded priors), every scored execution's logged robot priors are embedded again (on the run's clock:
resampled to the human fps with `align.frame_rate` "human"), and each
execution is scored, against the demonstrations its trial drew (the trial's reward key,
`experiments.video.reward_key`), by:

- `recorded`: the reward in the log;
- the run's own reward (`adapt.reward` of its config) recomputed; it equals `recorded` up to
  the log's rounding of the priors to 5 decimals (the largest difference is reported:
  `max_recompute_error`);
- `outcome`, `two_sided`: the rewards of those distances (`adapt.reward.DISTANCES`);
- `one_sided`: the paper's Eq. reward (robot -> human);
- `human_to_robot`: the coverage direction alone (`2 two_sided - one_sided`);
- `two_sided_all_demos`, `outcome_all_demos`: against every demonstration instead of the
  trial's draw;
- `object_change`: no learning and no reward of the method, a diagnostic of what the
  observation holds: the L1 change of the robot's object box from its first to its last
  frame (larger ranks higher);
- with `--seeds K`: `R_seed1` ... `R_seedK` (`R` the run's reward, e.g. `outcome_seed1`), the
  run's reward by an IAAformer trained again on the same videos and config from another seed
  (`WORKDIR/rescore/iaa_seedk`, resumed if there), and `R_ensemble`, the mean of the K + 1
  rewards: how much of the ranking is the training seed.

Reported per workdir and score: the ROC AUC against the recorded success within each trial
(the mean over the trials with both outcomes, as `experiments.reward_auc` reports a log) and
how often the best-scored TS-CEM candidate of a trial succeeded. A Markdown table on stdout;
`--out` also writes every execution's scores as JSON (an AUC without a trial of both outcomes
is `null` there, `nan` in the table). Nothing is executed, and nothing of the run is
written (only `--seeds` trains, under `WORKDIR/rescore/`): a workdir without `results.json`
(a run that has not finished its learning stages) is refused.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from experiments.reward_auc import reward_ranking

SCORES = (
    "recorded",
    "outcome",
    "two_sided",
    "one_sided",
    "human_to_robot",
    "outcome_all_demos",
    "two_sided_all_demos",
    "object_change",
)


def rescore(workdir: Path, data: Path | None = None, n_seeds: int = 0) -> dict:
    """`{"workdir", "task", "max_recompute_error", "scores": {name: reward_ranking},
    "executions": [{"id", "trial", "kind", "success", name: score...}]}` of one workdir."""
    from cia_jax.adapt.evaluate import unwrap_rotations
    from cia_jax.adapt.reward import alignment_fitness, embed_batch
    from cia_jax.align import peers
    from cia_jax.align import train as align_train
    from cia_jax.priors.format import pad_batch, priors_from_arrays
    from experiments import configs, pipeline, video
    from experiments.workdir import check_stage_config

    workdir = Path(workdir)
    for name in ("config.json", "results.json", "executions.jsonl", "iaa/ckpt"):
        if not (workdir / name).exists():
            raise FileNotFoundError(
                f"{workdir}: no {name} (rescore reads a finished experiments.run workdir)"
            )
    cfg = configs.from_dict(
        json.loads((workdir / "config.json").read_text()), str(workdir / "config.json")
    )
    priors, _ = pipeline.load_or_generate_priors(cfg, data)
    aligned = pipeline.align_priors(cfg, priors)
    humans = pad_batch(aligned)
    acfg = pipeline.iaaformer_config(cfg)  # a seed offset changes the seed, not the model
    mcfg = peers.get_method(acfg.method).model_config(acfg.model)
    models = []  # (params, human embeddings): the run's own IAAformer, then seeds +1 .. +K
    for k in range(n_seeds + 1):
        acfg = pipeline.iaaformer_config(cfg, seed_offset=k)
        where = workdir / "iaa" if k == 0 else workdir / "rescore" / f"iaa_seed{k}"
        check_stage_config(where / "config.json", acfg.to_dict(), f"IAAformer seed+{k}")
        p_k = align_train.train(acfg, where, aligned).params  # the run's own: restored only
        models.append((p_k, embed_batch(p_k, humans, mcfg)))
    (params, z_h), m_h = models[0], humans.mask
    rate = pipeline.reward_resample(cfg)  # the run's clock for the robot's executions
    n_all = int(z_h.shape[0])
    lines = (workdir / "executions.jsonl").read_text().splitlines()
    recs = [r for r in (json.loads(x) for x in lines if x.strip()) if r.get("reward") is not None]
    out, err = [], 0.0
    for trial in sorted({r["trial"] for r in recs}):
        rs = [r for r in recs if r["trial"] == trial]
        robot = [
            priors_from_arrays(
                {k: np.asarray(v, np.float32) for k, v in r["priors"].items()},
                f"{workdir / 'executions.jsonl'}: execution {r['id']}",
            )
            for r in rs
        ]
        batch = unwrap_rotations(pad_batch(robot))
        key = video.reward_key(cfg.seed, trial)

        def fit(n_demos, distance, p=params, z=z_h, b=batch, k=key):
            return np.asarray(alignment_fitness(p, b, z, m_h, k, mcfg, n_demos, distance, rate))

        n_d = cfg.adapt.reward_demos
        outcome, two, one = fit(n_d, "outcome"), fit(n_d, "two_sided"), fit(n_d, "one_sided")
        own = {"outcome": outcome, "two_sided": two, "one_sided": one}[cfg.adapt.reward]
        other = [fit(n_d, cfg.adapt.reward, p, z) for p, z in models[1:]]
        every, every_outcome = fit(n_all, "two_sided"), fit(n_all, "outcome")
        for n, r in enumerate(rs):
            box = np.asarray(r["priors"]["object_box"], np.float64)
            row = {
                "id": r["id"],
                "trial": trial,
                "kind": r["kind"],
                "success": bool(r["success"]),
                "recorded": float(r["reward"]),
                "outcome": float(outcome[n]),
                "two_sided": float(two[n]),
                "one_sided": float(one[n]),
                "human_to_robot": float(2 * two[n] - one[n]),
                "outcome_all_demos": float(every_outcome[n]),
                "two_sided_all_demos": float(every[n]),
                "object_change": float(np.abs(box[-1] - box[0]).sum()),
            }
            if other:
                rw = cfg.adapt.reward
                row.update({f"{rw}_seed{k + 1}": float(o[n]) for k, o in enumerate(other)})
                row[f"{rw}_ensemble"] = float(np.mean([row[rw]] + [float(o[n]) for o in other]))
            err = max(err, abs(float(own[n]) - row["recorded"]))
            out.append(row)
    names = SCORES
    if n_seeds:
        rw = cfg.adapt.reward
        names += (*(f"{rw}_seed{k}" for k in range(1, n_seeds + 1)), f"{rw}_ensemble")
    scores = {s: reward_ranking([{**r, "reward": r[s]} for r in out]) for s in names}
    return {
        "workdir": str(workdir),
        "task": cfg.task,
        "max_recompute_error": err,
        "scores": scores,
        "executions": out,
    }


def markdown(rows: list[dict]) -> str:
    """One line per workdir and score: within-trial AUC (trials), best-scored candidate."""
    lines = [
        "| workdir | task | score | within-trial AUC (trials) | best-scored candidate succeeds |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        for s, m in row["scores"].items():
            lines.append(
                f"| {row['workdir']} | {row['task']} | {s} | {m['auc']:.2f} ({m['auc_trials']}) "
                f"| {m['top_candidate_success']}/{m['trials_with_candidates']} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.rescore", description=__doc__.split("\n")[0]
    )
    ap.add_argument("workdirs", nargs="+", type=Path)
    ap.add_argument("--data", type=Path, default=None, help="the priors folder the runs used")
    ap.add_argument(
        "--seeds",
        type=int,
        default=0,
        help="also train K IAAformers from other seeds (under WORKDIR/rescore/) and score by each "
        "and by their ensemble",
    )
    ap.add_argument("--out", type=Path, default=None, help="JSON with every execution's scores")
    args = ap.parse_args(argv)
    if args.seeds < 0:
        ap.error(f"--seeds must be >= 0, got {args.seeds}")
    from experiments.workdir import WorkdirError

    pipeline_cache()
    rows = []
    for w in args.workdirs:
        try:
            rows.append(rescore(w, args.data, args.seeds))
        except (FileNotFoundError, ValueError, WorkdirError) as e:  # one line each
            sys.stderr.write(f"error: {e}\n")
            return 2
        print(
            f"[rescore] {w}: {len(rows[-1]['executions'])} executions, the run's reward recomputed "
            f"within {rows[-1]['max_recompute_error']:.1e} of the log",
            file=sys.stderr,
        )
    if args.out is not None:  # NaN (no trial with both outcomes) as null: strict JSON
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text(json.dumps(_nan_to_none(rows), indent=1, allow_nan=False))
        tmp.replace(args.out)
    print(markdown(rows), end="")
    return 0


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_to_none(v) for v in x]
    return None if isinstance(x, float) and x != x else x


def pipeline_cache() -> None:
    from experiments import pipeline

    pipeline.enable_compilation_cache()


if __name__ == "__main__":
    sys.exit(main())
