"""One full `python -m experiments.run` on a tiny config, killed with SIGKILL during
adaptation and restarted: it resumes, and its execution log has no duplicated and no lost
execution."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest


def _ids(path):
    ids = [json.loads(line)["id"] for line in path.read_text().splitlines() if line.strip()]
    return ids


def test_quick_run_killed_and_resumed(tmp_path):
    work = tmp_path / "work"
    cmd = [sys.executable, "-m", "experiments.run", "grasp", "--quick", "--trials", "1", "--workdir", str(work)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    log = work / "executions.jsonl"
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)
    t0 = time.time()
    try:
        while time.time() - t0 < 1200:
            if log.exists() and len(_ids(log)) >= 3:
                break
            if proc.poll() is not None:
                pytest.fail(f"run ended before adaptation (rc {proc.returncode}):\n{proc.stdout.read()[-3000:]}")
            time.sleep(0.5)
        else:
            pytest.fail("no execution recorded in 1200 s")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    before = _ids(log)
    assert not (work / "results.json").exists() or not json.loads((work / "results.json").read_text())["complete"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1200)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "resuming:" in r.stdout
    after = _ids(log)
    assert after[: len(before)] == before  # nothing rewritten
    assert len(after) == len(set(after))  # nothing executed twice
    res = json.loads((work / "results.json").read_text())
    assert res["task"] == "grasp" and res["trials"] == 1 and res["complete"]
    assert set(res["success_rate"]) == {"no_iteration", "iteration_1", "iteration_2"}
    expected = []
    cfg = res["config"]
    for row in res["per_trial"]:
        t = row["trial"]
        if row.get("rejected"):
            continue
        expected.append(f"t{t:03d}/init")
        for it in (1, 2):
            n = row[f"executed_{it}"]
            assert 0 <= n <= cfg["cem_executions"]
            expected += [f"t{t:03d}/i{it}/e{j:03d}" for j in range(n)]
            expected.append(f"t{t:03d}/i{it}/policy")
    assert sorted(after) == sorted(expected)  # nothing lost
    assert (work / "results.md").exists() and (work / "results.png").stat().st_size > 5000
