"""Killed anywhere, resumed, the same results bit for bit.

A run is SIGKILLed (at a named point through `CIA_FAULT=point:count`, see `cia_jax.fault`, or by
a genuine timed external `kill -9`), then the same command is run again until it finishes; its
`results.json` rows and every record of `executions.jsonl` (wall times left out) must equal
those of an uninterrupted run.

- default suite: the tiny config (`tests.e2e.tiny_run`, `experiments.run` itself), one kill
  mid-append (a torn last line, as a power loss leaves it) after the learned checkpoints are
  in place, and the real-arm adapter with no controller (`--hardware realman` on a dead port):
  exit 2, one line, no traceback.
- slow: `experiments.run --quick --trials 2`, 10 seeded kill points covering the priors, both
  trainings, inversion, mid-TS-CEM, mid-execution, mid-append and 3 timed external kills.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

WALL_TIME_KEYS = ("seconds", "t_start", "t_end", "duration_s", "validate_s", "max_lag_s")


def _cmd(work, tiny=True, trials=None):
    module = ["tests.e2e.tiny_run", "grasp"] if tiny else ["experiments.run", "grasp", "--quick"]
    extra = ["--trials", str(trials)] if trials else []
    return [sys.executable, "-m", *module, "--workdir", str(work), *extra]


def _env(fault=None):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("CIA_FAULT", None)
    if fault:
        env["CIA_FAULT"] = fault
    return env


def _run(cmd, fault=None, timeout=1800):
    return subprocess.run(cmd, capture_output=True, text=True, env=_env(fault), timeout=timeout)


def _records(work):
    """Every execution record without its wall times, in log order."""
    out = []
    for line in (work / "executions.jsonl").read_text().splitlines():
        rec = json.loads(line)
        rec.pop("seconds", None)
        if isinstance(rec.get("info"), dict):
            rec["info"] = {k: v for k, v in rec["info"].items() if k not in WALL_TIME_KEYS}
        out.append(rec)
    return out


def _results(work):
    res = json.loads((work / "results.json").read_text())
    return {k: res[k] for k in ("trials", "complete", "success_rate", "per_trial", "config", "inversion_rejected")}


def _same_as_reference(ref, work):
    assert _results(work) == _results(ref)
    got, want = _records(work), _records(ref)
    assert [r["id"] for r in got] == [r["id"] for r in want]
    for a, b in zip(got, want, strict=True):
        assert a == b, f"execution {b['id']} differs after the resume"


def _kill_and_resume(ref, work, cmd, fault=None, after_s=None):
    """Runs `cmd` until the fault (or `after_s` seconds, then SIGKILL), then resumes it to the
    end; returns the resume's stderr."""
    if fault is not None:
        r = _run(cmd, fault)
        assert r.returncode == -signal.SIGKILL, f"{fault}: rc {r.returncode}\n{r.stderr[-3000:]}"
    else:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env())
        try:
            p.wait(timeout=after_s)
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL)
            p.wait()
    r = _run(cmd)
    assert r.returncode == 0, f"resume after {fault or after_s}: rc {r.returncode}\n{r.stderr[-3000:]}"
    _same_as_reference(ref, work)
    return r.stderr


@pytest.fixture(scope="module")
def tiny_reference(tmp_path_factory):
    work = tmp_path_factory.mktemp("crash") / "ref"
    r = _run(_cmd(work))
    assert r.returncode == 0, r.stderr[-3000:]
    return work


def test_killed_mid_append_resumes_to_the_same_records(tiny_reference, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    for name in ("config.json", "iaa", "trajgan"):  # the learned checkpoints the kill would leave
        src = tiny_reference / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, work / name)
    r = _run(_cmd(work), "append:3")
    assert r.returncode == -signal.SIGKILL, r.stderr[-3000:]
    torn = (work / "executions.jsonl").read_bytes()
    assert torn.count(b"\n") == 2 and not torn.endswith(b"\n")  # two records and half of the third
    assert not (work / "results.json").exists()
    r = _run(_cmd(work))
    assert r.returncode == 0, r.stderr[-3000:]
    err = r.stderr
    whole = torn[: torn.rindex(b"\n") + 1]
    assert (
        f"warning: {work / 'executions.jsonl'}: line 3 is a torn record (no newline, "
        f"{len(torn) - len(whole)} bytes); moved to executions.jsonl.torn-{len(whole)}, its execution "
        f"runs again"
    ) in err.splitlines()
    assert (work / "executions.jsonl").read_bytes().startswith(whole)  # nothing rewritten
    _same_as_reference(tiny_reference, work)


def test_unreachable_controller_exits_2_with_one_line_and_the_log_intact(tiny_reference, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(tiny_reference, work)
    (work / ".lock").unlink()
    log_before = (work / "executions.jsonl").read_bytes()
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = _cmd(work) + ["--hardware", "realman", "--robot-ip", "127.0.0.1", "--robot-port", str(port)]
    r = _run(cmd)
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert errors == [
        f"error: RealmanRM65: cannot connect to 127.0.0.1:{port} (rm_create_robot_arm returned handle -1); "
        f"the log is intact: run the same command again once the arm is back"
    ]
    assert (work / "executions.jsonl").read_bytes() == log_before


@pytest.mark.slow
def test_quick_run_killed_at_10_seeded_points_gives_the_uninterrupted_records(tmp_path):
    """`--quick --trials 2`: the uninterrupted run, then 10 kills, each resumed to the end on
    a fresh workdir. Kill points: one per named stage at a seeded pass (counts within what a
    quick run passes: 12 IAAformer epochs, 6 TrajGAN chunks, 2 inversions, 4 TS-CEM
    iterations, 30 executions) and 3 timed external SIGKILLs at seeded instants."""
    ref = tmp_path / "ref"
    t0 = time.monotonic()
    r = _run(_cmd(ref, tiny=False, trials=2))
    assert r.returncode == 0, r.stderr[-3000:]
    duration = time.monotonic() - t0
    rng = np.random.default_rng(19)
    faults = [
        "priors:1",
        f"iaa_epoch:{rng.integers(1, 13)}",
        f"gan_chunk:{rng.integers(1, 7)}",
        f"inversion:{rng.integers(1, 3)}",
        f"tscem:{rng.integers(1, 5)}",
        f"execution:{rng.integers(1, 31)}",
        f"append:{rng.integers(1, 31)}",
    ]
    instants = sorted(float(x) for x in rng.uniform(0.1, 0.9, 3) * duration)
    for n, point in enumerate(faults + instants):
        work = tmp_path / f"kill{n}"
        if isinstance(point, str):
            _kill_and_resume(ref, work, _cmd(work, tiny=False, trials=2), fault=point)
        else:
            _kill_and_resume(ref, work, _cmd(work, tiny=False, trials=2), after_s=point)
