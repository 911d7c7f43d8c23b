"""Orbax checkpoints of sharded pytrees (train states, sharded batches), restored sharded.

Orbax writes every array of a pytree as a tensorstore with its global shape; each process
writes the shards it owns, and on restore each device reads only its own slice. A
checkpoint carries no device placement: the target placement is given at restore time, as a
pytree of `jax.ShapeDtypeStruct(shape, dtype, sharding=...)` (`abstract_like`) passed through
`ocp.args.StandardRestore`. So a state saved from an 8-device mesh can be restored onto the
same shardings, onto another mesh size, or onto one device.

    mngr = checkpoint.manager(workdir / "ckpt", keep=3)
    checkpoint.save(mngr, step, state)                  # waits until written
    state = checkpoint.restore(mngr, step, abstract_like(state))          # same shardings
    state = checkpoint.restore(mngr, None, abstract_like(state, replicated(mesh)))  # latest
    state, step = checkpoint.restore_newest(mngr, state, "[align]")   # resume after a crash

Crash consistency: orbax writes a step into `<step>.orbax-checkpoint-tmp-<time>` and renames
it to `<step>` only when every file is written (its atomic-rename commit), so a process killed
mid-save leaves a temporary folder that `all_steps` never lists. `restore_newest` covers what
the commit cannot (a finished step damaged later, e.g. a truncated file): a step that fails to
restore is reported in one line, moved aside to `<step>.unreadable-<time>` (never deleted, and
no longer in the way of a new save of that step), and the next older one is tried.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import orbax.checkpoint as ocp
from jax.sharding import Sharding


class CheckpointError(RuntimeError):
    """A checkpoint folder cannot be used (one-line message naming it)."""


def manager(directory: str | Path, keep: int = 3) -> ocp.CheckpointManager:
    """A `CheckpointManager` on `directory` (created) keeping the last `keep` steps."""
    path = Path(directory).resolve()
    return ocp.CheckpointManager(
        path, options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
    )


def abstract_like(tree, sharding: Sharding | None = None):
    """Restore target of `tree`: `jax.ShapeDtypeStruct`s with the leaves' shapes and dtypes.

    Args:
      tree: a pytree of arrays (e.g. a freshly initialised, sharded train state).
      sharding: the sharding every leaf is restored with; `None` keeps each leaf's own
        `.sharding` (a leaf without one, such as a numpy array, raises).

    Raises:
      ValueError: `sharding` is `None` and a leaf has no sharding.
    """

    def one(x):
        s = sharding if sharding is not None else getattr(x, "sharding", None)
        if s is None:
            raise ValueError(f"abstract_like: leaf {type(x).__name__} {x.shape} has no sharding")
        return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s)

    return jax.tree.map(one, tree)


def save(mngr: ocp.CheckpointManager, step: int, tree) -> None:
    """Writes `tree` (sharded or not) as checkpoint `step` and waits until it is on disk."""
    mngr.save(int(step), args=ocp.args.StandardSave(tree))
    mngr.wait_until_finished()


def restore(mngr: ocp.CheckpointManager, step: int | None, target):
    """Reads checkpoint `step` (`None`: the latest) into the structure and shardings of
    `target` (a pytree of `jax.ShapeDtypeStruct` with shardings, see `abstract_like`).

    Raises:
      FileNotFoundError: there is no checkpoint (or no checkpoint `step`) in the directory.
    """
    steps = mngr.all_steps()
    if step is None:
        step = mngr.latest_step()
    if step is None or int(step) not in steps:
        raise FileNotFoundError(
            f"{mngr.directory}: no checkpoint step {step} (have {sorted(steps)})"
        )
    return mngr.restore(int(step), args=ocp.args.StandardRestore(target))


def restore_newest(mngr: ocp.CheckpointManager, target, who: str = "[checkpoint]"):
    """`(tree, step)` of the newest checkpoint that restores into `target`'s structure, moving
    unreadable newer ones aside (one line each on stderr); `(target, None)` when none does.

    Raises:
      CheckpointError: an unreadable step cannot be moved aside.
    """
    for step in sorted(mngr.all_steps(), reverse=True):
        try:
            return mngr.restore(int(step), args=ocp.args.StandardRestore(target)), int(step)
        except Exception as e:  # noqa: BLE001 - any failure to read a step: try an older one
            path = Path(mngr.directory) / str(step)
            aside = path.with_name(f"{step}.unreadable-{time.strftime('%Y%m%d-%H%M%S')}")
            try:
                path.rename(aside)
            except OSError as err:
                raise CheckpointError(
                    f"{path}: unreadable checkpoint ({type(e).__name__}) and cannot move it aside: {err}"
                ) from e
            reason = str(e).splitlines()[0][:160] if str(e) else type(e).__name__
            sys.stderr.write(
                f"{who} {path}: checkpoint step {step} unreadable ({reason}); "
                f"moved to {aside.name}, trying an older one\n"
            )
            mngr.reload()
    return target, None
