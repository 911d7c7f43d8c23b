"""`experiments.rescore` on the tiny reference run: the default reward recomputed from the logged
priors equals the logged reward, the other scores follow their definitions, `--seeds` scores by
an IAAformer of another seed and the ensemble without touching the run's files, and a workdir
that has not finished is refused with one line."""

import hashlib
import json
import shutil
import sys

import numpy as np

from experiments.reward_auc import reward_ranking
from tests.e2e.test_crash_resume import _records, _run


def _digests(work):
    return {
        str(p.relative_to(work)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(work.rglob("*"))
        if p.is_file() and "rescore" not in p.relative_to(work).parts
    }


def test_rescore_recomputes_the_logged_reward(tiny_reference, tmp_path):
    work = tmp_path / "run"
    shutil.copytree(tiny_reference, work)
    before = _digests(work)
    out = tmp_path / "scores.json"
    cmd = [
        sys.executable,
        "-m",
        "experiments.rescore",
        str(work),
        "--seeds",
        "1",
        "--out",
        str(out),
    ]
    r = _run(cmd)
    assert r.returncode == 0, r.stderr[-3000:]
    assert _digests(work) == before  # the run's own files, byte for byte
    assert (work / "rescore" / "iaa_seed1" / "ckpt").is_dir()
    (row,) = json.loads(out.read_text())
    logged = [rec for rec in _records(work) if rec.get("reward") is not None]
    ex = {e["id"]: e for e in row["executions"]}
    assert sorted(ex) == sorted(rec["id"] for rec in logged) and len(ex) >= 5
    assert row["max_recompute_error"] < 1e-3
    for rec in logged:
        e = ex[rec["id"]]
        assert e["recorded"] == rec["reward"] and e["success"] == rec["success"]
        assert abs(e["outcome"] - rec["reward"]) < 1e-3  # the run's reward (the default)
        assert abs(e["human_to_robot"] - (2 * e["two_sided"] - e["one_sided"])) < 1e-6
        box = np.asarray(rec["priors"]["object_box"], np.float64)
        assert e["object_change"] == float(np.abs(box[-1] - box[0]).sum())
        assert e["outcome_ensemble"] == float(np.mean([e["outcome"], e["outcome_seed1"]]))
    assert any(abs(e["outcome_seed1"] - e["outcome"]) > 1e-4 for e in ex.values())
    want = reward_ranking(logged)  # NaN AUC (a trial of one outcome) is null in the JSON
    want["auc"] = None if np.isnan(want["auc"]) else want["auc"]
    assert row["scores"]["recorded"] == want
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(f"| {work} |")]
    assert [ln.split(" | ")[2] for ln in lines] == [
        "recorded",
        "outcome",
        "two_sided",
        "one_sided",
        "human_to_robot",
        "outcome_all_demos",
        "two_sided_all_demos",
        "object_change",
        "outcome_seed1",
        "outcome_ensemble",
    ]
    (work / "results.json").unlink()
    r = _run([sys.executable, "-m", "experiments.rescore", str(work)])
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == (
        f"error: {work}: no results.json (rescore reads a finished experiments.run workdir)"
    )
