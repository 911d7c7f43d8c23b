"""The trials advanced together (`--trials-together on`: every trial's population rolled out in
one batch, every trial's executions sent to the simulated robot in one batch) against the
trials one after another (`off`): the same rows and the same execution records, bit for bit
(only the log's order and the wall times differ). CPU, the tiny config of `tests.e2e.tiny_run`,
2 trials, candidates rolled out in MuJoCo C (default suite) and in MJX (slow: MJX compiles for
minutes on 2 cores); the learned checkpoints are those of the crash checks' tiny reference run
(`tests/e2e/conftest.py`), copied."""

import json
import shutil
import sys

import pytest

from tests.e2e.test_crash_resume import _records, _run


def _cmd(work, together, rollouts, *extra):
    return [
        *(sys.executable, "-m", "tests.e2e.tiny_run", "grasp", "--workdir", str(work)),
        *("--trials", "2", "--rollouts", rollouts, "--trials-together", together, "--no-video"),
        *extra,
    ]


@pytest.mark.parametrize("rollouts", ["c", pytest.param("mjx", marks=pytest.mark.slow)])
def test_trials_together_give_the_records_of_the_sequential_loop(
    tiny_reference, tmp_path, rollouts
):
    seq, tog = tmp_path / "seq", tmp_path / "tog"
    for work in (seq, tog):
        work.mkdir()
        for name in ("iaa", "trajgan"):
            shutil.copytree(tiny_reference / name, work / name)
    r = _run(_cmd(seq, "off", rollouts))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "trials advance together" not in r.stdout
    r = _run(_cmd(tog, "on", rollouts))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "2 trials advance together" in r.stdout
    a, b = (json.loads((w / "results.json").read_text()) for w in (seq, tog))
    assert a["per_trial"] == b["per_trial"] and a["success_rate"] == b["success_rate"]
    got = {rec["id"]: rec for rec in _records(tog)}
    want = {rec["id"]: rec for rec in _records(seq)}
    assert sorted(got) == sorted(want) and len(want) >= 10
    for k, rec in want.items():
        assert got[k] == rec, f"execution {k} differs between the two modes"
    # one after another: trial 0's records, then trial 1's; together: interleaved
    assert [rec["id"][:4] for rec in _records(seq)][:2] == ["t000", "t000"]
    assert [rec["id"][:4] for rec in _records(tog)][:2] == ["t000", "t001"]
