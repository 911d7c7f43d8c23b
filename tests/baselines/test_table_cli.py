"""The table commands: bad input is a one-line error; one tiny end-to-end run (slow)."""

import json
import subprocess
import sys

import pytest

from experiments import table1, table5


def test_unknown_task_is_one_line_error(capsys):
    with pytest.raises(SystemExit) as e:
        table1.main(["--tasks", "grasp,fly"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "fly" in err and "open_drawer" in err
    with pytest.raises(SystemExit):
        table5.main(["--trials", "0"])
    assert "--trials" in capsys.readouterr().err


def test_table_puts_each_paper_number_beside_its_own_cell(tmp_path):
    """`write_table` renders method x task cells as `ours (paper)`: each paper number lands in
    its own method's row and task's column, and a method the paper lacks shows ours alone."""
    tasks = ["grasp", "open_drawer"]
    methods = ["iteration_2", "no_iteration", "cql_ours"]
    ours = {
        t: {m: 0.1 * (i + 1) + 0.01 * j for i, m in enumerate(methods)} for j, t in enumerate(tasks)
    }
    paper = {m: dict(table1.PAPER_TABLE_I[m]) for m in methods[:2]}
    labels = {m: m.upper() for m in methods}
    table1.write_table(
        tmp_path / "t",
        "T",
        methods,
        labels,
        ours,
        paper,
        dict.fromkeys(tasks, 3),
        {},
    )
    rows = (tmp_path / "t.md").read_text().splitlines()
    header = [c.strip() for c in rows[4].strip("|").split("|")]
    assert header == ["Method", "Grasp", "Open Drawer"]  # the tasks' labels (`Task.label`)
    cells = {
        r.split("|")[1].strip(): [c.strip() for c in r.strip("|").split("|")[1:]] for r in rows[6:9]
    }
    assert cells["ITERATION_2"] == [
        "0.10 (0.90)",
        f"0.11 ({paper['iteration_2']['open_drawer']:.2f})",
    ]
    assert cells["NO_ITERATION"][1] == f"0.21 ({paper['no_iteration']['open_drawer']:.2f})"
    assert cells["CQL_OURS"] == ["0.30", "0.31"]
    assert rows[9] == "| Trials | 3 | 3 |"
    assert json.loads((tmp_path / "t.json").read_text())["paper"] == paper


def _quick_grasp(module: str, workdir) -> subprocess.CompletedProcess:
    """`python -m experiments.MODULE --quick --tasks grasp --trials 1`, asserted to exit 0."""
    cmd = [
        sys.executable,
        "-m",
        f"experiments.{module}",
        "--quick",
        "--tasks",
        "grasp",
        "--trials",
        "1",
        "--workdir",
        str(workdir),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


@pytest.mark.slow
def test_table1_quick_end_to_end(tmp_path):
    r = _quick_grasp("table1", tmp_path)
    out = json.loads((tmp_path / "table1_quick.json").read_text())
    rates = out["success_rate"]["grasp"]
    assert set(rates) == {
        "bc",
        "cql_cls",
        "cql_casa",
        "cql_ours",
        "no_iteration",
        "iteration_1",
        "iteration_2",
    }
    assert all(v in (0.0, 1.0) for v in rates.values())
    assert set(out["safety"]["grasp"]) == {"bc", "cql_cls", "cql_casa", "cql_ours", "cia"}
    assert 0.5 <= out["cls_classifier"]["grasp"]["val_accuracy"] <= 1.0 + 1e-6
    assert (tmp_path / "table1_quick.md").read_text().count("|") > 20
    assert (tmp_path / "table1_quick.png").stat().st_size > 1000
    assert "ETA" in r.stdout


@pytest.mark.slow
def test_table5_quick_end_to_end_and_read_back(tmp_path):
    _quick_grasp("table5", tmp_path)
    out = json.loads((tmp_path / "table5_quick.json").read_text())
    assert set(out["success_rate"]["grasp"]) == {
        "no_inversion",
        "no_interactions",
        "no_iaaformer",
        "cia",
    }
    logs = sorted((tmp_path / "grasp" / "baselines").glob("*_plan_executions.jsonl"))
    assert [p.name for p in logs] == [
        "cia_plan_executions.jsonl",
        "no_iaaformer_plan_executions.jsonl",
        "no_inversion_plan_executions.jsonl",
    ]
    before = [p.read_bytes() for p in logs]
    again = _quick_grasp("table5", tmp_path)
    # every finished trial is read from its log: same table, nothing executed or appended
    assert (
        json.loads((tmp_path / "table5_quick.json").read_text())["success_rate"]
        == out["success_rate"]
    )
    assert [p.read_bytes() for p in logs] == before
    assert again.stdout.count("read back, nothing simulated or executed") == 3


def test_safety_summary_counts_rejections_by_first_failed_check(tmp_path):
    msg = (
        "trajectory rejected before execution: IK infeasible within joint limits at frame 3: "
        "residual 5.6 mm, 0.8 deg (bounds 5 mm, 3 deg); joint 4 speed 457 deg/s over the limit"
    )
    speed = "trajectory rejected before execution: joint 6 speed 301 deg/s over the limit 225 deg/s"
    rows = [
        {"bc_raw_unsafe": msg, "bc_rejected": None, "bc_plan_shift_m": 0.01},
        {"bc_raw_unsafe": speed, "bc_rejected": speed, "bc_plan_shift_m": 0.03},
        {"bc_raw_unsafe": None, "bc_rejected": None, "bc_plan_shift_m": 0.0},
    ]
    out = table1.safety_summary(rows, ["bc"])["bc"]
    assert out["trials"] == 3 and out["raw_unsafe"] == 2 and out["plan_rejected"] == 1
    assert sorted(out["raw_reasons"].values()) == [1, 1]
    assert list(out["plan_reasons"]) == ["joint speed deg/s over the limit deg/s"]
    assert out["max_plan_shift_m"] == 0.03
    log = tmp_path / "log.jsonl"
    log.write_text(
        json.dumps({"id": "a", "rejected": speed})
        + "\n"
        + json.dumps({"id": "b", "rejected": None})
        + "\n"
    )
    got = table1.log_safety(log)
    assert got["executions"] == 2 and got["rejected"] == 1
    assert got["reasons"] == {"joint speed deg/s over the limit deg/s": 1}
