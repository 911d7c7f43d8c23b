"""Checkpoints after a crash (`cia_jax.checkpoint.restore_newest`): a save killed
half-way (orbax's uncommitted temporary folder) is never listed, and a committed step damaged
later (a truncated file) is reported, moved aside and skipped for the next older one."""

import jax.numpy as jnp
import numpy as np

from cia_jax import checkpoint


def _tree(x):
    return {"w": jnp.full((4, 3), x, jnp.float32), "b": jnp.arange(3, dtype=jnp.float32) + x}


def _files(step_dir):
    return sorted(p for p in step_dir.rglob("*") if p.is_file() and p.stat().st_size > 0)


def test_newest_complete_checkpoint_wins_and_damaged_ones_are_moved_aside(tmp_path, capsys):
    root = tmp_path / "ckpt"
    mngr = checkpoint.manager(root, keep=3)
    for step in (1, 2, 3):
        checkpoint.save(mngr, step, _tree(float(step)))
    mngr.close()
    # Step 4 was being written when the process died: orbax's temporary folder, uncommitted.
    (root / "4.orbax-checkpoint-tmp-1700000000").mkdir()
    # Step 3 is committed but damaged: every data file truncated to half.
    for f in _files(root / "3"):
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    mngr = checkpoint.manager(root, keep=3)
    assert mngr.all_steps() == [1, 2, 3]  # the uncommitted save is not a step
    tree, step = checkpoint.restore_newest(mngr, _tree(0.0), "[test]")
    assert step == 2
    np.testing.assert_array_equal(np.asarray(tree["w"]), np.full((4, 3), 2.0))
    (aside,) = [p for p in root.iterdir() if p.name.startswith("3.unreadable-")]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"[test] {root / '3'}: checkpoint step 3 unreadable ("
    )
    assert err[0].endswith(f"moved to {aside.name}, trying an older one")
    assert _files(aside)  # kept, not deleted
    assert mngr.all_steps() == [1, 2]
    checkpoint.save(mngr, 3, _tree(3.0))  # the resumed run saves step 3 again
    tree, step = checkpoint.restore_newest(mngr, _tree(0.0), "[test]")
    assert step == 3 and float(tree["b"][0]) == 3.0
    mngr.close()


def test_no_readable_checkpoint_starts_from_the_target(tmp_path, capsys):
    root = tmp_path / "ckpt"
    mngr = checkpoint.manager(root, keep=2)
    checkpoint.save(mngr, 5, _tree(5.0))
    for f in _files(root / "5"):
        f.write_bytes(b"")
    tree, step = checkpoint.restore_newest(mngr, _tree(0.0), "[test]")
    assert step is None and float(tree["b"][0]) == 0.0
    assert "checkpoint step 5 unreadable" in capsys.readouterr().err
    mngr.close()
