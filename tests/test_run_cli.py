"""`python -m experiments.run` at the edges: bad input exits 2 with one line, before any work."""

import subprocess
import sys

import numpy as np

from tests.priors.test_format import _arrays


def _run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "experiments.run", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_unknown_task_lists_valid_names():
    r = _run("juggle")
    assert r.returncode == 2
    assert (
        "unknown task 'juggle'; valid tasks: grasp, open_drawer, close_drawer, open_fridge, close_fridge, wipe"
        in r.stderr
    )


def test_bad_priors_file_exits_2_with_one_line_before_any_work(tmp_path):
    from cia_jax.priors.format import save_priors

    data = tmp_path / "data"
    save_priors(data / "a_good.npz", _arrays(seed=1), task="grasp")
    bad = _arrays(seed=2)
    bad["object_box"][3] = [0.7, 0.1, 0.2, 0.3]
    np.savez(data / "b_bad.npz", **bad)
    workdir = tmp_path / "work"
    r = _run("grasp", "--data", str(data), "--workdir", str(workdir))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [
        f"error: {data / 'b_bad.npz'}: key 'object_box': x2 < x1 or y2 < y1 at frame 3"
    ], r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not workdir.exists()  # nothing was started


def test_help():
    r = _run("--help")
    assert (
        r.returncode == 0
        and "--quick" in r.stdout
        and "--data" in r.stdout
        and "--hardware" in r.stdout
    )
