import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
# Offscreen MuJoCo renders (the execution videos) without a display, as experiments.run does.
os.environ.setdefault("MUJOCO_GL", "egl")
# Persistent XLA cache for the runs the tests start in subprocesses (experiments.run, the
# crash harness, the 8-device checks): MJX and the synthetic generator compile slowly on 2 CPU
# cores. The pytest process itself writes no cache entries: in one fresh-clone CI run, after
# some 260 tests in the same process, jaxlib 0.10.2 crashed (segmentation fault) inside
# `executable.serialize()` while writing the TrajGAN chunk's entry; the same compile and write
# pass alone. Its compiles are new in every fresh clone anyway (the keys hold source paths).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/cia_jax_xla"))
# Every compile of those subprocesses is kept, as `experiments.run` keeps them
# (`experiments.pipeline.enable_compilation_cache`): JAX's default keeps only compiles of >= 1 s,
# and the many small ones (eager ops, flax initialisers) were compiled again in every process
# (the IAAformer killed-run check: one of its training processes 52 s -> 19 s on a warm cache).
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", None)
# Nor does it compute cache keys: with `jax_enable_compilation_cache` on (JAX's default) every
# compile serialises its module to hash it even when no cache folder is set, work for nothing.
jax.config.update("jax_enable_compilation_cache", False)

import pytest  # noqa: E402
from jax._src import compilation_cache as _compilation_cache  # noqa: E402


@pytest.fixture(autouse=True)
def _no_persistent_cache_in_process():
    """Undoes an in-process `experiments.*.main` enabling the persistent cache (e.g. the
    exit-code tests of `tests/test_run_cli.py` call `run.main`), so no later test writes."""
    yield
    if jax.config.jax_compilation_cache_dir is not None:
        jax.config.update("jax_compilation_cache_dir", None)
        _compilation_cache.reset_cache()


# `make test` runs the suite in two xdist workers with `--dist loadgroup`: each test file stays
# on one worker (its module fixtures are built once), and so does all of tests/trajgan, whose
# files share the session-scoped trained generator (`tests/trajgan/conftest.py`).
_SHARED_DIRS = ("trajgan",)
# Files sharing a session fixture (the tiny reference run of `tests/e2e/conftest.py`), and
# files planning the same recorded 64-row grasp at the same period (`feasible_plans`, the start
# branch, the safety checks' IK: 20-30 s of compiles a worker, paid once when they share one).
_SHARED_FILES = {
    "e2e/test_crash_resume.py": "e2e-tiny",
    "e2e/test_together.py": "e2e-tiny",
    "e2e/test_rescore.py": "e2e-tiny",
    "adapt/test_start_joints.py": "ik-plans",
    "adapt/test_feasible.py": "ik-plans",
    "hardware/test_realman.py": "ik-plans",
}


# The longest groups start first (longest-first keeps both workers busy to the end): their
# worker-seconds in a full `make test` on the 2-core Zen 3 VM in its slow state, 2026-12-22
# (summed per group from per-test wall times, before the ik-plans group): the tiny-run group
# 280 s, the ik-plans files 308 s (start_joints 143, realman 90, feasible 75), tests/trajgan
# 214 s, sim/test_rollout 188 s, align/test_train 153 s, parallel 100 s, priors/test_synthetic
# 86 s, tasks/test_tasks 80 s; every other group under 60 s. xdist hands out groups in
# collection order only with `--no-loadscope-reorder` (pyproject's addopts): by default
# pytest-xdist >= 3.7 reorders the groups by their number of tests, which sent the two-test
# tiny-run group out last (that worker finished 240 s after the other).
_FIRST = (
    "adapt/test_start_joints.py",  # the ik-plans group's first file
    "e2e/test_crash_resume.py",
    "trajgan/test_trajgan_train.py",
    "sim/test_rollout.py",
    "align/test_train.py",
    "parallel/test_parallel.py",
    "priors/test_synthetic.py",
    "tasks/test_tasks.py",
)


def pytest_collection_modifyitems(config, items):
    root = Path(__file__).parent.resolve()
    rank = {}
    for item in items:
        rel = Path(str(item.path)).resolve().relative_to(root)
        group = rel.parts[0] if rel.parts[0] in _SHARED_DIRS else rel.as_posix()
        group = _SHARED_FILES.get(rel.as_posix(), group)
        item.add_marker(pytest.mark.xdist_group(group))
        first = rel.as_posix()
        rank[item.nodeid] = _FIRST.index(first) if first in _FIRST else len(_FIRST)
    items.sort(key=lambda it: rank[it.nodeid])  # stable: collection order otherwise
