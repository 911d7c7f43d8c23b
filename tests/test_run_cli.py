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


def test_bad_camera_calibration_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "cam.json"
    bad.write_text('{"eye": [1, 0], "world_to_cam": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}')
    r = _run("grasp", "--camera", str(bad), "--workdir", str(tmp_path / "w"))
    assert (
        r.returncode == 2
        and r.stderr.startswith("error: --camera")
        and len(r.stderr.splitlines()) == 1
    )
    assert not (tmp_path / "w").exists()


def test_videos_flag_counts_trials_or_all_and_refuses_anything_else(tmp_path):
    from experiments import configs

    ap = configs.parser()
    parse = lambda *a: configs.parse_videos(ap.parse_args(["grasp", *a]))  # noqa: E731
    assert parse() == configs.VIDEO_TRIALS == 3
    assert parse("--videos", "0") == 0 and parse("--videos", "12") == 12
    assert parse("--videos", "all") is None and parse("--no-video") == 0
    r = _run("grasp", "--videos", "some", "--workdir", str(tmp_path / "w"))
    assert (
        r.returncode == 2
        and r.stderr == "error: --videos must be a count >= 0 or 'all', got 'some'\n"
    )
    assert not (tmp_path / "w").exists()


def test_trials_together_flag_is_checked():
    r = _run("grasp", "--trials-together", "sometimes")
    assert r.returncode == 2 and "--trials-together: invalid choice" in r.stderr


def test_help():
    r = _run("--help")
    assert (
        r.returncode == 0
        and "--quick" in r.stdout
        and "--data" in r.stdout
        and "--hardware" in r.stdout
    )


def test_controller_and_log_failures_exit_2_with_one_line_not_a_traceback(
    tmp_path, monkeypatch, capsys
):
    """What `pipeline.run` raises when the arm or the disk fails is one `error:` line and exit 2
    (the real thing, end to end: tests/e2e/test_crash_resume.py, tests/hardware)."""
    from cia_jax.adapt.log import LogError
    from cia_jax.hardware.base import ControllerUnavailable
    from experiments import pipeline, run

    unreachable = ControllerUnavailable(
        "RealmanRM65: controller 10.0.0.9:8080 unreachable: rm_get_current_arm_state returned -2 "
        "after 3 reconnects",
        "10.0.0.9:8080",
        -2,
    )
    full = LogError(
        f"{tmp_path}/executions.jsonl: cannot append execution 't000/init': No space left on device"
    )
    monkeypatch.setattr(pipeline, "load_or_generate_priors", lambda cfg, data: ([], "no priors"))
    monkeypatch.setattr(pipeline, "summarize", lambda priors: "")
    for n, (exc, line) in enumerate(
        [
            (
                unreachable,
                f"error: {unreachable}; the log is intact: run the same command again once the arm is back",
            ),
            (full, f"error: {full}"),
            (
                OSError(28, "No space left on device", "results.json.tmp"),
                "error: results.json.tmp: No space left on device; the last complete state is kept",
            ),
        ]
    ):

        def fail(*a, exc=exc, **k):
            raise exc

        monkeypatch.setattr(pipeline, "run", fail)
        assert run.main(["grasp", "--quick", "--workdir", str(tmp_path / f"w{n}")]) == 2
        assert capsys.readouterr().err.strip().splitlines() == [line]
