"""Execution log: every robot execution appended, durably, to `WORKDIR/executions.jsonl`.

One JSON object per line, written with a single `os.write` of the whole line on an `O_APPEND`
descriptor, then `fsync`, before the next execution starts; so a process killed at any moment
leaves either the whole record or none (SIGKILL cannot interrupt a write system call half-way).
Records are keyed by a unique `id` (trial, iteration, index); a resumed run looks an id up
before executing and never executes a recorded one again.

What a load does with a damaged file (host-side I/O, never silent):

- a torn last line (no newline, or not valid JSON: a power loss mid-append) was never
  acknowledged, so its execution runs again. It is reported in one line on stderr; a writable
  log moves its bytes to `executions.jsonl.torn-<offset>` beside the log and truncates the log
  to its last whole line, so that the next append starts on a line of its own;
- any other line that is not a JSON object with an `id`, or a duplicate id, raises `LogError`
  naming the file and the line, and nothing is written.

An append that fails (a full disk: `OSError` ENOSPC) truncates the file back to its length
before the append and raises `LogError`: the log holds exactly the records before it.
"""

from __future__ import annotations

import errno
import json
import os
import sys
from pathlib import Path

import numpy as np

from cia_jax import fault


class LogError(RuntimeError):
    """The execution log cannot be read or written (one-line message naming the file)."""


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "shape") or isinstance(x, np.generic):
        a = np.asarray(x)
        return a.tolist() if a.ndim else a.item()
    return x


def _parse(line: bytes) -> dict | None:
    """The record of a line, or None if it is not a JSON object with an `id`."""
    try:
        rec = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return rec if isinstance(rec, dict) and "id" in rec else None


class ExecutionLog:
    """Append-only execution records with lookup by id (host-side I/O, not traced code).

    Args:
      path: the `.jsonl` file (created with its folder on the first append).
      writable: False reads only: a torn last line is reported and ignored, the file untouched.

    Raises:
      LogError: a damaged line other than the last, or a duplicate id.
    """

    def __init__(self, path: str | os.PathLike, writable: bool = True):
        self.path = Path(path)
        self.writable = writable
        self.records: dict[str, dict] = {}
        if writable:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        data = self.path.read_bytes()
        *whole, tail = data.split(b"\n")  # `tail`: bytes after the last newline (b"" if none)
        offset = 0
        for n, line in enumerate(whole):
            if line.strip():
                rec = _parse(line)
                if rec is None and n == len(whole) - 1 and not tail:
                    self._torn(data, offset, n + 1, "not valid JSON")
                    return
                if rec is None:
                    raise LogError(
                        f"{self.path}: line {n + 1}: not a JSON execution record, before the last "
                        f"line; nothing was written (inspect or restore the file)"
                    )
                if rec["id"] in self.records:
                    raise LogError(
                        f"{self.path}: line {n + 1}: duplicate execution id {rec['id']!r}"
                    )
                self.records[rec["id"]] = rec
            offset += len(line) + 1
        if tail:
            self._torn(data, offset, len(whole) + 1, "no newline")

    def _torn(self, data: bytes, offset: int, line_no: int, why: str) -> None:
        """Reports the torn tail from `offset`; a writable log moves it aside and truncates."""
        tail = data[offset:]
        where = f"{self.path}: line {line_no} is a torn record ({why}, {len(tail)} bytes)"
        if not self.writable:
            print(f"warning: {where}; ignored", file=sys.stderr)
            return
        aside = self.path.with_name(f"{self.path.name}.torn-{offset}")
        n = 1
        while aside.exists():  # an earlier torn tail at the same offset is kept too
            aside, n = self.path.with_name(f"{self.path.name}.torn-{offset}.{n}"), n + 1
        aside.write_bytes(tail)
        with self.path.open("r+b") as f:
            f.truncate(offset)
            os.fsync(f.fileno())
        print(f"warning: {where}; moved to {aside.name}, its execution runs again", file=sys.stderr)

    def get(self, rec_id: str) -> dict | None:
        return self.records.get(rec_id)

    def append(self, record: dict) -> dict:
        """Writes one record (must have a new `id`) durably; returns it as stored.

        Raises:
          LogError: the write failed (e.g. a full disk); the file is as it was before.
        """
        if not self.writable:
            raise LogError(f"{self.path}: opened read-only")
        if record["id"] in self.records:
            raise ValueError(f"execution {record['id']!r} is already in {self.path}")
        rec = _jsonable(record)
        data = (json.dumps(rec, separators=(",", ":")) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            size = os.fstat(fd).st_size
            try:
                if fault.armed("append"):  # the crash tests: a torn line, as after a power loss
                    os.write(fd, data[: len(data) // 2])
                    os.fsync(fd)
                    fault.kill()
                written = os.write(fd, data)
                if written != len(data):  # regular files short-write only when the disk is full
                    raise OSError(errno.ENOSPC, f"short write ({written} of {len(data)} bytes)")
                os.fsync(fd)
            except OSError as e:
                try:
                    os.ftruncate(fd, size)
                    os.fsync(fd)
                except OSError:
                    pass  # the torn tail, if any, is reported and moved aside on the next load
                reason = os.strerror(e.errno) if e.errno else str(e)
                raise LogError(
                    f"{self.path}: cannot append execution {rec['id']!r}: {reason}; the log keeps "
                    f"the {len(self.records)} records before it"
                ) from e
        finally:
            os.close(fd)
        self.records[rec["id"]] = rec
        return rec

    def __len__(self) -> int:
        return len(self.records)
