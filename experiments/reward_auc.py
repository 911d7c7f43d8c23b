"""How well a run's reward ranks its own executions: per-trial ROC AUC and top-candidate success.

python -m experiments.reward_auc LOG.jsonl [LOG.jsonl ...]

For each `cia_jax.adapt.log.ExecutionLog` file (an `experiments.run` workdir's
`executions.jsonl`, or a table run's `baselines/*_plan_executions.jsonl`): the ROC AUC of the
recorded reward against the recorded success within each trial (averaged over the trials that
have both outcomes; 0.5 is chance), how often the best-rewarded TS-CEM candidate of a trial
succeeded, and the candidates' success rate. Executions refused by the safety checks (reward
None) are left out. Prints a Markdown table.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score


def reward_ranking(records: list[dict]) -> dict:
    """`{"auc", "auc_trials", "top_candidate_success", "trials_with_candidates",
    "candidate_success", "executions"}` of a list of execution records."""
    scored = [r for r in records if r.get("reward") is not None]
    aucs, top, with_cand = [], 0, 0
    for t in sorted({r["trial"] for r in scored}):
        rs = [r for r in scored if r["trial"] == t]
        y = [bool(r["success"]) for r in rs]
        if 0 < sum(y) < len(y):
            aucs.append(roc_auc_score(y, [r["reward"] for r in rs]))
        cand = [r for r in rs if r["kind"] == "candidate"]
        if cand:
            with_cand += 1
            top += bool(max(cand, key=lambda r: r["reward"])["success"])
    cand = [bool(r["success"]) for r in scored if r["kind"] == "candidate"]
    return {"auc": float(np.mean(aucs)) if aucs else float("nan"), "auc_trials": len(aucs),
            "top_candidate_success": top, "trials_with_candidates": with_cand,
            "candidate_success": float(np.mean(cand)) if cand else float("nan"),
            "executions": len(records)}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    paths = [Path(a) for a in (sys.argv[1:] if argv is None else argv)]
    if not paths:
        sys.stderr.write("usage: python -m experiments.reward_auc LOG.jsonl [LOG.jsonl ...]\n")
        return 2
    print(
        "| log | within-trial AUC (trials) | best-rewarded candidate succeeds | candidate success | executions |"
    )
    print("|---|---|---|---|---|")
    for p in paths:
        if not p.exists():
            sys.stderr.write(f"error: {p}: no such execution log\n")
            return 2
        recs = [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
        m = reward_ranking(recs)
        print(f"| {p} | {m['auc']:.2f} ({m['auc_trials']}) | {m['top_candidate_success']}/{m['trials_with_candidates']} "
              f"| {m['candidate_success']:.2f} | {m['executions']} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
