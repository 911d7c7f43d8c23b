"""Execution videos, the run report and the training curves, on a small real workdir
(`tests/run_workdir.py`): the replay is the executed scene, the MP4s read back with the stated
frame count and size, the report is self-contained and loads in headless Chromium with every
video playable, and the TensorBoard event files hold the curves' values.

The workdir is built, and its videos rendered with MuJoCo's EGL renderer (Mesa's llvmpipe, an
LLVM of its own), in a subprocess. When they rendered inside the pytest process, three
fresh-clone CI runs crashed (segmentation fault inside XLA:CPU's compile or executable
serialisation) in the TrajGAN tests collected right after them, never before them; they still
live in `tests/video/`, which pytest collects last.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments import video
from tests import run_workdir


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The workdir, built in a subprocess (`python -m tests.run_workdir`, whose compiles the
    persistent test cache keeps); its log read back here."""
    from cia_jax.adapt.log import ExecutionLog

    work = tmp_path_factory.mktemp("run") / "work"
    r = subprocess.run(
        [sys.executable, "-m", "tests.run_workdir", str(work)],
        capture_output=True,
        text=True,
        timeout=1200,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return {
        "cfg": run_workdir.config(),
        "log": ExecutionLog(work / "executions.jsonl", writable=False),
        "page": work / "report.html",
        "workdir": work,
    }


def _index(run):
    return json.loads((run["workdir"] / "videos" / "index.json").read_text())


def test_replay_is_the_scene_the_execution_ran_in(run):
    vids = _index(run)["videos"]
    assert [(v["trial"], v["iteration"]) for v in vids] == [(0, 0), (0, 1), (0, 2)]
    for v in vids:
        rec = run["log"].get(v["execution"])
        # The log rounds trajectories and positions to 5 decimals (replays of a quick run
        # differed by 7-52 um); another scene or another delay moves the tool point by mm.
        assert v["replay_max_tcp_err_m"] < 2e-4, v
        assert v["success_replayed"] == rec["success"]
        # The alignment drawn is the reward's: recomputed from the logged priors (rounded to 5
        # decimals, which moves the reward by up to 9e-5 in the runs seen), the logged reward.
        assert v["reward_replayed"] == pytest.approx(rec["reward"], abs=5e-4)
        assert set(v["reward_demos"]) <= {0, 1} and v["human_demo"] in v["reward_demos"]


@pytest.mark.filterwarnings(
    "ignore:os.fork:RuntimeWarning"
)  # the reader starts ffmpeg (fork + exec)
def test_mp4s_read_back_with_the_stated_frames_and_size(run):
    import imageio.v2 as imageio

    for v in _index(run)["videos"]:
        with imageio.get_reader(run["workdir"] / "videos" / v["file"]) as r:
            frames = np.stack(list(r.iter_data()))
        assert frames.shape == (v["frames"], v["height"], v["width"], 3)
        assert (v["frames"], v["height"], v["width"]) == (
            run["cfg"].gan.traj_steps // video.EVERY,
            272,
            640,
        )
        assert frames.std() > 10  # not a blank picture
    assert not list((run["workdir"] / "videos").glob(".*tmp*"))


def test_report_is_self_contained(run):
    page = run["page"].read_text()
    assert "<video" in page and "TS-CEM elites" in page
    for attr, url in re.findall(r'\b(src|href|poster)="([^"]*)"', page):
        assert not re.match(r"[a-z]+://", url), f"{attr} {url[:60]} reaches outside the workdir"
        if not url.startswith("data:"):
            assert (run["workdir"] / url).is_file(), url
    assert len(re.findall(r"<source src=", page)) == 3


def test_report_without_videos_says_so(run, tmp_path):
    """`--no-video`: the same workdir without its videos folder gives a page that says so."""
    from experiments import report

    work = tmp_path / "work"
    shutil.copytree(run["workdir"], work, ignore=shutil.ignore_patterns("videos"))
    page = report.write_report(work, lambda s: None).read_text()
    assert "<video" not in page and "No videos in this run" in page


def test_report_loads_in_chromium_with_playable_videos(run, tmp_path):
    from tests import chromium

    exe = chromium.find()
    if exe is None:
        pytest.skip("Chromium is not installed (apt-get install chromium; .ci/run does)")
    out = chromium.check_page(exe, run["page"], tmp_path, screenshot=tmp_path / "report.png")
    assert out["errors"] == [], out["errors"]
    assert len(out["videos"]) == 3
    for v in out["videos"]:
        assert v["error"] is None and v["readyState"] >= 1 and v["networkState"] != 3, v
        assert v["duration"] == pytest.approx(run["cfg"].gan.traj_steps / 12.5, abs=0.2), v
        assert (v["videoWidth"], v["videoHeight"]) == (640, 272)
    assert (tmp_path / "report.png").stat().st_size > 10_000


def _events(path):
    """Scalars `{tag: [(step, value)]}` of a TensorBoard event file, read record by record
    (TFRecord framing: length, its CRC, an `Event` protobuf, its CRC)."""
    from tensorboardX.proto import event_pb2

    out, data, i = {}, path.read_bytes(), 0
    while i < len(data):
        (n,) = struct.unpack("<Q", data[i : i + 8])
        ev = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
        i += 12 + n + 4
        for v in ev.summary.value:
            out.setdefault(v.tag, []).append((ev.step, v.simple_value))
    return out


def test_tensorboard_curves_hold_the_logged_values(tmp_path):
    from experiments import curves

    (tmp_path / "iaa").mkdir()
    (tmp_path / "trajgan").mkdir()
    iaa = [
        {"epoch": e, "step": 25 * e, "loss": 3.0 / e, "tcc": 1.0 / e, "hic": 0.5, "time": e}
        for e in (1, 2)
    ]
    (tmp_path / "iaa" / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in iaa))
    gan = [{"step": 200, "loss": {"d_loss": 1.2, "g_loss": 0.7}, "mmd": {"ratio": 1.5}}]
    (tmp_path / "trajgan" / "metrics.jsonl").write_text(json.dumps(gan[0]) + "\n")
    for _ in range(2):  # a rerun replaces the event file, it never adds a second one
        folder = curves.write_tensorboard(tmp_path)
    files = list(folder.glob("events.out.tfevents.*"))
    assert len(files) == 1
    got = _events(files[0])
    assert got["iaaformer/loss"] == [(25, 3.0), (50, 1.5)]
    assert got["iaaformer/hic"] == [(25, 0.5), (50, 0.5)]
    np.testing.assert_allclose(got["trajgan/loss/d_loss"][0][1], 1.2, rtol=1e-6)
    assert got["trajgan/mmd/ratio"][0][0] == 200
    assert "iaaformer/epoch" not in got and "iaaformer/time" not in got


def test_the_browser_check_sees_console_errors_and_unplayable_videos(tmp_path):
    """The Chromium check itself: a page with a console error, an uncaught exception and a
    video whose file is missing is reported as such (so a clean report means something)."""
    from tests import chromium

    exe = chromium.find()
    if exe is None:
        pytest.skip("Chromium is not installed (apt-get install chromium; .ci/run does)")
    page = tmp_path / "bad.html"
    page.write_text(
        '<!DOCTYPE html><html><body><video><source src="missing.mp4" type="video/mp4"></video>'
        '<script>console.error("boom"); undefinedFunction();</script></body></html>'
    )
    out = chromium.check_page(exe, page, tmp_path)
    assert any("boom" in e for e in out["errors"]), out["errors"]
    assert any("undefinedFunction" in e for e in out["errors"]), out["errors"]
    # A <source> that fails sets no media error: the element reports NETWORK_NO_SOURCE (3).
    assert out["videos"][0]["readyState"] == 0 and out["videos"][0]["networkState"] == 3


def test_run_cli_offers_no_video():
    r = subprocess.run(
        [sys.executable, "-m", "experiments.run", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and "--no-video" in r.stdout
