"""Execution log: every robot execution appended, atomically, to `WORKDIR/executions.jsonl`.

One JSON object per line, written with a single `os.write` on an `O_APPEND` descriptor and
fsynced, so that a process killed at any moment leaves either the whole record or none
(SIGKILL cannot interrupt a write system call half-way). Records are keyed by a unique `id`
(trial, iteration, index); a resumed run looks an id up before executing and never executes a
recorded one again. A torn last line (possible only after a power loss) is reported and
ignored on load, never rewritten.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "shape") or isinstance(x, np.generic):
        a = np.asarray(x)
        return a.tolist() if a.ndim else a.item()
    return x


class ExecutionLog:
    """Append-only execution records with lookup by id (host-side I/O, not traced code)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.records: dict[str, dict] = {}
        if self.path.exists():
            lines = self.path.read_bytes().split(b"\n")
            for n, line in enumerate(lines):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    if n == len(lines) - 1:
                        print(f"warning: {self.path}: ignoring a torn last record (line {n + 1})", file=sys.stderr)
                        continue
                    raise ValueError(f"{self.path}: line {n + 1}: not valid JSON") from None
                if rec["id"] in self.records:
                    raise ValueError(f"{self.path}: line {n + 1}: duplicate execution id {rec['id']!r}")
                self.records[rec["id"]] = rec

    def get(self, rec_id: str) -> dict | None:
        return self.records.get(rec_id)

    def append(self, record: dict) -> dict:
        """Writes one record (must have a new `id`) durably; returns it as stored."""
        if record["id"] in self.records:
            raise ValueError(f"execution {record['id']!r} is already in {self.path}")
        rec = _jsonable(record)
        data = (json.dumps(rec, separators=(",", ":")) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, data)
            if written != len(data):  # regular files do not short-write; refuse to continue if so
                raise OSError(f"{self.path}: short write ({written} of {len(data)} bytes)")
            os.fsync(fd)
        finally:
            os.close(fd)
        self.records[rec["id"]] = rec
        return rec

    def __len__(self) -> int:
        return len(self.records)
