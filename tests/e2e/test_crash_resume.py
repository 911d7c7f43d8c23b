"""Killed anywhere, resumed, the same results bit for bit.

A run is SIGKILLed (at a named point through `CIA_FAULT=point:count`, see `cia_jax.fault`, or by
a genuine timed external `kill -9`), then the same command is run again until it finishes; its
`results.json` rows and every record of `executions.jsonl` (wall times left out) must equal
those of an uninterrupted run.

- default suite: the tiny config (`tests.e2e.tiny_run`, `experiments.run` itself), one kill
  mid-append (a torn last line, as a power loss leaves it) after the learned checkpoints are
  in place.
- slow: the real-arm adapter with no controller (`--hardware realman` on a dead port, after the
  tiny learning stage): exit 2, one line, no traceback (`tests/test_run_cli.py` checks the
  same exit in-process, in the default suite).
- slow: `experiments.run --quick --trials 2` killed at 10 seeded points in turn (the priors,
  both trainings, inversion, mid-TS-CEM, mid-execution, mid-append, 3 timed external kills),
  each resumed by the next run.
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


def _records(work, whole_lines=False):
    """Every execution record without its wall times, in log order (`whole_lines`: only the
    lines that end with a newline, i.e. not a torn last one)."""
    out = []
    lines = (work / "executions.jsonl").read_text().split("\n")
    for line in lines[:-1] if whole_lines else [ln for ln in lines if ln.strip()]:
        rec = json.loads(line)
        rec.pop("seconds", None)
        if isinstance(rec.get("info"), dict):
            rec["info"] = {k: v for k, v in rec["info"].items() if k not in WALL_TIME_KEYS}
        out.append(rec)
    return out


def _results(work):
    res = json.loads((work / "results.json").read_text())
    return {
        k: res[k]
        for k in ("trials", "complete", "success_rate", "per_trial", "config", "inversion_rejected")
    }


def _same_as_reference(ref, work):
    assert _results(work) == _results(ref)
    got, want = _records(work), _records(ref)
    assert [r["id"] for r in got] == [r["id"] for r in want]
    for a, b in zip(got, want, strict=True):
        assert a == b, f"execution {b['id']} differs after the resume"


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
    assert (work / "results.md").exists() and (work / "results.png").stat().st_size > 5000


@pytest.mark.slow
def test_unreachable_controller_exits_2_with_one_line_and_the_log_intact(tiny_reference, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(tiny_reference, work)
    (work / ".lock").unlink()
    log_before = (work / "executions.jsonl").read_bytes()
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [
        *_cmd(work),
        "--hardware",
        "realman",
        "--robot-ip",
        "127.0.0.1",
        "--robot-port",
        str(port),
    ]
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
    """`--quick --trials 2`: the uninterrupted run, then one workdir killed 10 times, each kill
    resumed by the next run of the same command, the last to the end. After every kill the log's
    whole lines are the uninterrupted run's first records; at the end, every record and row is
    the same. Kill points, in pipeline order, each at a seeded pass within what the run has left:
    after the priors, an IAAformer epoch (of 12), a TrajGAN chunk (of 6), after an inversion,
    after a TS-CEM ranking, after an execution, mid-append (half a line written), then 3 genuine
    external `kill -9` at seeded instants of a resumed run (a kill that lands after the run has
    finished kills nothing; how many landed is printed)."""
    ref, work = tmp_path / "ref", tmp_path / "work"
    t0 = time.monotonic()
    r = _run(_cmd(ref, tiny=False, trials=2))
    assert r.returncode == 0, r.stderr[-3000:]
    print(f"uninterrupted run: {time.monotonic() - t0:.0f} s")
    want = _records(ref)
    rng = np.random.default_rng(19)
    points = [
        "priors:1",
        f"iaa_epoch:{rng.integers(1, 13)}",
        f"gan_chunk:{rng.integers(1, 7)}",
        "inversion:1",
        f"tscem:{rng.integers(1, 3)}",
        f"execution:{rng.integers(1, 6)}",
        f"append:{rng.integers(1, 4)}",
    ] + [float(x) for x in rng.uniform(20.0, 120.0, 3)]
    cmd, landed = _cmd(work, tiny=False, trials=2), []
    for point in points:
        t1 = time.monotonic()
        if isinstance(point, str):
            r = _run(cmd, point)
            assert r.returncode == -signal.SIGKILL, (
                f"{point}: rc {r.returncode}\n{r.stderr[-3000:]}"
            )
            landed.append(point)
        else:
            p = subprocess.Popen(
                cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env()
            )
            try:
                assert p.wait(timeout=point) == 0  # finished before the kill
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait()
                landed.append(f"{point:.0f} s")
        got = _records(work, whole_lines=True) if (work / "executions.jsonl").exists() else []
        assert got == want[: len(got)], (
            f"after the kill at {point}: the log is not the reference's prefix"
        )
        print(f"killed at {point}: {len(got)} records, {time.monotonic() - t1:.0f} s")
    r = _run(cmd)
    assert r.returncode == 0, r.stderr[-3000:]
    _same_as_reference(ref, work)
    print(
        f"kills that landed: {len(landed)} ({', '.join(landed)}); total {time.monotonic() - t0:.0f} s"
    )
    assert len(landed) >= 7
