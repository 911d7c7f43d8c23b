"""The execution log after a crash: a torn last line is reported and dropped (its execution runs
again), a damaged line elsewhere refuses the whole log, a failed append (full disk) leaves the
file exactly as it was."""

import errno
import json
import os

import pytest

from cia_jax.adapt.log import ExecutionLog, LogError

RECORDS = [{"id": f"t000/i1/e{j:03d}", "reward": 0.5 + j, "success": j % 2 == 0} for j in range(3)]


def _write(path, recs, tail=b""):
    path.write_bytes(b"".join(json.dumps(r).encode() + b"\n" for r in recs) + tail)


@pytest.mark.parametrize(
    "tail, why",
    [
        (b'{"id":"t000/i1/e003","rew', "no newline"),
        (b'{"id":"t000/i1/e003","rew\n', "not valid JSON"),
        (json.dumps({"id": "t000/i1/e003"}).encode(), "no newline"),
    ],
)
def test_torn_last_line_is_reported_moved_aside_and_runs_again(tmp_path, capsys, tail, why):
    path = tmp_path / "executions.jsonl"
    _write(path, RECORDS, tail)
    whole = path.read_bytes()[: -len(tail)]
    log = ExecutionLog(path)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"warning: {path}: line 4 is a torn record ({why}, {len(tail)} bytes); moved to "
        f"executions.jsonl.torn-{len(whole)}, its execution runs again"
    ]
    assert list(log.records) == [r["id"] for r in RECORDS]  # the torn one is not recorded
    assert path.read_bytes() == whole  # truncated to the last whole line
    assert (tmp_path / f"executions.jsonl.torn-{len(whole)}").read_bytes() == tail  # kept
    log.append({"id": "t000/i1/e003", "reward": 1.0})  # it runs again, on a line of its own
    again = ExecutionLog(path)
    assert len(again) == 4 and again.get("t000/i1/e003")["reward"] == 1.0
    assert capsys.readouterr().err == ""


def test_read_only_log_reports_a_torn_line_and_touches_nothing(tmp_path, capsys):
    path = tmp_path / "executions.jsonl"
    _write(path, RECORDS, b'{"id": "x')
    before = path.read_bytes()
    log = ExecutionLog(path, writable=False)
    assert len(log) == 3 and path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["executions.jsonl"]
    assert "line 4 is a torn record (no newline, 9 bytes); ignored" in capsys.readouterr().err
    with pytest.raises(LogError, match="read-only"):
        log.append({"id": "y"})


@pytest.mark.parametrize("bad", [b'{"id": "t000/i1/e0', b"[1, 2]", b'{"reward": 1.0}'])
def test_damaged_middle_line_refuses_the_log_and_writes_nothing(tmp_path, bad):
    path = tmp_path / "executions.jsonl"
    lines = [json.dumps(r).encode() for r in RECORDS]
    path.write_bytes(b"\n".join([lines[0], bad, *lines[1:]]) + b"\n")
    before = path.read_bytes()
    with pytest.raises(LogError) as e:
        ExecutionLog(path)
    assert str(e.value) == (
        f"{path}: line 2: not a JSON execution record, before the last line; nothing was "
        f"written (inspect or restore the file)"
    )
    assert path.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["executions.jsonl"]


def test_duplicate_id_refuses_the_log(tmp_path):
    path = tmp_path / "executions.jsonl"
    _write(path, [*RECORDS, RECORDS[1]])
    with pytest.raises(LogError, match=r"line 4: duplicate execution id 't000/i1/e001'"):
        ExecutionLog(path)


@pytest.mark.parametrize("written", [None, 7])  # the write raises ENOSPC / writes 7 bytes only
def test_full_disk_append_fails_in_one_line_and_leaves_the_log_intact(
    tmp_path, monkeypatch, written
):
    path = tmp_path / "executions.jsonl"
    log = ExecutionLog(path)
    for r in RECORDS:
        log.append(r)
    before = path.read_bytes()
    real_write = os.write

    def full(fd, data):
        if written is None:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(fd, data[:written])

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(LogError) as e:
        log.append({"id": "t000/i1/policy", "reward": 2.0})
    monkeypatch.undo()
    assert str(e.value) == (
        f"{path}: cannot append execution 't000/i1/policy': No space left on device; the log "
        f"keeps the 3 records before it"
    )
    assert path.read_bytes() == before and log.get("t000/i1/policy") is None
    assert list(ExecutionLog(path).records) == [r["id"] for r in RECORDS]
