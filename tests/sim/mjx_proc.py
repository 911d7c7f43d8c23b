"""`python -m tests.sim.mjx_proc OUT.npz TASK [--readme-task]`: one MJX rollout of the MJX-vs-C
checks (`tests/sim/test_rollout.py::_check_mjx_vs_c`), in its own process so that its compile
is kept in the persistent XLA cache the test subprocesses share (`JAX_COMPILATION_CACHE_DIR`,
set by `tests/conftest.py`; the pytest process itself keeps no cache, see there). Compiled in
the pytest process, the MJX rollout of one scene took 70-140 s of every run on 2 cores.

It rolls out rows 40-60 of the 100-row scripted reference of layout seed 1000 (what
`_check_mjx_vs_c` compares with MuJoCo C), then a second layout through the same compiled
function, and writes the first rollout's arrays, the compiled function's cache size after the
second call and the seconds of the first call to OUT.npz. `--readme-task` first runs the
README's "Add a task" block, which registers the variant task the seventh-task test checks.
"""

from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
STEPS, SUBSTEPS = 20, 10  # the window `_check_mjx_vs_c` compares: 200 physics steps
REF_ROWS, FIRST_ROW = 100, 40  # rows 40-60 of the 100-row reference


def layout_and_traj(task: str, seed: int, steps: int):
    """The checks' scene: layout seed `1000 + seed` and its `steps`-row scripted reference."""
    from cia_jax.sim import reference, scenes

    lay = scenes.sample_layout(task, jax.random.PRNGKey(1000 + seed))
    return lay, reference.reference_trajectory(task, lay, steps)


def window(task: str, seed: int):
    """`(layout, traj [STEPS, 7])`: the rows of the reference the MJX-vs-C checks roll out."""
    lay, traj = layout_and_traj(task, seed, REF_ROWS)
    return lay, traj[FIRST_ROW : FIRST_ROW + STEPS]


def readme_block(title: str) -> str:
    """The first python block of the README section `## title`."""
    text = (ROOT / "README.md").read_text()
    section = text.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)[0]


def rollout_arrays(task: str) -> dict:
    """The MJX rollout's arrays (see the module docstring) as numpy."""
    from cia_jax.sim import rollout

    fn = rollout.make_rollout(task, STEPS, SUBSTEPS)
    lay, traj = window(task, 0)
    t0 = time.time()
    r = jax.block_until_ready(fn(lay, traj))
    seconds = time.time() - t0
    fn(*window(task, 1))
    p = r.priors
    return {
        "q": r.q,
        "q_cmd": r.q_cmd,
        "object_pos": r.object_pos,
        "progress": r.progress,
        "wrist_pos": p.wrist_pos,
        "wrist_rot": p.wrist_rot,
        "keypoints_2d": p.keypoints_2d,
        "object_box": p.object_box,
        "contact": p.contact,
        "cache_size": fn._cache_size(),
        "seconds": seconds,
    }


def main(argv: list[str]) -> int:
    out, task, *flags = argv
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
    if "--readme-task" in flags:
        exec(compile(readme_block("Add a task"), "README.md", "exec"), {})
    np.savez(out, **{k: np.asarray(v) for k, v in rollout_arrays(task).items()})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
