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
"""

from __future__ import annotations

from pathlib import Path

import jax
import orbax.checkpoint as ocp
from jax.sharding import Sharding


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
