"""One writer per workdir, and a workdir resumed only by its own config (`experiments.workdir`
and the `experiments.run` edge): a locked workdir is refused at once, a `kill -9`'d holder
blocks nobody, another config is refused naming the keys, `--force-new` moves the old one
aside."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from experiments import configs
from experiments.configs import get_config
from experiments.workdir import (
    WorkdirError,
    check_stage_config,
    lock,
    open_run,
    read_config,
    unlock,
)

HOLD = "import sys, time; from experiments.workdir import lock; lock(sys.argv[1]); print('locked', flush=True); time.sleep(120)"


def _holder(work):
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(work)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


def _run(*args, timeout=120):
    cmd = [sys.executable, "-m", "experiments.run", "grasp", "--quick", *args]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return r, time.monotonic() - t0


def test_second_run_on_a_locked_workdir_exits_2_at_once(tmp_path):
    work = tmp_path / "work"
    holder = _holder(work)
    try:
        r, seconds = _run("--workdir", str(work))
    finally:
        holder.kill()
        holder.wait()
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: workdir {work} is in use by another run (pid {holder.pid}, lock {work / '.lock'}); "
        f"wait for it to finish or use another --workdir"
    ]
    assert r.stdout == "" and sorted(os.listdir(work)) == [".lock"]  # nothing written
    assert seconds < 1.5, seconds  # refused before jax is imported (measured: ~0.3 s here)


def test_lock_of_a_killed_holder_blocks_nobody(tmp_path):
    work = tmp_path / "work"
    holder = _holder(work)
    with pytest.raises(WorkdirError, match=f"pid {holder.pid}"):
        lock(work)
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait()
    assert (work / ".lock").exists()  # the stale file stays, and does not matter
    t0 = time.monotonic()
    lock(work)
    assert time.monotonic() - t0 < 1.0
    assert (work / ".lock").read_text() == f"{os.getpid()}\n"
    unlock(work)


def test_other_config_is_refused_naming_the_keys_and_force_new_moves_it_aside(tmp_path, capsys):
    work = tmp_path / "work"
    cfg = configs.to_dict(get_config("grasp", quick=True))
    open_run(work, cfg)
    (work / "executions.jsonl").write_text('{"id": "t000/init"}\n')
    unlock(work)
    open_run(work, {**cfg, "trials": 9})  # more trials extend the same run
    unlock(work)
    other = {**cfg, "seed": 3, "adapt": {**cfg["adapt"], "population": 16}}
    with pytest.raises(WorkdirError) as e:
        open_run(work, other)
    assert str(e.value) == (
        f"{work} was made with another config (differs in adapt.population (32 -> 16), seed (0 -> 3)); "
        f"resume with the same arguments, use another --workdir, or --force-new to move it aside"
    )
    assert json.loads((work / "config.json").read_text())["seed"] == 0  # nothing overwritten
    unlock(work)
    open_run(work, other, force_new=True, say=print)
    (aside,) = [p for p in tmp_path.iterdir() if p.name.startswith("work.old-")]
    assert (
        capsys.readouterr().out.strip() == f"[workdir] --force-new: moved the old {work} to {aside}"
    )
    assert (aside / "executions.jsonl").read_text() == '{"id": "t000/init"}\n'  # kept, not deleted
    assert json.loads((aside / "config.json").read_text())["seed"] == 0
    assert sorted(os.listdir(work)) == [".lock", "config.json"]
    assert json.loads((work / "config.json").read_text())["seed"] == 3
    unlock(work)


def test_cli_refuses_a_workdir_of_another_config_before_any_work(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    stored = {**configs.to_dict(get_config("grasp", quick=True)), "seed": 5}
    (work / "config.json").write_text(json.dumps(stored))
    before = (work / "config.json").read_bytes()
    r, _ = _run("--workdir", str(work))
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        f"error: {work} was made with another config (differs in seed (5 -> 0)); resume with the "
        f"same arguments, use another --workdir, or --force-new to move it aside"
    ]
    assert (work / "config.json").read_bytes() == before  # the stored config is left as it was


@pytest.mark.parametrize("table", ["table1", "table5"])
def test_tables_refuse_a_task_workdir_another_run_holds(tmp_path, table):
    holder = _holder(tmp_path / "grasp")
    try:
        cmd = [sys.executable, "-m", f"experiments.{table}", "--tasks", "grasp", "--quick"]
        r = subprocess.run(
            [*cmd, "--workdir", str(tmp_path)], capture_output=True, text=True, timeout=120
        )
    finally:
        holder.kill()
        holder.wait()
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1] == (
        f"error: workdir {tmp_path / 'grasp'} is in use by another run (pid {holder.pid}, lock "
        f"{tmp_path / 'grasp' / '.lock'}); wait for it to finish or use another --workdir"
    )
    assert "Traceback" not in r.stderr
    assert sorted(os.listdir(tmp_path / "grasp")) == [".lock"]


def test_stage_checkpoint_of_another_config_is_refused_by_name(tmp_path):
    """A stage checkpoint (`iaa/`, `trajgan/`) resumes only under the config that wrote it."""
    path = tmp_path / "iaa" / "config.json"
    check_stage_config(path, {"lr": 1e-3}, "IAAformer")  # no checkpoint yet: nothing to check
    path.parent.mkdir()
    path.write_text(json.dumps({"lr": 1e-3, "layers": 2}))
    check_stage_config(path, {"lr": 1e-3, "layers": 2}, "IAAformer")
    with pytest.raises(WorkdirError) as e:
        check_stage_config(path, {"lr": 3e-4, "layers": 2, "heads": 4}, "IAAformer")
    assert str(e.value) == (
        f"{path}: the IAAformer checkpoint in this workdir was trained with another config "
        f"(differs in heads, lr); use a fresh --workdir or delete {path.parent}"
    )
    path.write_bytes(b'{"lr": 0.001, "lay')  # torn
    with pytest.raises(WorkdirError, match=r"config\.json: not valid JSON \(Unterminated string"):
        check_stage_config(path, {"lr": 1e-3}, "IAAformer")
    assert path.read_bytes() == b'{"lr": 0.001, "lay'  # nothing repaired


def test_nested_config_round_trips_exactly_through_the_workdir(tmp_path):
    """`config.json` is the nested config; read back it is the same frozen `RunConfig`."""
    cal = tuple(float(x) for x in range(18))
    cfg = configs.replace(
        get_config("grasp", quick=True),
        seed=4,
        **{"adapt.population": 12, "hardware.kind": "realman", "hardware.camera": cal},
    )
    open_run(tmp_path / "w", configs.to_dict(cfg))
    stored = read_config(tmp_path / "w" / "config.json")
    assert stored["adapt"]["population"] == 12 and stored["hardware"]["camera"] == list(cal)
    assert configs.from_dict(stored, "config.json") == cfg
    open_run(tmp_path / "w", configs.to_dict(cfg))  # the same config resumes
    unlock(tmp_path / "w")


def test_align_options_reach_the_iaaformer_and_bad_values_are_refused(tmp_path, monkeypatch):
    """`align.rotation` is the trained model's rotation input; `align.frame_rate` "robot"
    trains on the human videos resampled to the plan's row rate (30 fps -> 12.5 Hz); "human"
    trains on them as they are and has the reward put the robot on their clock."""
    from cia_jax.align import train as align_train
    from cia_jax.priors.synthetic import generate_videos
    from experiments import pipeline

    with pytest.raises(configs.ConfigError, match="align.rotation 'quat'; valid: axis_angle, 6d"):
        configs.AlignConfig(rotation="quat")
    with pytest.raises(
        configs.ConfigError, match="align.frame_rate '30'; valid: native, robot, human"
    ):
        configs.AlignConfig(frame_rate="30")
    seen = {}

    def fake_train(cfg, workdir, priors, *a, **k):
        seen["cfg"], seen["priors"] = cfg, list(priors)
        raise RuntimeError("stop")

    monkeypatch.setattr(align_train, "train", fake_train)
    humans = generate_videos("grasp", 2, 0)
    cfg = configs.replace(
        get_config("grasp", quick=True), **{"align.rotation": "6d", "align.frame_rate": "robot"}
    )
    with pytest.raises(RuntimeError, match="stop"):
        pipeline.iaaformer_stage(cfg, humans, tmp_path)
    assert seen["cfg"].model.rotation == "6d"
    for h, p in zip(humans, seen["priors"], strict=True):
        assert p.length == int((h.length - 1) * 12.5 / 30.0 + 1e-6) + 1
    assert pipeline.reward_resample(cfg) is None
    human = configs.replace(cfg, **{"align.frame_rate": "human"})
    with pytest.raises(RuntimeError, match="stop"):
        pipeline.iaaformer_stage(human, humans, tmp_path / "h")
    assert [p.length for p in seen["priors"]] == [h.length for h in humans]
    assert pipeline.reward_resample(human) == pytest.approx((12.5, 30.0))


def test_old_flat_config_is_refused_in_one_line_naming_the_file_and_the_field(tmp_path):
    """A workdir of the flat config (`cem_population` etc. at the top) is neither resumed nor
    repaired: one line names its `config.json` and the first field this version lacks."""
    work = tmp_path / "work"
    work.mkdir()
    flat = {
        "task": "grasp",
        "seed": 0,
        "n_videos": 32,
        "align_steps": 300,
        "cem_population": 32,
        "trials": 4,
        "quick": True,
    }
    (work / "config.json").write_text(json.dumps(flat))
    before = (work / "config.json").read_bytes()
    with pytest.raises(WorkdirError) as e:
        open_run(work, configs.to_dict(get_config("grasp", quick=True)))
    unlock(work)
    assert str(e.value) == (
        f"{work / 'config.json'}: field 'n_videos' is not a field of this version's config (a "
        f"config of the old flat form?); use another --workdir, or --force-new to move it aside"
    )
    assert (work / "config.json").read_bytes() == before
    with pytest.raises(configs.ConfigError) as e:
        configs.from_dict(flat, "results.json: config")
    assert str(e.value).splitlines() == [
        "results.json: config: field 'n_videos' is not a field of RunConfig (a config of the old "
        "flat form, or of another version); start a fresh --workdir or use --force-new"
    ]
    r, _ = _run("--workdir", str(work))
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.strip().splitlines()) == 1
    assert "field 'n_videos'" in r.stderr and str(work / "config.json") in r.stderr
