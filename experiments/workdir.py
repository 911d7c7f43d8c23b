"""One writer per workdir, and a workdir resumed only by the config that made it.

- `lock(workdir)`: an exclusive `fcntl.flock` on `WORKDIR/.lock`, held for the life of the
  process; the operating system releases it when the process ends, however it ends (a
  `kill -9`'d holder leaves a lock file that blocks nobody). The holder writes its pid into the
  file, so a refused second process can name it.
- `open_run(workdir, config, force_new)`: locks the workdir, then compares the command's config
  with `WORKDIR/config.json` field by field (nested configs compare by dotted names, e.g.
  `adapt.population`). A differing config refuses to resume (naming the differing fields)
  unless `force_new`, which moves the old workdir aside (`WORKDIR.old-YYYYmmdd-HHMMSS`, never
  deleted) and starts an empty one; so does a stored config with a field this version does not
  have (the old flat form: `cem_population` at the top), naming the file and the field, never
  repaired. `NOT_COMPARED` are left out: `trials` (trial `t`'s draws depend on `t` only, so a
  longer run extends a shorter one with the same records), where the candidates are rolled out,
  and which robot adapter executes where (a run resumes on the real arm, or at its new address).

Every refusal is a `WorkdirError` with a one-line message (`experiments.run` exits 2).
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

LOCK_NAME = ".lock"
NOT_COMPARED = ("trials", "sim.rollouts", "hardware.kind", "hardware.ip", "hardware.port")
_held: dict[Path, int] = {}  # workdir -> the descriptor holding its lock (kept open until exit)


class WorkdirError(RuntimeError):
    """The workdir cannot be used by this command (one-line message naming it)."""


def lock(workdir: Path) -> None:
    """Takes `workdir`'s lock for the rest of the process (creating the folder); idempotent.

    Raises:
      WorkdirError: another live process holds it (the message names the workdir and its pid).
    """
    workdir = Path(workdir)
    key = workdir.resolve()
    if key in _held:
        return
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise WorkdirError(
            f"workdir {workdir} is in use by another run (pid {holder}, lock {path}); wait for it "
            f"to finish or use another --workdir"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _held[key] = fd


def unlock(workdir: Path) -> None:
    """Releases a lock this process holds (closing the descriptor releases the flock)."""
    fd = _held.pop(Path(workdir).resolve(), None)
    if fd is not None:
        os.close(fd)


def flatten(config: dict, prefix: str = "") -> dict:
    """`{"adapt": {"population": 32}}` -> `{"adapt.population": 32}` (leaves keep their values)."""
    out = {}
    for k, v in config.items():
        if isinstance(v, dict) and v:
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def differing_keys(stored: dict, current: dict) -> list[str]:
    """Dotted fields whose values differ between two JSON configs (`NOT_COMPARED` left out)."""
    stored, current = flatten(stored), flatten(json.loads(json.dumps(current)))
    keys = (set(stored) | set(current)) - set(NOT_COMPARED)
    return sorted(k for k in keys if stored.get(k, "<absent>") != current.get(k, "<absent>"))


def check_fields(path: Path, stored: dict, current: dict) -> None:
    """Refuses a stored config (`path`) with a field `current` does not have, e.g. one of the
    old flat form (`cem_population` where this version has `adapt.population`)."""
    have = flatten(json.loads(json.dumps(current)))
    prefixes = {k.rsplit(".", i)[0] for k in have for i in range(k.count(".") + 1)}
    for k in flatten(stored) if isinstance(stored, dict) else ["<not an object>"]:
        if k not in have and k not in prefixes:
            raise WorkdirError(
                f"{path}: field '{k}' is not a field of this version's config (a config of the "
                f"old flat form?); use another --workdir, or --force-new to move it aside"
            )


def read_config(path: Path) -> dict:
    """The JSON config stored at `path`; a one-line `WorkdirError` naming it if unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        msg = e.msg if isinstance(e, json.JSONDecodeError) else e.reason
        raise WorkdirError(
            f"{path}: not valid JSON ({msg}); use --force-new to start over"
        ) from None


def check_stage_config(path: Path, current: dict, what: str) -> None:
    """Refuses to resume from a stage checkpoint (`path`: its `config.json`) that another
    config wrote; nothing to check when the stage has no checkpoint yet."""
    path = Path(path)
    if not path.exists():
        return
    diff = differing_keys(read_config(path), current)
    if diff:
        raise WorkdirError(
            f"{path}: the {what} checkpoint in this workdir was trained with another config "
            f"(differs in {', '.join(diff[:5])}); use a fresh --workdir or delete {path.parent}"
        )


def _move_aside(workdir: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    aside = workdir.with_name(f"{workdir.name}.old-{stamp}")
    n = 1
    while aside.exists():
        aside, n = workdir.with_name(f"{workdir.name}.old-{stamp}-{n}"), n + 1
    os.rename(workdir, aside)
    return aside


def open_run(workdir: Path, config: dict, force_new: bool = False, say=print) -> None:
    """Locks `workdir` and makes sure it holds a run of `config` (writing `config.json`).

    Args:
      workdir: the run's folder (created).
      config: the command's config as a JSON-able dict.
      force_new: move an existing, non-empty workdir aside and start an empty one.
      say: where the one line about a moved workdir goes.

    Raises:
      WorkdirError: locked by another process, or made with another config (without
        `force_new`), or an unreadable `config.json`.
    """
    workdir = Path(workdir)
    lock(workdir)
    path = workdir / "config.json"
    contents = [p for p in workdir.iterdir() if p.name != LOCK_NAME]
    if force_new and contents:
        old_fd = _held.pop(workdir.resolve())  # still locked while it moves: nobody slips in
        aside = _move_aside(workdir)
        lock(workdir)
        os.close(old_fd)
        say(f"[workdir] --force-new: moved the old {workdir} to {aside}")
    elif path.exists():
        stored = read_config(path)
        check_fields(path, stored, config)
        diff = differing_keys(stored, config)
        if diff:
            flat_stored, flat = flatten(stored), flatten(json.loads(json.dumps(config)))
            shown = ", ".join(
                f"{k} ({flat_stored.get(k, '<absent>')!r} -> {flat.get(k, '<absent>')!r})"
                for k in diff[:6]
            )
            more = f" and {len(diff) - 6} more" if len(diff) > 6 else ""
            raise WorkdirError(
                f"{workdir} was made with another config (differs in {shown}{more}); resume with the "
                f"same arguments, use another --workdir, or --force-new to move it aside"
            )
    tmp = workdir / "config.json.tmp"
    tmp.write_text(json.dumps(config, indent=2))
    os.replace(tmp, path)
