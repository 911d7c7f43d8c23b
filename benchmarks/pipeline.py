"""The main job timed stage by stage, beside its physics floor, in one run.

Runs `python -m experiments.run TASK` in this process (`experiments.run.run`, the same stages,
workdir and results) and reads `results.json`'s stage wall times (priors, IAAformer, TrajGAN,
adaptation, videos). Every MuJoCo C physics step of the run goes through
`mujoco.rollout.rollout` (`cia_jax.sim.rollout.rollout_c_batch`: the TS-CEM candidates, the
simulated robot's executions and the video replays); a counting wrapper around it records the
steps taken and the seconds spent inside it, split into adaptation and videos by the calling
module. The floor is those steps at the bare single-thread `mj_step` rate, measured here on the
task's laid-out model with the controls of its scripted reference (`bare_mj_step_rate`), so

    adaptation / floor = adapt_s / (adapt physics steps / bare mj_step steps per s)

is printed for the run just made. MJX rollouts (`--rollouts mjx`) are not counted (the floor
then reads 0 steps).

    python -m benchmarks.pipeline TASK [--quick] [--trials N] [--videos N | --no-video]
        [--trials-together auto|on|off] [--workdir W] [--out DIR]

Writes `benchmarks/results/pipeline_TASK[_quick].json` (or `--out`) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import common

STAGES = ("priors_s", "iaaformer_s", "trajgan_s", "adapt_s", "video_s", "total_s")


class PhysicsCounter:
    """Wraps `mujoco.rollout.rollout` while active: steps and seconds per calling stage."""

    def __init__(self):
        self.steps = {"adapt": 0, "video": 0}
        self.seconds = {"adapt": 0.0, "video": 0.0}
        self.calls = 0

    @staticmethod
    def _stage() -> str:
        f = sys._getframe(2)
        while f is not None:
            if f.f_code.co_filename.endswith("experiments/video.py"):
                return "video"
            f = f.f_back
        return "adapt"

    def __enter__(self) -> PhysicsCounter:
        import mujoco.rollout

        self._orig = mujoco.rollout.rollout

        def counted(models, datas, initial_state, control=None, *args, nstep=None, **kw):
            t0 = time.perf_counter()
            out = self._orig(models, datas, initial_state, control, *args, nstep=nstep, **kw)
            stage = self._stage()
            self.seconds[stage] += time.perf_counter() - t0
            self.steps[stage] += int(np.asarray(initial_state).shape[0]) * int(nstep)
            self.calls += 1
            return out

        mujoco.rollout.rollout = counted
        return self

    def __exit__(self, *exc) -> None:
        import mujoco.rollout

        mujoco.rollout.rollout = self._orig


def bare_mj_step_rate(task: str, steps: int, substeps: int, batch: int = 4) -> dict:
    """Single-thread `mj_step` steps/s on `task`'s laid-out models, replaying the controls of
    its scripted reference on `batch` layouts (no controller, observer or Python in the loop
    beyond the `mj_step` call itself)."""
    import jax

    from benchmarks.rollouts import replay_mj_step
    from cia_jax.sim import reference, rollout, scenes

    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    lays = jax.vmap(lambda k: scenes.sample_layout(task, k))(keys)
    trajs = jax.vmap(lambda lay: reference.reference_trajectory(task, lay, steps))(lays)
    qpos0, _, ctrl0, ctrl = rollout._c_controls(task, substeps)(lays, trajs, None)
    qpos0, ctrl0, ctrl = (np.asarray(x, np.float64) for x in (qpos0, ctrl0, ctrl))
    models = [
        rollout.laid_out_mj_model(task, jax.tree_util.tree_map(lambda x, i=i: x[i], lays))
        for i in range(batch)
    ]
    sec = replay_mj_step(models, qpos0, ctrl0, ctrl)
    n = batch * steps * substeps
    return {"steps": n, "seconds": sec, "steps_per_s": n / sec}


def run(config, workdir: Path, video: int | None = 3) -> dict:
    """Runs `config` in `workdir` (which must not hold another run) and returns the record
    (`video`: trials whose policies are rendered, as `experiments.run --videos`)."""
    from experiments import run as run_cli

    with PhysicsCounter() as counter:
        rc = run_cli.run(config, workdir, video=video)
    if rc != 0:
        raise SystemExit(f"benchmarks.pipeline: experiments.run exited {rc}")
    res = json.loads((workdir / "results.json").read_text())
    wall = res["wall_time_s"]
    bare = bare_mj_step_rate(config.task, config.gan.traj_steps, config.sim.substeps)
    floor = {k: v / bare["steps_per_s"] for k, v in counter.steps.items()}
    adapt_floor = floor["adapt"]
    return {
        "task": config.task,
        "quick": config.quick,
        "trials": config.trials,
        "population": config.adapt.population,
        "rollouts": res.get("rollouts"),
        "success_rate": res["success_rate"],
        "wall_time_s": {k: wall.get(k) for k in STAGES if k in wall},
        "physics_steps": counter.steps,
        "physics_in_rollout_s": counter.seconds,
        "rollout_calls": counter.calls,
        "bare_mj_step": bare,
        "floor_s": floor,
        "adapt_over_floor": (wall["adapt_s"] / adapt_floor) if adapt_floor else None,
        "total_over_floor": (wall["total_s"] / sum(floor.values()))
        if any(floor.values())
        else None,
        "device": common.device_info(),
    }


def markdown(rec: dict) -> str:
    w, st, fl = rec["wall_time_s"], rec["physics_steps"], rec["floor_s"]
    rows = [
        "| stage | wall s | physics steps | floor s (bare mj_step) | in mujoco.rollout s |",
        "|---|---|---|---|---|",
    ]
    for k in ("priors_s", "iaaformer_s", "trajgan_s"):
        if k in w:
            rows.append(f"| {k[:-2]} | {w[k]:.1f} | 0 | 0 | 0 |")
    for k, s in (("adapt_s", "adapt"), ("video_s", "video")):
        if k in w:
            rows.append(
                f"| {k[:-2]} | {w[k]:.1f} | {st[s]:,} | {fl[s]:.2f} | "
                f"{rec['physics_in_rollout_s'][s]:.2f} |"
            )
    rows.append(f"| total | {w['total_s']:.1f} | {sum(st.values()):,} | {sum(fl.values()):.2f} | |")
    ratio = rec["adapt_over_floor"]
    rows.append("")
    rows.append(
        f"bare mj_step: {rec['bare_mj_step']['steps_per_s']:,.0f} steps/s; adaptation / floor: "
        + (f"{ratio:.1f}x" if ratio else "n/a (no MuJoCo C steps)")
    )
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.pipeline", description=__doc__.split("\n")[0]
    )
    ap.add_argument("task")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--no-video", action="store_true")
    ap.add_argument("--videos", default=None, help="as experiments.run (default 3)")
    ap.add_argument("--trials-together", choices=("auto", "on", "off"), default=None)
    ap.add_argument("--workdir", type=Path, default=None, help="default: a fresh temporary folder")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    from experiments import configs

    cfg = configs.get_config(args.task, args.quick)
    if args.trials is not None:
        cfg = dataclasses.replace(cfg, trials=args.trials)
    if args.trials_together is not None:
        cfg = configs.replace(cfg, **{"sim.trials_together": args.trials_together})
    if args.videos is None:
        args.videos = str(configs.VIDEO_TRIALS)
    videos = configs.parse_videos(args)
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix=f"pipeline_{args.task}_")) / "run"
    rec = run(cfg, workdir, video=videos)
    rec["command"] = "python -m benchmarks.pipeline " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    rec["workdir"] = str(workdir)
    name = f"pipeline_{args.task}" + ("_quick" if args.quick else "")
    path = common.write_json(name, rec, args.out)
    print(markdown(rec))
    print(f"[pipeline] {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
